"""The bookkeeping of a Monte-Carlo batch (``rbmc.mc.evaluator.evaluate_planned``): the cells'
tasks and stances stacked into padded arrays, the trials cut into fixed-size chunks of (stance,
trial) indices, the stage programs obtained and timed, and the records split back per cell.

Axis names as in ``rbmc.mc.kernels``: G stances (groups), T tasks, N trials of a block.
"""

from __future__ import annotations

import dataclasses
import math
import time

import jax
import jax.numpy as jnp
import numpy as np

from rbmc.mc import kernels
from rbmc.mc.devices import Placement
from rbmc.mc.planning import PlannedCell
from rbmc.mc.programs import ProgramCache, ProgramEvent
from rbmc.mc.progress import Progress
from rbmc.scenario import build_robot
from rbmc.vocab import FAMILY_INDEX, MORPHOLOGIES, PLANNERS, StaticOutcome


EVALUABLE = ("optimal", "time_limit", "gap_limit", "feasible")  # plan statuses that carry a stance
#: Seconds per stage. sampling, geometry, tensions and transfer are summed over the host threads
#: that run chunks side by side (``Placement.threads``); "evaluating" is the wall time of the
#: chunk loops (every block's chunks, brought to the host) less the compile seconds inside them.
STAGE_TIMES = ("compile", "sampling", "geometry", "tensions", "transfer", "evaluating", "refine")


def capacity_of(cells: list[PlannedCell]) -> tuple[int, int]:
    """(stances, tasks) of these cells, all families together: an upper bound of any one
    (family, morphology) block of them."""
    return (sum(len(c.plans) for c in cells), sum(len(t) for c in cells for t in c.tasks.values()))


@dataclasses.dataclass
class Block:
    """One (family, morphology) of a batch: the evaluable stances of its member cells (``entries``:
    (cell, cave, task, plan); ``labels`` (G, 5) int32: cave, task, planner, morphology, family),
    where each of their N trials comes from (``cell_of``, ``group_of``, ``trial_of``, (N,)), and
    the records made so far: ``parts[cell]`` lists a cell's record dicts in order."""

    family: str
    morphology: str
    members: list[int]
    entries: list[tuple]
    labels: np.ndarray
    cell_of: np.ndarray
    group_of: np.ndarray
    trial_of: np.ndarray
    parts: dict[int, list[dict[str, np.ndarray]]]
    chunks: list[dict[str, np.ndarray]] = dataclasses.field(default_factory=list)

    @property
    def where(self) -> str:
        return f"{self.family}/{self.morphology}"

    def add(self, chunk: "Chunk", out: kernels.Records, timings: dict) -> None:
        """Bring one chunk's stage output to the host, labelled (cave, task, planner, ...)."""
        t = time.perf_counter()
        rec = {k: np.asarray(v)[: chunk.n] for k, v in out._asdict().items()}
        timings["transfer"] += time.perf_counter() - t
        lab = self.labels[chunk.gi_host[: chunk.n]]
        rec.update(cave=lab[:, 0], task=lab[:, 1], planner=lab[:, 2], morphology=lab[:, 3], family=lab[:, 4],
                   trial=chunk.tj_host[: chunk.n].copy())
        self.chunks.append(rec)

    def records(self) -> dict[str, np.ndarray]:
        """The evaluated trials' records, (N,) columns in trial order."""
        return _concat(self.chunks)


@dataclasses.dataclass(frozen=True)
class Data:
    """A block's stacked tasks and stances on the device, and its poses per task (P)."""

    tasks: kernels.Tasks
    groups: kernels.Groups
    n_steps: int


@dataclasses.dataclass(frozen=True)
class Chunk:
    """A fixed-size chunk of (stance, trial) indices: ``gi``/``tj`` on the device, the host
    copies, and ``n`` real entries from position ``start`` of the index arrays it was cut from
    (the rest pad with stance 0, trial 0 and are dropped)."""

    gi: jax.Array
    tj: jax.Array
    gi_host: np.ndarray
    tj_host: np.ndarray
    start: int
    n: int


