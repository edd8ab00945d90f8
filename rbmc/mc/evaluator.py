"""The Monte-Carlo study of one or many sweep cells: stances -> trial batches -> records.

``evaluate_planned`` is the pipeline of DESIGN.md, as the paper's Section III-D: for each (task
family, morphology) the trials of every given cell go through the batched stages (sample,
geometry, tensions and outcomes), a float64 re-check of the trials decided near a boundary
(float32 runs), and the physics rollouts; then each cell gets its own records. Cells evaluated
together share chunks: every stance carries its cell's parameters as data (``kernels.Groups``),
so a sweep of many small cells runs at the throughput of one large batch, and each stage is
compiled once per shape for the life of the process (``rbmc.mc.programs``). A cell's records
and summary do not depend on which cells it was evaluated with (tests/mc/test_batching.py).
``evaluate_cell`` plans one cell and evaluates it alone.
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from rbmc.config import Config
from rbmc.mc import kernels
from rbmc.mc.devices import Placement
from rbmc.vocab import StaticOutcome as Outcome
from rbmc.mc.planning import PlannedCell, plan_cell, plan_stances
from rbmc.mc.programs import PROGRAMS, ProgramCache, enable_compilation_cache
from rbmc.mc.progress import NullProgress, Progress, as_progress
from rbmc.scenario import build_robot
from rbmc.vocab import FAMILY_INDEX, LABELS, MORPHOLOGIES, PLANNERS

EVALUABLE = ("optimal", "time_limit", "gap_limit", "feasible")  # plan statuses that carry a stance
STAGE_TIMES = ("compile", "sampling", "geometry", "tensions", "transfer", "refine")

__all__ = ["CellResult", "evaluate_cell", "evaluate_planned", "batch_signature", "resolve_dtype", "plan_stances",
           "enable_compilation_cache", "LABELS", "EVALUABLE"]


@dataclasses.dataclass
class CellResult:
    """records: per-trial columns; stances: one dict per planned stance; timings: seconds per
    stage (planning, the cell's stance solves summed, and stances_ready, from the planner's start
    until they were handed over, are the cell's own; the others were measured on the batch the
    cell was evaluated in, shared by ``batch_cells`` cells: never add them up across those cells);
    programs: how each stage program of the batch was obtained (``rbmc.mc.programs``)."""

    records: dict[str, np.ndarray]
    stances: list[dict]
    timings: dict[str, float]
    dtype: str
    device: str
    batch_cells: int = 1
    programs: list[dict] = dataclasses.field(default_factory=list)


def resolve_dtype(cfg: Config) -> str:
    if cfg.evaluation.dtype != "auto":
        return cfg.evaluation.dtype
    return "float64" if jax.default_backend() == "cpu" else "float32"


def batch_signature(cfg: Config) -> tuple:
    """Cells with equal signatures can be evaluated together (same dtype, boom count, chunking)."""
    return (resolve_dtype(cfg), cfg.robot.n_booms, cfg.evaluation.chunk_size, cfg.evaluation.shard)


def evaluate_cell(cfg: Config, *, cache_dir: str | None = None,
                  progress: Progress | Callable[[int], None] | None = None,
                  placement: Placement | None = None, programs: ProgramCache | None = None) -> CellResult:
    """Plan and evaluate one cell; ``progress`` receives its stage events (``rbmc.mc.progress``;
    a plain callable gets the number of trials of each finished chunk)."""
    progress = as_progress(progress)
    if resolve_dtype(cfg) == "float64":
        jax.config.update("jax_enable_x64", True)  # the float64 reference path needs x64 arrays
    enable_compilation_cache()
    cell = plan_cell(cfg, cache_dir, progress, workers=cfg.planning.workers)
    return evaluate_planned([cell], progress=progress, placement=placement, programs=programs)[0]


def evaluate_planned(cells: list[PlannedCell], *, progress: Progress | None = None,
                     placement: Placement | None = None, programs: ProgramCache | None = None,
                     capacity: tuple[int, int] | None = None) -> list[CellResult]:
    """Evaluate planned cells of one ``batch_signature`` together; one CellResult per cell, in order.

    ``capacity`` (stances, tasks): pad the stacked stances and tasks to at least these many rows
    (then to a power of two), so that the programs' shapes do not depend on which cells happen
    to be ready together (``rbmc.mc.run`` passes the whole run's counts; default: these cells')."""
    if len({batch_signature(c.cfg) for c in cells}) != 1:
        raise ValueError("evaluate_planned: cells of different batch signatures (dtype, n_booms, chunking)")
    progress = progress or NullProgress()
    cfg0 = cells[0].cfg
    dtype_name = resolve_dtype(cfg0)
    if dtype_name == "float64":
        jax.config.update("jax_enable_x64", True)
    placement = placement or Placement.create(cfg0.evaluation.shard)
    run = _Batch(cells, dtype_name, placement, PROGRAMS if programs is None else programs, progress,
                 capacity or capacity_of(cells))
    parts: dict[tuple[int, str, str], dict[str, np.ndarray]] = {}
    for family in _union(c.cfg.tasks.families for c in cells):
        for morphology in _union(c.cfg.robot.morphologies for c in cells):
            members = [k for k, c in enumerate(cells)
                       if family in c.cfg.tasks.families and morphology in c.cfg.robot.morphologies]
            if members:
                for k, rec in run.family_morphology(members, family, morphology).items():
                    parts[k, family, morphology] = rec
    progress.stage("done")
    results = []
    for k, cell in enumerate(cells):
        chunks = [parts[k, f, m] for f in cell.cfg.tasks.families for m in cell.cfg.robot.morphologies]
        chunks = [c for c in chunks if c and c["outcome"].size]
        records = {key: np.concatenate([c[key] for c in chunks]) for key in chunks[0]} if chunks else {}
        stances = [dict(cave=ci, family=fam, task=ti, planner=pl, **cell.plans[ci, fam, ti, pl].to_dict())
                   for (ci, fam, ti, pl) in cell.plans]
        timings = {"planning": cell.planning_s, "stances_ready": cell.ready_s, **run.timings}
        results.append(CellResult(records, stances, timings, dtype_name, placement.describe(), len(cells),
                                  list(run.events)))
    return results


def capacity_of(cells) -> tuple[int, int]:
    """(stances, tasks) of these cells, all families together: an upper bound of any one
    (family, morphology) batch of them (see ``evaluate_planned``)."""
    return (sum(len(c.plans) for c in cells), sum(len(t) for c in cells for t in c.tasks.values()))


def _union(lists) -> list:
    out: list = []
    for items in lists:
        out += [x for x in items if x not in out]
    return out


def _bucket(n: int) -> int:
    """Rows an array of n stances or tasks is padded to: a power of two, at least 8, so that a
    sweep whose cells have different stance counts compiles few shapes."""
    return max(8, 1 << max(0, int(n - 1).bit_length()))


def _pad_rows(tree, n: int):
    """Pad every leaf's leading axis to n rows with copies of row 0 (valid data, never indexed)."""
    def pad(a):
        extra = n - a.shape[0]
        return np.concatenate([a, np.repeat(a[:1], extra, axis=0)]) if extra > 0 else a
    return jax.tree_util.tree_map(pad, tree)


