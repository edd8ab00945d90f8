"""One sweep cell of the Monte-Carlo study: caves -> tasks -> stances -> trial batches -> records.

``evaluate_cell`` is the pipeline of DESIGN.md; it reads like the paper's Section III-D: plan the
stances (cached), then for each (task family, morphology) run the trial chunks through the batched
stages (sample, geometry, tensions and outcomes) and collect per-trial records.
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
from rbmc.mc.outcomes import Outcome
from rbmc.mc.progress import NullProgress, Progress, as_progress
from rbmc.mc.scenario import FAMILY_INDEX, build_caves, build_robot, build_tasks
from rbmc.plan.stance import StancePlan, plan_stance

FAMILIES = list(FAMILY_INDEX)
PLANNERS = ["naive", "optimal"]
MORPHOLOGIES = ["cable", "boom"]
LABELS = {"planner": PLANNERS, "morphology": MORPHOLOGIES, "family": FAMILIES}
EVALUABLE = ("optimal", "time_limit", "gap_limit", "feasible")  # plan statuses that carry a stance


@dataclasses.dataclass
class CellResult:
    records: dict[str, np.ndarray]
    stances: list[dict]
    timings: dict[str, float]
    dtype: str
    device: str


def enable_compilation_cache() -> None:
    """Keep compiled XLA programs on disk (JAX's persistent cache) so that repeated runs and sweep
    cells of the same shapes skip compilation: the tension planner's programs take ~10 s each to
    compile on 2 CPU cores. RBMC_JAX_CACHE overrides the folder; RBMC_JAX_CACHE=off disables it."""
    import os

    folder = os.environ.get("RBMC_JAX_CACHE", os.path.join(os.path.expanduser("~"), ".cache", "rbmc", "jax"))
    if folder.lower() in ("", "off", "0", "none"):
        return
    if jax.config.jax_compilation_cache_dir is None:
        jax.config.update("jax_compilation_cache_dir", folder)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)


def resolve_dtype(cfg: Config) -> str:
    if cfg.evaluation.dtype != "auto":
        return cfg.evaluation.dtype
    return "float64" if jax.default_backend() == "cpu" else "float32"


def plan_stances(cfg: Config, caves, cache_dir: str | None, progress: Progress | None = None):
    """Plan every (cave, family, task, planner) stance with the cable model (the paper's planner
    has no boom variant; booms reuse the stance). Returns (tasks, plans) keyed by
    (cave, family) -> [Task] and (cave, family, task, planner) -> StancePlan. ``progress`` gets the
    "planning" stage, one advance per stance."""
    robot = build_robot(cfg, "cable")
    p = cfg.planning
    progress = progress or NullProgress()
    progress.stage("planning", len(caves) * len(cfg.tasks.families) * cfg.tasks.count * len(p.planners))
    tasks, plans = {}, {}
    for ci, cave in enumerate(caves):
        for family in cfg.tasks.families:
            tasks[ci, family] = build_tasks(cfg, robot, family, ci)
            for ti, task in enumerate(tasks[ci, family]):
                for planner in p.planners:
                    t0 = time.perf_counter()
                    try:
                        plans[ci, family, ti, planner] = plan_stance(
                            robot, cave, task, planner, formulation=p.formulation, quality=p.quality,
                            confidence=p.confidence, solver=p.solver, time_limit=p.time_limit,
                            cache_dir=cache_dir if p.cache else None)
                    except Exception as e:  # a crashed solve: status "error", its trials NOT_EVALUATED
                        plans[ci, family, ti, planner] = _error_plan(robot.n_booms, planner, p, e, t0)
                    progress.advance(1)
    return tasks, plans


def _error_plan(n_booms: int, planner: str, p, exc: Exception, t0: float) -> StancePlan:
    """The record of a stance solve that raised (never cached, so a re-run retries it)."""
    none = np.full(n_booms, -1, np.int64)
    return StancePlan(assignment=none, metric=-math.inf, status="error", gap=math.nan, bound=math.nan,
                      solve_time_s=time.perf_counter() - t0, method=planner, formulation=p.formulation,
                      solver=p.solver, incumbent_source="solver", quality=np.zeros(n_booms),
                      upper=np.zeros(n_booms), quality_model=p.quality,
                      details={"error": f"{type(exc).__name__}: {exc}"})


def _task_arrays(cfg: Config, tasks_by_cave, family: str, dtype) -> tuple[kernels.Tasks, dict]:
    root = jax.random.PRNGKey(cfg.seed)
    rows, slot = [], {}
    for (ci, fam), tasks in sorted(tasks_by_cave.items()):
        if fam != family:
            continue
        for ti, t in enumerate(tasks):
            key = jax.random.fold_in(jax.random.fold_in(jax.random.fold_in(root, ci), FAMILY_INDEX[fam]), ti)
            slot[ci, ti] = len(rows)
            rows.append((t, np.asarray(key)))
    f = lambda get: jnp.asarray(np.stack([get(t) for t, _ in rows]), dtype)  # noqa: E731
    arrays = kernels.Tasks(
        positions=f(lambda t: t.positions), quats=f(lambda t: t.quats), wrenches=f(lambda t: t.wrenches),
        wrench_var=f(lambda t: t.wrench_var), position_var=f(lambda t: t.position_var),
        orientation_var=f(lambda t: np.float64(t.orientation_var)),
        keys=jnp.asarray(np.stack([k for _, k in rows])),
    )
    return arrays, slot


def _group_arrays(caves, entries, slot, dtype) -> kernels.Groups:
    cols = {k: [] for k in kernels.Groups._fields}
    for (ci, ti, plan) in entries:
        cave, a = caves[ci], np.asarray(plan.assignment)
        cols["task"].append(slot[ci, ti])
        cols["sites"].append(cave.positions[a])
        cols["normals"].append(cave.normals[a])
        cols["fn"].append(cave.normal_force[a])
        cols["ft"].append(cave.transverse_force[a])
        cols["sn"].append(cave.normal_stdev[a])
        cols["st"].append(cave.transverse_stdev[a])
        cols["upper"].append(np.asarray(plan.upper))
    return kernels.Groups(**{k: jnp.asarray(np.stack(v), jnp.int32 if k == "task" else dtype) for k, v in cols.items()})


class _Stages:
    """The three jitted stages of one (family, morphology) batch, compiled once per shape."""

    def __init__(self, setup, attachments, cone_axes, n_booms, dtype):
        self.sample = jax.jit(lambda t, k, j: kernels.sample(t, k, j, n_booms, dtype))
        self.geometry = jax.jit(lambda grp, gi, s: kernels.geometry(setup, attachments, cone_axes, grp, gi, s))
        self.finish = jax.jit(lambda g, s: kernels.tensions_and_outcomes(setup, g, s))


def evaluate_cell(cfg: Config, *, cache_dir: str | None = None,
                  progress: Progress | Callable[[int], None] | None = None,
                  placement: Placement | None = None) -> CellResult:
    """Evaluate one cell; ``progress`` receives its stage events (``rbmc.mc.progress``; a plain
    callable gets the number of trials of each finished chunk)."""
    progress = as_progress(progress)
    timings = {"planning": 0.0, "compile": 0.0, "sampling": 0.0, "geometry": 0.0, "tensions": 0.0,
               "transfer": 0.0, "refine": 0.0}
    dtype_name = resolve_dtype(cfg)
    if dtype_name == "float64":
        jax.config.update("jax_enable_x64", True)  # the float64 reference path needs x64 arrays
    dtype = jnp.float64 if dtype_name == "float64" else jnp.float32
    placement = placement or Placement.create(cfg.evaluation.shard)
    refine_band = cfg.evaluation.refine_band if dtype_name == "float32" else 0.0
    enable_compilation_cache()

    t0 = time.perf_counter()
    caves = build_caves(cfg)
    tasks, plans = plan_stances(cfg, caves, cache_dir, progress)
    timings["planning"] = time.perf_counter() - t0
    stances = [dict(cave=ci, family=fam, task=ti, planner=pl, **plans[ci, fam, ti, pl].to_dict())
               for (ci, fam, ti, pl) in plans]

    chunks: list[dict[str, np.ndarray]] = []
    trials = cfg.tasks.trials
    n_trials = len(plans) * len(cfg.robot.morphologies) * trials  # every record of the cell
    for family in cfg.tasks.families:
        task_arrays, slot = _task_arrays(cfg, tasks, family, dtype)
        n_steps = task_arrays.positions.shape[1]
        per_chunk = placement.round(max(1, cfg.evaluation.chunk_size // n_steps))
        for morphology in cfg.robot.morphologies:
            robot = build_robot(cfg, morphology)
            setup = kernels.StaticSetup(
                morphology=morphology, shoulder=robot.total_shoulder(), cos_cone=math.cos(robot.cone_half_angle),
                cone_check=cfg.evaluation.cone_check, constant_strength=cfg.evaluation.strength == "constant",
                t_max=robot.t_max, refine_band=refine_band)
            entries, labels, skipped = [], [], []
            for (ci, fam, ti, pl), plan in plans.items():
                if fam != family:
                    continue
                label = (ci, ti, PLANNERS.index(pl), MORPHOLOGIES.index(morphology), FAMILY_INDEX[family])
                if plan.status in EVALUABLE and np.all(np.asarray(plan.assignment) >= 0):
                    entries.append((ci, ti, plan))
                    labels.append(label)
                else:
                    skipped.append(label)
            if skipped:
                progress.stage("evaluating", n_trials, f"{family}/{morphology}: {len(skipped)} stances not evaluable")
            for label in skipped:
                chunks.append(_not_evaluated(label, trials, robot.n_booms, cfg.physics.enabled))
                progress.advance(trials)
            if not entries:
                continue
            groups = placement.replicate(_group_arrays(caves, entries, slot, dtype))
            tasks_dev = placement.replicate(task_arrays)
            stages = _Stages(setup, jnp.asarray(robot.attachments, dtype), jnp.asarray(robot.cone_axes, dtype),
                             robot.n_booms, dtype)
            total = len(entries) * trials
            group_of = np.repeat(np.arange(len(entries), dtype=np.int32), trials)
            trial_of = np.tile(np.arange(trials, dtype=np.int32), len(entries))
            batch_chunks = []
            where = f"{family}/{morphology}"
            entered = []  # "evaluating" entered for this batch, once its programs are compiled
            hooks = dict(compiling=lambda: progress.stage("compiling", None, f"{where}: sample, geometry, tensions"),
                         compiled=lambda: entered.append(progress.stage("evaluating", n_trials, where)))
            for start in range(0, total, per_chunk):
                stop = min(start + per_chunk, total)
                gi = np.zeros(per_chunk, np.int32)
                tj = np.zeros(per_chunk, np.int32)
                gi[: stop - start], tj[: stop - start] = group_of[start:stop], trial_of[start:stop]
                gi_d, tj_d = placement.shard(gi), placement.shard(tj)
                rec = _run_chunk(stages, groups, tasks_dev, gi_d, tj_d, timings, **hooks)
                t = time.perf_counter()
                rec = {k: np.asarray(v)[: stop - start] for k, v in rec._asdict().items()}
                timings["transfer"] += time.perf_counter() - t
                lab = np.asarray(labels, np.int32)[gi[: stop - start]]
                rec.update(cave=lab[:, 0], task=lab[:, 1], planner=lab[:, 2], morphology=lab[:, 3], family=lab[:, 4],
                           trial=tj[: stop - start].copy())
                batch_chunks.append(rec)
                if not entered:  # nothing was compiled
                    hooks["compiled"]()
                progress.advance(stop - start)

            def float64_stages(setup=setup, robot=robot, entries=entries, family=family):
                f64 = jnp.float64
                return (_Stages(dataclasses.replace(setup, refine_band=0.0), jnp.asarray(robot.attachments, f64),
                                jnp.asarray(robot.cone_axes, f64), robot.n_booms, f64),
                        placement.replicate(_group_arrays(caves, entries, slot, f64)),
                        placement.replicate(_task_arrays(cfg, tasks, family, f64)[0]))

            _refine_ambiguous(batch_chunks, group_of, float64_stages, placement, timings, enabled=refine_band > 0,
                              progress=progress)
            if cfg.physics.enabled:
                t = time.perf_counter()
                _physics_stage(cfg, robot, caves, stages, groups, tasks_dev, batch_chunks, group_of, dtype, progress)
                timings["physics"] = timings.get("physics", 0.0) + time.perf_counter() - t
            chunks.extend(batch_chunks)
    records = {k: np.concatenate([c[k] for c in chunks]) for k in chunks[0]} if chunks else {}
    progress.stage("done")
    return CellResult(records, stances, timings, dtype_name, placement.describe())


REFINE_CHUNK = 4096  # trials re-checked together in float64 (a power of two)


def _refine_ambiguous(batch_chunks, group_of, float64_stages, placement, timings, enabled: bool,
                      progress: Progress | None = None) -> None:
    """Re-check in float64 the trials of one batch whose float32 outcome was decided within
    ``evaluation.refine_band`` of a boundary (``kernels.ambiguous``), in place: their record
    columns are replaced by the float64 ones and ``refined`` is set. The float64 run draws the
    same samples (every draw is made in float32, see ``rbmc.models.task.standard_normal``), so a
    refined trial is the float64 reference's trial. Chunks are padded to a power of two (at least
    256, at most REFINE_CHUNK) so that few float64 programs are compiled."""
    amb = np.concatenate([c.pop("ambiguous") for c in batch_chunks])
    for c in batch_chunks:
        c["refined"] = np.zeros(c["outcome"].size, bool)
    idx = np.flatnonzero(amb) if enabled else np.zeros(0, np.int64)
    if idx.size == 0:
        return
    progress = progress or NullProgress()
    progress.stage("refining", int(idx.size), "float64 re-check near a boundary")
    t0 = time.perf_counter()
    ends = np.cumsum([c["outcome"].size for c in batch_chunks])
    trial = np.concatenate([c["trial"] for c in batch_chunks])
    size = placement.round(min(REFINE_CHUNK, max(256, 1 << int(idx.size - 1).bit_length())))
    part = {"compile": 0.0, "sampling": 0.0, "geometry": 0.0, "tensions": 0.0}
    with jax.enable_x64(True):
        stages, groups, tasks = float64_stages()
        for start in range(0, idx.size, size):
            sel = idx[start:start + size]
            gi, tj = np.zeros(size, np.int32), np.zeros(size, np.int32)
            gi[: sel.size], tj[: sel.size] = group_of[sel], trial[sel]
            rec = _run_chunk(stages, groups, tasks, placement.shard(gi), placement.shard(tj), part)
            rec = {k: np.asarray(v)[: sel.size] for k, v in rec._asdict().items() if k != "ambiguous"}
            which = np.searchsorted(ends, sel, side="right")
            for ci in np.unique(which):
                rows = which == ci
                local = sel[rows] - (ends[ci - 1] if ci else 0)
                chunk = batch_chunks[ci]
                for k, v in rec.items():
                    if not chunk[k].flags.writeable:  # a view of a device buffer
                        chunk[k] = np.array(chunk[k])
                    chunk[k][local] = v[rows]
                chunk["refined"][local] = True
            progress.advance(int(sel.size))
    timings["compile"] += part["compile"]
    timings["refine"] += time.perf_counter() - t0 - part["compile"]


def _physics_stage(cfg, robot, caves, stages, groups, tasks, batch_chunks, group_of, dtype, progress=None) -> None:
    """Add the physics columns to the batch's record chunks (in place)."""
    from rbmc.mc import physics

    rec = {k: np.concatenate([c[k] for c in batch_chunks]) for k in ("outcome", "cave", "trial")}
    gidx = group_of[: rec["outcome"].size]
    cols = physics.empty_columns(rec["outcome"].size)
    chosen = physics.select(rec["outcome"], gidx, cfg.physics.max_trials)
    progress = progress or NullProgress()
    progress.stage("physics", int(chosen.size), "MJX rollouts")
    for ci in np.unique(rec["cave"][chosen]):
        idx = chosen[rec["cave"][chosen] == ci]
        gi, tj = jnp.asarray(gidx[idx]), jnp.asarray(rec["trial"][idx])
        samples = stages.sample(tasks, jnp.take(groups.task, gi), tj)
        out = physics.rollouts(cfg, robot, caves[int(ci)], groups, tasks, gidx[idx], rec["trial"][idx], samples, dtype)
        for k, v in out.items():
            cols[k][idx] = v
        progress.advance(int(idx.size))
    start = 0
    for c in batch_chunks:
        n = c["outcome"].size
        c.update({k: v[start:start + n] for k, v in cols.items()})
        start += n


def _run_chunk(stages: _Stages, groups, tasks, gi, tj, timings, compiling=None, compiled=None) -> kernels.Records:
    """One chunk through the three stages, compiling each on first use; ``compiling()`` is called
    before the first program is compiled and ``compiled()`` after the last (progress stages)."""
    def timed(name, fn, *args):
        if not hasattr(fn, "_compiled"):
            if compiling and name == "sampling":
                compiling()
            t = time.perf_counter()
            fn._compiled = fn.lower(*args).compile()
            timings["compile"] += time.perf_counter() - t
            if compiled and name == "tensions":
                compiled()
        t = time.perf_counter()
        out = jax.block_until_ready(fn._compiled(*args))
        timings[name] += time.perf_counter() - t
        return out

    k = jnp.take(groups.task, gi)
    samples = timed("sampling", stages.sample, tasks, k, tj)
    geo = timed("geometry", stages.geometry, groups, gi, samples)
    return timed("tensions", stages.finish, geo, samples)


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