class Batch:
    """Cells of one batch signature evaluated together: arrays, chunks, programs, timings."""

    def __init__(self, cells: list[PlannedCell], dtype_name: str, placement: Placement, programs: ProgramCache,
                 progress: Progress, capacity: tuple[int, int]):
        self.cells, self.dtype_name, self.placement, self.programs, self.progress = (
            cells, dtype_name, placement, programs, progress)
        self.capacity = capacity
        self.dtype = jnp.float64 if dtype_name == "float64" else jnp.float32
        self.refine = dtype_name == "float32"
        self.timings = dict.fromkeys(STAGE_TIMES, 0.0)
        self.events: list[dict] = []
        self.blocks_seen: list[Block] = []  # every block so far, with the records split per cell
        self.n_trials = sum(len(c.plans) * len(c.cfg.robot.morphologies) * c.cfg.tasks.trials for c in cells)
        self.n_booms = cells[0].cfg.robot.n_booms

    # -- blocks ---------------------------------------------------------------------------------------
    def blocks(self):
        """Every (family, morphology) that some cell has, with the cells that have it; the trials
        of stances that cannot be evaluated (failed plans) are recorded right away."""
        cells = self.cells
        for family in _union(c.cfg.tasks.families for c in cells):
            for morphology in _union(c.cfg.robot.morphologies for c in cells):
                members = [k for k, c in enumerate(cells)
                           if family in c.cfg.tasks.families and morphology in c.cfg.robot.morphologies]
                if members:
                    block = self._block(members, family, morphology)
                    self.blocks_seen.append(block)
                    yield block

    def _block(self, members, family, morphology) -> Block:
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
        parts = {}
        for k in members:
            cfg = self.cells[k].cfg
            if skipped[k]:
                self.progress.stage("evaluating", self.n_trials,
                                    f"{family}/{morphology}: {len(skipped[k])} stances not evaluable")
            parts[k] = [_not_evaluated(label, cfg.tasks.trials, self.n_booms, cfg.physics.enabled)
                        for label in skipped[k]]
            self.progress.advance(cfg.tasks.trials * len(skipped[k]))
        trials = np.array([self.cells[k].cfg.tasks.trials for (k, *_) in entries], dtype=np.int64)
        return Block(family, morphology, members, entries, np.asarray(labels, np.int32).reshape(-1, 5),
                     cell_of=np.repeat(np.array([k for (k, *_) in entries], dtype=np.int64), trials),
                     group_of=np.repeat(np.arange(len(entries), dtype=np.int32), trials),
                     trial_of=np.concatenate([np.arange(n, dtype=np.int32) for n in trials] or [np.zeros(0, np.int32)]),
                     parts=parts)

    # -- arrays ---------------------------------------------------------------------------------------
    def arrays(self, block: Block, dtype, refine: bool) -> Data:
        """The block's tasks and stances stacked, padded (``_bucket``) and placed on the device;
        ``refine``: give each stance its cell's refine band (float32 runs), else 0."""
        tasks, slot = self._task_arrays(block.members, block.family, dtype)
        groups = self._group_arrays(block.entries, slot, block.morphology, dtype, refine)
        return Data(self.placement.replicate(tasks), self.placement.replicate(groups), tasks.positions.shape[1])

    def _task_arrays(self, members, family, dtype) -> tuple[kernels.Tasks, dict]:
        rows, slot = [], {}
        for k in members:
            cell = self.cells[k]
            for (ci, fam), tasks in sorted(cell.tasks.items()):
                if fam != family:
                    continue
                for ti, t in enumerate(tasks):
                    slot[k, ci, ti] = len(rows)
                    rows.append((t, task_key(cell.cfg.seed, ci, fam, ti)))
        return _pad_rows(stack_tasks(rows, dtype), _bucket(max(len(rows), self.capacity[1]))), slot

    def _group_arrays(self, entries, slot, morphology, dtype, refine: bool) -> kernels.Groups:
        robots, rows = {}, []
        for (k, ci, ti, plan) in entries:
            cfg = self.cells[k].cfg
            if k not in robots:
                robots[k] = build_robot(cfg, morphology)
            rows.append((cfg, robots[k], self.cells[k].caves[ci], plan, slot[k, ci, ti]))
        return _pad_rows(stack_groups(rows, dtype, refine), _bucket(max(len(entries), self.capacity[0])))

    # -- chunks and stages ----------------------------------------------------------------------------
    def chunks(self, gi: np.ndarray, tj: np.ndarray, size: int):
        """Chunks of ``size`` (stance, trial) pairs (the last one padded)."""
        for start in range(0, gi.size, size):
            n = min(size, gi.size - start)
            g, t = np.zeros(size, np.int32), np.zeros(size, np.int32)
            g[:n], t[:n] = gi[start:start + n], tj[start:start + n]
            yield Chunk(self.placement.shard(g), self.placement.shard(t), g, t, start, n)

    def chunk_size(self, block: Block, data: Data) -> int:
        """Trials per chunk: ``evaluation.chunk_size`` poses (0: the platform's default), a multiple
        of the device count."""
        poses = self.placement.chunk_poses(self.cells[block.members[0]].cfg.evaluation.chunk_size)
        return self.placement.round(max(1, poses // data.n_steps))

    @property
    def refine_chunk(self) -> int:
        """Trials per float64 re-check chunk (``evaluation.refine_chunk``, 0: the platform's)."""
        return self.placement.refine_trials(self.cells[0].cfg.evaluation.refine_chunk)

    def compaction(self, trials: int, n_steps: int) -> bool:
        """Whether a pass over ``trials`` trials of ``n_steps`` poses solves its tension plans with
        lane compaction: on an accelerator, from COMPACT_MIN_SOLVES plans per pass (see there)."""
        return self.placement.platform != "cpu" and trials * n_steps >= COMPACT_MIN_SOLVES

    def stages(self, block: Block, data: Data, chunk: Chunk, timings: dict, announce: bool = False,
               where: str | None = None, trials: int | None = None) -> kernels.Records:
        """One chunk through sample -> geometry -> tensions, one compiled program each
        (``self.programs``). ``announce``: report on the progress whether the programs had to be
        compiled or loaded, and how each was obtained (done for a block's first chunk).
        ``trials``: the trials of the pass this chunk belongs to (default: the block's), which
        decide the tension stage's lane compaction (``compaction``)."""
        where = where or block.where
        dtype, got = data.groups.sites.dtype.type, []
        announced = []
        compact = self.compaction(block.group_of.size if trials is None else trials, data.n_steps)

        def run_stage(name, *args):
            fn, static_of = _STAGE_PROGRAMS[name]
            static = static_of(self.n_booms, dtype, block.morphology, compact)
            if announce and not announced and not self.programs.has(name, fn, static, args):
                announced.append(self.progress.stage("compiling", None, f"{where}: sample, geometry, tensions"))
            program, event = self.programs.get(name, fn, static, args)
            self._account(event, where, dtype, chunk, timings, keep=announce)
            got.append(event)
            t = time.perf_counter()
            out = jax.block_until_ready(program(*args))
            timings[name] += time.perf_counter() - t
            return out

        samples = run_stage("sampling", data.tasks, data.groups.task, chunk.gi, chunk.tj)
        geo = run_stage("geometry", data.groups, chunk.gi, samples)
        out = run_stage("tensions", data.groups, chunk.gi, geo, samples)
        if announce:
            detail = ", ".join(f"{e.name} {e.source}" + (f" {e.seconds:.1f} s" if e.source != "reused" else "")
                               for e in got)
            self.progress.stage("evaluating", self.n_trials, f"{where} ({detail})")
        return out

    def sampler(self, data: Data):
        """sample(gi, tj): the Samples of trials tj of stances gi (the physics stage replays them)."""
        static = (data.groups.sites.shape[1], data.groups.sites.dtype.type)

        def sample(gi, tj):
            args = (data.tasks, data.groups.task, gi, tj)
            return self.programs.get("sampling", _sample, static, args)[0](*args)
        return sample

    def _account(self, event: ProgramEvent, where: str, dtype, chunk: Chunk, timings: dict, keep: bool) -> None:
        if keep or event.source != "reused":
            self.events.append({"program": f"{event.name}[{where}, {np.dtype(dtype).name}, chunk {chunk.gi.shape[0]}]",
                                "source": event.source, "seconds": round(event.seconds, 3)})
        timings["compile"] += event.seconds


def task_key(seed: int, cave: int, family: str, task: int) -> np.ndarray:
    """The evaluation key (2,) uint32 of nominal task ``task`` of (cave, family) of a cell with
    this seed: fold_in(fold_in(fold_in(PRNGKey(seed), cave), family index), task); trial j's
    draws come from fold_in(key, j) (``kernels.sample``)."""
    root = jax.random.PRNGKey(seed)
    return np.asarray(jax.random.fold_in(jax.random.fold_in(jax.random.fold_in(root, cave), FAMILY_INDEX[family]),
                                         task))


def stack_tasks(rows: list[tuple], dtype) -> kernels.Tasks:
    """``kernels.Tasks`` of rows [(Task, key (2,) uint32)], one row each (T = len(rows)), unpadded."""
    f = lambda get: np.stack([get(t) for t, _ in rows]).astype(dtype)  # noqa: E731
    return kernels.Tasks(
        positions=f(lambda t: t.positions), quats=f(lambda t: t.quats), wrenches=f(lambda t: t.wrenches),
        wrench_var=f(lambda t: t.wrench_var), position_var=f(lambda t: t.position_var),
        orientation_var=f(lambda t: np.float64(t.orientation_var)),
        keys=np.stack([k for _, k in rows]))


def stack_groups(rows: list[tuple], dtype, refine: bool) -> kernels.Groups:
    """``kernels.Groups`` of rows [(cfg, robot, cave, plan, task row)], one stance each (G =
    len(rows)), unpadded; ``plan`` needs ``assignment`` (n,) and ``upper`` (n,) N; ``refine``:
    the cell's refine band (float32 runs), else 0."""
    cols = {k: [] for k in kernels.Groups._fields}
    for (cfg, robot, cave, plan, task_row) in rows:
        a = np.asarray(plan.assignment)
        cols["task"].append(task_row)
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
    return kernels.Groups(**{k: np.asarray(np.stack(v), kinds.get(k, dtype)) for k, v in cols.items()})


def _sample(n_booms, dtype, tasks, group_task, gi, tj):
    return kernels.sample(tasks, group_task[gi], tj, n_booms, dtype)


def _geometry(morphology, groups, gi, s):
    return kernels.geometry(morphology, groups, gi, s)


def _tensions(morphology, compact, groups, gi, g, s):
    return kernels.tensions_and_outcomes(morphology, groups, gi, g, s, compact=compact)


#: Each stage's function and its static arguments (from the boom count, dtype, morphology and
#: the tension stage's lane compaction).
_STAGE_PROGRAMS = {
    "sampling": (_sample, lambda n_booms, dtype, morphology, compact: (n_booms, dtype)),
    "geometry": (_geometry, lambda n_booms, dtype, morphology, compact: (morphology,)),
    "tensions": (_tensions, lambda n_booms, dtype, morphology, compact: (morphology, compact)),
}

COMPACT_MIN_SOLVES = 30_000_000
"""Tension plans (trials x poses) from which a pass compacts its tension stage's lanes (on an
accelerator). Compaction compiles one copy of the interior-point iteration per stage: per tension
program at Fig. 7's chunk sizes on one H100 it adds 4-5 s of compile for cables and ~10 s for booms
and saves 5.5e-8 s (cables) to 1.3e-7 s (booms) per plan (results/bench/
tension-h100-compaction-stages.json), so it pays from ~8e7 plans per program with an empty
compilation cache and from ~1e7 once the programs are on disk; 3e7 lies between. A float64
re-check pass (a few thousand trials) never compacts."""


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


def _concat(chunks: list[dict[str, np.ndarray]]) -> dict[str, np.ndarray]:
    chunks = [c for c in chunks if c]
    if not chunks:
        return {}
    if len(chunks) == 1:
        return {k: np.array(v) for k, v in chunks[0].items()}  # writable copies (views of device buffers are not)
    return {k: np.concatenate([c[k] for c in chunks]) for k in chunks[0]}


def _not_evaluated(label, trials: int, n_booms: int, with_physics: bool) -> dict[str, np.ndarray]:
    """Records of the trials of a stance that was not planned (status "error", no assignment)."""
    from rbmc.mc.physics import empty_columns

    ci, ti, pl, mo, fa = label
    full = lambda v, dt: np.full(trials, v, dt)  # noqa: E731
    return dict(outcome=full(StaticOutcome.NOT_EVALUATED, np.int8), failed_step=full(-1, np.int8),
                failed_boom=full(-1, np.int8), margin=full(np.nan, np.float64), log_p=full(-np.inf, np.float64),
                p_success=full(0.0, np.float64), tension=np.full((trials, n_booms), np.nan),
                tension_status=full(-1, np.int8), cone_violation=full(False, bool),
                strength_slack=full(np.nan, np.float64), refined=full(False, bool),
                **(empty_columns(trials) if with_physics else {}), cave=full(ci, np.int32), task=full(ti, np.int32),
                planner=full(pl, np.int32), morphology=full(mo, np.int32), family=full(fa, np.int32),
                trial=np.arange(trials, dtype=np.int32))