def _sample(n_booms, dtype, tasks, group_task, gi, tj):
    return kernels.sample(tasks, group_task[gi], tj, n_booms, dtype)


def _geometry(morphology, groups, gi, s):
    return kernels.geometry(morphology, groups, gi, s)


def _tensions(morphology, groups, gi, g, s):
    return kernels.tensions_and_outcomes(morphology, groups, gi, g, s)


class _Batch:
    """The bookkeeping of ``evaluate_planned``: stacking the cells' tasks and stances, chunking
    the trials, timing and accounting for the stage programs."""

    def __init__(self, cells, dtype_name, placement, programs, progress, capacity):
        self.cells, self.dtype_name, self.placement, self.programs, self.progress = (
            cells, dtype_name, placement, programs, progress)
        self.capacity = capacity
        self.dtype = jnp.float64 if dtype_name == "float64" else jnp.float32
        self.timings = dict.fromkeys(STAGE_TIMES, 0.0)
        self.events: list[dict] = []
        self.n_trials = sum(len(c.plans) * len(c.cfg.robot.morphologies) * c.cfg.tasks.trials for c in cells)

    # -- arrays ----------------------------------------------------------------------------------
    def task_arrays(self, members, family, dtype) -> tuple[kernels.Tasks, dict]:
        rows, slot = [], {}
        for k in members:
            cell = self.cells[k]
            root = jax.random.PRNGKey(cell.cfg.seed)
            for (ci, fam), tasks in sorted(cell.tasks.items()):
                if fam != family:
                    continue
                for ti, t in enumerate(tasks):
                    key = jax.random.fold_in(jax.random.fold_in(jax.random.fold_in(root, ci), FAMILY_INDEX[fam]), ti)
                    slot[k, ci, ti] = len(rows)
                    rows.append((t, np.asarray(key)))
        f = lambda get: np.stack([get(t) for t, _ in rows]).astype(dtype)  # noqa: E731
        arrays = kernels.Tasks(
            positions=f(lambda t: t.positions), quats=f(lambda t: t.quats), wrenches=f(lambda t: t.wrenches),
            wrench_var=f(lambda t: t.wrench_var), position_var=f(lambda t: t.position_var),
            orientation_var=f(lambda t: np.float64(t.orientation_var)),
            keys=np.stack([k for _, k in rows]))
        return _pad_rows(arrays, _bucket(max(len(rows), self.capacity[1]))), slot

    def group_arrays(self, entries, slot, morphology, dtype, refine: bool) -> kernels.Groups:
        cols = {k: [] for k in kernels.Groups._fields}
        robots = {}
        for (k, ci, ti, plan) in entries:
            cfg = self.cells[k].cfg
            if k not in robots:
                robots[k] = build_robot(cfg, morphology)
            robot, cave, a = robots[k], self.cells[k].caves[ci], np.asarray(plan.assignment)
            cols["task"].append(slot[k, ci, ti])
            cols["sites"].append(cave.positions[a])
            cols["normals"].append(cave.normals[a])
            cols["fn"].append(cave.normal_force[a])
            cols["ft"].append(cave.transverse_force[a])
            cols["sn"].append(cave.normal_stdev[a])
            cols["st"].append(cave.transverse_stdev[a])
            cols["upper"].append(np.asarray(plan.upper))
            cols["attachments"].append(robot.attachments)
            cols["cone_axes"].append(robot.cone_axes)
            cols["t_max"].append(robot.t_max)
            cols["shoulder"].append(robot.total_shoulder())
            cols["cos_cone"].append(math.cos(robot.cone_half_angle))
            cols["cone_check"].append(cfg.evaluation.cone_check)
            cols["constant_strength"].append(cfg.evaluation.strength == "constant")
            cols["refine_band"].append(cfg.evaluation.refine_band if refine else 0.0)
        kinds = {"task": np.int32, "cone_check": bool, "constant_strength": bool}
        groups = kernels.Groups(**{k: np.asarray(np.stack(v), kinds.get(k, dtype)) for k, v in cols.items()})
        return _pad_rows(groups, _bucket(max(len(entries), self.capacity[0])))

    # -- one (family, morphology) over the member cells -------------------------------------------------
    def family_morphology(self, members, family, morphology) -> dict[int, dict[str, np.ndarray]]:
        """Records of every member cell for this (family, morphology): its not-evaluable stances'
        trials first, then its evaluated trials (stance by stance, trial by trial)."""
        progress, placement = self.progress, self.placement
        where = f"{family}/{morphology}"
        refine = self.dtype_name == "float32"
        entries, labels, skipped = [], [], {k: [] for k in members}
        for k in members:
            for (ci, fam, ti, pl), plan in self.cells[k].plans.items():
                if fam != family:
                    continue
                label = (ci, ti, PLANNERS.index(pl), MORPHOLOGIES.index(morphology), FAMILY_INDEX[family])
                if plan.status in EVALUABLE and np.all(np.asarray(plan.assignment) >= 0):
                    entries.append((k, ci, ti, plan))
                    labels.append(label)
                else:
                    skipped[k].append(label)
        out = {}
        n_booms = self.cells[members[0]].cfg.robot.n_booms
        for k in members:
            if skipped[k]:
                progress.stage("evaluating", self.n_trials, f"{where}: {len(skipped[k])} stances not evaluable")
            trials = self.cells[k].cfg.tasks.trials
            out[k] = [_not_evaluated(label, trials, n_booms, self.cells[k].cfg.physics.enabled)
                      for label in skipped[k]]
            progress.advance(trials * len(skipped[k]))
        if entries:
            rec, cell_of, group_of, tasks_d, groups_d = self._evaluate(entries, labels, members, family, morphology,
                                                                      refine)
            for k in members:
                rows = cell_of == k
                if not rows.any():
                    continue
                part = {key: v[rows] for key, v in rec.items()}
                if self.cells[k].cfg.physics.enabled:
                    t = time.perf_counter()
                    _physics_stage(self.cells[k].cfg, build_robot(self.cells[k].cfg, morphology), self.cells[k].caves,
                                   self._sampler(tasks_d, groups_d), groups_d, tasks_d, part, group_of[rows],
                                   self.dtype, progress)
                    self.timings["physics"] = self.timings.get("physics", 0.0) + time.perf_counter() - t
                out[k].append(part)
        return {k: _concat(v) for k, v in out.items()}

    def _evaluate(self, entries, labels, members, family, morphology, refine):
        placement, progress = self.placement, self.progress
        where = f"{family}/{morphology}"
        tasks_h, slot = self.task_arrays(members, family, self.dtype)
        groups_h = self.group_arrays(entries, slot, morphology, self.dtype, refine)
        tasks_d, groups_d = placement.replicate(tasks_h), placement.replicate(groups_h)
        n_steps = tasks_h.positions.shape[1]
        per_chunk = placement.round(max(1, self.cells[members[0]].cfg.evaluation.chunk_size // n_steps))
        trials = np.array([self.cells[k].cfg.tasks.trials for (k, *_) in entries])
        group_of = np.repeat(np.arange(len(entries), dtype=np.int32), trials)
        trial_of = np.concatenate([np.arange(n, dtype=np.int32) for n in trials])
        cell_of = np.repeat(np.array([k for (k, *_) in entries]), trials)
        total = group_of.size
        entered = []
        hooks = dict(compiling=lambda: progress.stage("compiling", None, f"{where}: sample, geometry, tensions"),
                     compiled=lambda detail: entered.append(progress.stage("evaluating", self.n_trials,
                                                                           f"{where} ({detail})")))
        chunks = []
        for start in range(0, total, per_chunk):
            stop = min(start + per_chunk, total)
            gi, tj = np.zeros(per_chunk, np.int32), np.zeros(per_chunk, np.int32)
            gi[: stop - start], tj[: stop - start] = group_of[start:stop], trial_of[start:stop]
            rec = self._chunk(morphology, n_steps, groups_d, tasks_d, placement.shard(gi), placement.shard(tj),
                              self.timings, where, **(hooks if not entered else {}))
            t = time.perf_counter()
            rec = {k: np.asarray(v)[: stop - start] for k, v in rec._asdict().items()}
            self.timings["transfer"] += time.perf_counter() - t
            lab = np.asarray(labels, np.int32)[gi[: stop - start]]
            rec.update(cave=lab[:, 0], task=lab[:, 1], planner=lab[:, 2], morphology=lab[:, 3], family=lab[:, 4],
                       trial=tj[: stop - start].copy())
            chunks.append(rec)
            progress.advance(stop - start)
        rec = _concat(chunks)
        if refine:
            self._refine(rec, group_of, entries, members, family, morphology)
        else:
            rec.pop("ambiguous")
            rec["refined"] = np.zeros(total, bool)
        return rec, cell_of, group_of, tasks_d, groups_d

    def _sampler(self, tasks, groups):
        """sample(gi, tj): the Samples of trials tj of groups gi (the physics stage replays them)."""
        static = (groups.sites.shape[1], groups.sites.dtype.type)

        def sample(gi, tj):
            args = (tasks, groups.task, gi, tj)
            return self.programs.get("sampling", _sample, static, args)[0](*args)
        return sample

    def _chunk(self, morphology, n_steps, groups, tasks, gi, tj, timings, where, compiling=None, compiled=None):
        """One chunk through the three stages; ``compiling()`` is called before the first program
        that must be compiled or loaded, ``compiled(detail)`` once the programs are there (the
        detail says how each was obtained)."""
        dtype = groups.sites.dtype.type
        n_booms = groups.sites.shape[1]
        announced = []
        got = []

        def run(name, fn, static, *args):
            if compiling is not None and not announced and not self.programs.has(name, fn, static, args):
                announced.append(compiling())
            prog, ev = self.programs.get(name, fn, static, args)
            if compiled is not None or ev.source != "reused":
                got.append(ev)
                self.events.append({"program": f"{name}[{where}, {np.dtype(dtype).name}, chunk {gi.shape[0]}]",
                                    "source": ev.source, "seconds": round(ev.seconds, 3)})
            timings["compile"] += ev.seconds
            t = time.perf_counter()
            out = jax.block_until_ready(prog(*args))
            timings[name] += time.perf_counter() - t
            return out

        samples = run("sampling", _sample, (n_booms, dtype), tasks, groups.task, gi, tj)
        geo = run("geometry", _geometry, (morphology,), groups, gi, samples)
        rec = run("tensions", _tensions, (morphology,), groups, gi, geo, samples)
        if compiled is not None:
            compiled(", ".join(f"{e.name} {e.source}" + (f" {e.seconds:.1f} s" if e.source != "reused" else "")
                               for e in got))
        return rec

    def _refine(self, rec, group_of, entries, members, family, morphology) -> None:
        """Re-check in float64 the trials whose float32 outcome was decided within their cell's
        ``evaluation.refine_band`` of a boundary (``kernels.ambiguous``), in place: their record
        columns are replaced by the float64 ones and ``refined`` is set. The float64 run draws
        the same samples (every draw is made in float32, see ``rbmc.models.task.standard_normal``),
        so a refined trial is the float64 reference's trial. Every chunk has REFINE_CHUNK trials
        (padded), so that one float64 program serves every batch."""
        amb = rec.pop("ambiguous")
        rec["refined"] = np.zeros(amb.size, bool)
        idx = np.flatnonzero(amb)
        if idx.size == 0:
            return
        placement = self.placement
        self.progress.stage("refining", int(idx.size), "float64 re-check near a boundary")
        t0 = time.perf_counter()
        size = placement.round(REFINE_CHUNK)  # one shape, whatever the count: no program depends on the batch
        part = dict.fromkeys(("compile", "sampling", "geometry", "tensions"), 0.0)
        with jax.enable_x64(True):
            f64 = jnp.float64
            tasks_h, slot = self.task_arrays(members, family, f64)
            groups = placement.replicate(self.group_arrays(entries, slot, morphology, f64, refine=False))
            tasks = placement.replicate(tasks_h)
            n_steps = tasks_h.positions.shape[1]
            for start in range(0, idx.size, size):
                sel = idx[start:start + size]
                gi, tj = np.zeros(size, np.int32), np.zeros(size, np.int32)
                gi[: sel.size], tj[: sel.size] = group_of[sel], rec["trial"][sel]
                out = self._chunk(morphology, n_steps, groups, tasks, placement.shard(gi), placement.shard(tj), part,
                                  f"{family}/{morphology} refine")
                for k, v in out._asdict().items():
                    if k != "ambiguous":
                        rec[k][sel] = np.asarray(v)[: sel.size]
                rec["refined"][sel] = True
                self.progress.advance(int(sel.size))
        self.timings["compile"] += part["compile"]
        self.timings["refine"] += time.perf_counter() - t0 - part["compile"]


REFINE_CHUNK = 1024  # trials re-checked together in float64


def _concat(chunks: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    chunks = [c for c in chunks if c]
    if not chunks:
        return {}
    if len(chunks) == 1:
        return {k: np.array(v) for k, v in chunks[0].items()}  # writable copies (views of device buffers are not)
    return {k: np.concatenate([c[k] for c in chunks]) for k in chunks[0]}


def _physics_stage(cfg, robot, caves, sample, groups, tasks, rec, group_of, dtype, progress=None) -> None:
    """Add the physics columns to one cell's records of a batch (in place); ``group_of`` (n,)
    gives each record's row in ``groups``; ``sample(gi, tj)`` replays the trials' draws."""
    from rbmc.mc import physics

    cols = physics.empty_columns(rec["outcome"].size)
    chosen = physics.select(rec["outcome"], group_of, cfg.physics.max_trials)
    progress = progress or NullProgress()
    progress.stage("physics", int(chosen.size), "MJX rollouts")
    for ci in np.unique(rec["cave"][chosen]):
        idx = chosen[rec["cave"][chosen] == ci]
        samples = sample(jnp.asarray(group_of[idx], jnp.int32), jnp.asarray(rec["trial"][idx], jnp.int32))
        out = physics.rollouts(cfg, robot, caves[int(ci)], groups, tasks, group_of[idx], rec["trial"][idx], samples,
                               dtype)
        for k, v in out.items():
            cols[k][idx] = v
        progress.advance(int(idx.size))
    rec.update(cols)


def _not_evaluated(label, trials: int, n_booms: int, with_physics: bool) -> dict[str, np.ndarray]:
    ci, ti, pl, mo, fa = label
    full = lambda v, dt: np.full(trials, v, dt)  # noqa: E731
    return dict(outcome=full(Outcome.NOT_EVALUATED, np.int8), failed_step=full(-1, np.int8),
                failed_boom=full(-1, np.int8), margin=full(np.nan, np.float64), log_p=full(-np.inf, np.float64),
                p_success=full(0.0, np.float64), tension=np.full((trials, n_booms), np.nan),
                tension_status=full(-1, np.int8), cone_violation=full(False, bool),
                strength_slack=full(np.nan, np.float64), refined=full(False, bool), **(_physics_empty(trials) if with_physics else {}), cave=full(ci, np.int32), task=full(ti, np.int32),
                planner=full(pl, np.int32), morphology=full(mo, np.int32), family=full(fa, np.int32),
                trial=np.arange(trials, dtype=np.int32))


def _physics_empty(n: int) -> dict:
    from rbmc.mc.physics import empty_columns

    return empty_columns(n)
