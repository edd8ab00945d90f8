"""Stance planning of sweep cells: in this process, or in a pool of worker processes.

``plan_stances`` plans every (cave, family, task, planner) stance of one cell (the paper's
planners, cable model). ``StancePlanner`` does it for many cells at once: each (cell, cave) is a
job for a process pool (``planning.workers``), the jobs share the run's stance cache, and cells
are handed to the evaluator as soon as all their caves are planned (``ready``), so evaluation of
the first cells overlaps planning of the rest. A cave whose planning inputs equal an earlier
job's (a sweep over a parameter the planner does not read) is planned once: its job is submitted
after the first one finished, so it reads the cache.

Worker processes are started with "spawn" (JAX is not fork-safe); each imports rbmc once and
plans many caves. The pool never changes results: plans are the same wherever they are made
(``tests/mc/test_planning.py``).
"""

from __future__ import annotations

import concurrent.futures as cf
from concurrent.futures.process import BrokenProcessPool
import contextlib
import dataclasses
import math
import multiprocessing
import os
import sys
import threading
import time
import numpy as np

from rbmc.config import Config
from rbmc.mc.progress import NullProgress, Progress
from rbmc.plan.stance import StancePlan, cached_stance, plan_stance
from rbmc.scenario import build_caves, build_robot, build_tasks, margin_args


@dataclasses.dataclass
class PlannedCell:
    """One cell, ready to evaluate: its config, caves, nominal tasks (cave, family) -> [Task],
    stance plans (cave, family, task, planner) -> StancePlan; planning_s: the wall time of its
    stance solves, s (summed over its caves, which may have been planned in parallel); ready_s:
    seconds from the planner's start until all its stances were there (time to stances)."""

    cfg: Config
    caves: list
    tasks: dict
    plans: dict
    planning_s: float
    ready_s: float = 0.0


def plan_cave(cfg: Config, cave, cave_index: int, cache_dir: str | None,
              progress: Progress | None = None, cache_only: bool = False,
              defer_selection: bool = False) -> tuple[dict, dict] | None:
    """Plan every (family, task, planner) stance of one cave. Returns (tasks, plans) keyed by
    (cave, family) and (cave, family, task, planner). A solve that raises becomes a plan of status
    "error" (never cached), whose trials are not evaluated. ``cache_only``: read the plans from
    the cache, None if one is missing (nothing is planned). ``defer_selection``: a robust stance
    is left as a ``DeferredSelection`` holding its top-K candidates (a CPU worker's job for a
    parent on an accelerator, which runs the selection: ``resolve_deferred``)."""
    robot = build_robot(cfg, "cable")
    p = cfg.planning
    progress = progress or NullProgress()
    tasks, plans = {}, {}
    for family in cfg.tasks.families:
        tasks[cave_index, family] = build_tasks(cfg, robot, family, cave_index)
        for ti, task in enumerate(tasks[cave_index, family]):
            for planner in p.planners:
                t0 = time.perf_counter()
                args = dict(formulation=p.formulation, quality=p.quality, confidence=p.confidence, solver=p.solver,
                            time_limit=p.time_limit, **(margin_args(cfg) if planner == "optimal" else {}))
                cache = cache_dir if p.cache else None
                if planner == "robust" and defer_selection and not cache_only:
                    from rbmc.mc.robust import candidate_pools

                    try:
                        pools = candidate_pools(cfg, robot, cave, task, cache)
                        plan = DeferredSelection(pools, time.perf_counter() - t0)
                    except Exception as e:
                        plan = _error_plan(robot.n_booms, planner, p, e, t0)
                    progress.advance(1)
                elif planner == "robust":  # top-K optimal stances scored by simulation (rbmc.mc.robust)
                    from rbmc.mc.robust import plan_robust

                    try:
                        plan = plan_robust(cfg, robot, cave, task, cave_index, family, ti, cache, cache_only)
                    except Exception as e:
                        if cache_only:
                            return None
                        plan = _error_plan(robot.n_booms, planner, p, e, t0)
                    if plan is None:
                        return None
                    if not cache_only:
                        progress.advance(1)
                elif cache_only:
                    plan = cached_stance(robot, cave, task, planner, cache_dir=cache_dir, **args) if p.cache else None
                    if plan is None:
                        return None
                else:
                    try:
                        plan = plan_stance(robot, cave, task, planner, cache_dir=cache_dir if p.cache else None, **args)
                    except Exception as e:  # a crashed solve: status "error", its trials NOT_EVALUATED
                        plan = _error_plan(robot.n_booms, planner, p, e, t0)
                    progress.advance(1)
                plans[cave_index, family, ti, planner] = plan
    return tasks, plans


@dataclasses.dataclass
class DeferredSelection:
    """A robust stance whose selection is still to run: its top-K optimal plans (``candidates``,
    ``rbmc.mc.robust.candidate_pools``) and the seconds those searches took (``search_s``, in the
    process that made them)."""

    candidates: list[StancePlan]
    search_s: float


def resolve_deferred(cfg: Config, cave, cave_index: int, tasks: dict, plans: dict, cache_dir: str | None) -> None:
    """Run, in this process, the selection of every ``DeferredSelection`` in ``plans`` (in place):
    each becomes the robust StancePlan that ``plan_cave`` would have made (the same candidates,
    trials and choice), or an "error" plan if the selection raises."""
    from rbmc.mc.robust import plan_robust

    robot = build_robot(cfg, "cable")
    for key, plan in list(plans.items()):
        if not isinstance(plan, DeferredSelection):
            continue
        _, family, ti, planner = key
        t0 = time.perf_counter()
        try:
            plans[key] = plan_robust(cfg, robot, cave, tasks[cave_index, family][ti], cave_index, family, ti,
                                     cache_dir, candidates=plan.candidates, search_s=plan.search_s)
        except Exception as e:
            plans[key] = _error_plan(robot.n_booms, planner, cfg.planning, e, t0)


def n_stances(cfg: Config) -> int:
    """Stances one cell plans: caves x families x tasks x planners."""
    return cfg.caves.count * len(cfg.tasks.families) * cfg.tasks.count * len(cfg.planning.planners)


def n_tasks(cfg: Config) -> int:
    """Nominal tasks of one cell: caves x families x tasks."""
    return cfg.caves.count * len(cfg.tasks.families) * cfg.tasks.count


def plan_stances(cfg: Config, caves, cache_dir: str | None, progress: Progress | None = None):
    """Plan every (cave, family, task, planner) stance of one cell in this process, with the
    cable model (the paper's planner has no boom variant; booms reuse the stance). Returns
    (tasks, plans) keyed by (cave, family) -> [Task] and (cave, family, task, planner) ->
    StancePlan. ``progress`` gets the "planning" stage, one advance per stance."""
    progress = progress or NullProgress()
    progress.stage("planning", len(caves) * len(cfg.tasks.families) * cfg.tasks.count * len(cfg.planning.planners))
    tasks, plans = {}, {}
    for ci, cave in enumerate(caves):
        t, p = plan_cave(cfg, cave, ci, cache_dir, progress)
        tasks.update(t)
        plans.update(p)
    return tasks, plans


def _error_plan(n_booms: int, planner: str, p, exc: Exception, t0: float) -> StancePlan:
    """The record of a stance solve that raised (never cached, so a re-run retries it)."""
    none = np.full(n_booms, -1, np.int64)
    return StancePlan(assignment=none, metric=-math.inf, status="error", gap=math.nan, bound=math.nan,
                      solve_time_s=time.perf_counter() - t0, method=planner, formulation=p.formulation,
                      solver=p.solver, incumbent_source="solver", quality=np.zeros(n_booms),
                      upper=np.zeros(n_booms), quality_model=p.quality,
                      details={"error": f"{type(exc).__name__}: {exc}"})


def plan_inputs_digests(cfg: Config) -> list[str]:
    """Per cave of a cell config: a content hash of everything its stance plans depend on (the
    cable robot, the cave, its nominal tasks, the planning settings). Caves with equal digests are
    planned once per run. The digest only saves duplicate work: a cell whose plans are missing
    from the cache plans them itself, so a too-coarse digest costs time, never correctness."""
    from rbmc.plan.stance.cache import content_key

    robot = build_robot(cfg, "cable")
    digests = []
    for ci, cave in enumerate(build_caves(cfg)):
        tasks = {f: [[t.positions, t.quats, t.wrenches, t.directions] for t in build_tasks(cfg, robot, f, ci)]
                 for f in cfg.tasks.families}
        digests.append(content_key(
            robot=[robot.attachments, robot.cone_axes, robot.cone_half_angle, robot.t_max],
            cave=[cave.positions, cave.normals, cave.normal_force, cave.transverse_force, cave.normal_stdev,
                  cave.transverse_stdev], tasks=tasks, planning=cfg.planning.model_dump(mode="json")))
    return digests


def resolve_workers(workers: int | str, n_jobs: int) -> int:
    """Worker processes for ``n_jobs`` planning jobs: "auto" is one per CPU core (at most one per
    job); 1 plans in this process."""
    if workers == "auto":
        workers = os.cpu_count() or 1
    return max(1, min(int(workers), n_jobs))


def _worker_init(compilation_cache: str | None = None, search_threads: int = 1) -> None:
    """A planning worker's entry: CPU only, the parent's persistent compilation cache (its folder,
    or None when the parent has none: the entry point's choice, made once), ``search_threads``
    threads for the exact stance search's compiled loops (``rbmc.plan.stance.search_kernels``;
    the pool's workers share the cores), and exit with the parent."""
    # numba reads it when first imported, which is after this (the search imports it lazily); a
    # value the user set is kept
    os.environ.setdefault("NUMBA_NUM_THREADS", str(max(1, int(search_threads))))
    import jax

    # The planner's few array ops run on the CPU: on a GPU machine every worker would otherwise
    # start a CUDA backend and preallocate 75 % of the GPU's memory (JAX's default), which the
    # evaluating parent holds already. (A worker is a process of its own: this is its entry.)
    jax.config.update("jax_platforms", "cpu")
    # The robust planner's selection compiles the evaluator's stage programs in every worker: with
    # the parent's cache a worker loads what an earlier pool (an earlier run or variant) compiled.
    if compilation_cache is not None:
        from rbmc.mc.programs import enable_compilation_cache

        os.environ["RBMC_JAX_CACHE"] = compilation_cache
        enable_compilation_cache()
    # A parent killed outright (SIGKILL) never closes the pool: without this an idle worker would
    # wait for work forever, holding its memory. Once the parent is gone the worker's parent pid
    # changes (reparented), and the worker exits.
    parent = os.getppid()
    threading.Thread(target=_exit_with_parent, args=(parent,), daemon=True).start()


def _exit_with_parent(parent: int) -> None:
    while os.getppid() == parent:
        time.sleep(1.0)
    os._exit(0)


@contextlib.contextmanager
def _main_module_hidden():
    """Start spawned workers without re-running the caller's script: "spawn" imports the parent's
    __main__ in every worker (by module name or file), which re-executes a script that has no
    ``if __name__ == "__main__"`` guard. The workers need only rbmc, so __main__'s spec and file
    are hidden while a worker may start."""
    main = sys.modules.get("__main__")
    saved = {k: getattr(main, k) for k in ("__spec__", "__file__") if main is not None and hasattr(main, k)}
    try:
        for k in saved:
            if k == "__spec__":
                main.__spec__ = None
            else:
                delattr(main, k)
        yield
    finally:
        for k, v in saved.items():
            setattr(main, k, v)


def _pool_job(cfg: Config, cave_index: int, cache_dir: str | None,
              defer_selection: bool = False) -> tuple[dict, dict, float]:
    """A worker's job: plan one cave of one cell. Returns (tasks, plans, seconds)."""
    t0 = time.perf_counter()
    cave = build_caves(cfg)[cave_index]
    tasks, plans = plan_cave(cfg, cave, cave_index, cache_dir, defer_selection=defer_selection)
    return tasks, plans, time.perf_counter() - t0


class StancePlanner:
    """Plans many cells' stances, in parallel across (cell, cave) jobs; use as a context manager.

    cells: [(key, Config)]; cache_dir: the shared stance cache (None: the configs' planning.cache
    is ignored and nothing is cached); workers: ``planning.workers`` of the run ("auto" or an
    int; 1: plan in this process, lazily, cell by cell as ``ready`` is called); progress: the
    "planning" stage over every stance of every cell. ``ready()`` blocks until at least one cell
    is planned and returns every cell planned by then, in the order given, as [(key, PlannedCell
    or the exception that stopped it)]; [] once all cells were returned.

    The workers run on the CPU. A robust stance's selection (simulation, rbmc.mc.robust) runs in
    the worker too, unless ``select_here``: then the worker makes the top-K candidates and this
    process runs the selection when the cave comes back (``resolve_deferred``). Default (None):
    select here when JAX's default backend is not the CPU (an accelerator's selection is many
    times faster than a CPU worker's), in the workers otherwise. Plans are the same either way."""

    def __init__(self, cells: list[tuple[object, Config]], cache_dir: str | None, workers: int | str = "auto",
                 progress: Progress | None = None, select_here: bool | None = None):
        self.started = time.perf_counter()
        self.cells = list(cells)
        self.cache_dir = cache_dir
        self.progress = progress or NullProgress()
        self._returned: set[int] = set()
        self._caves: dict[int, list] = {}
        self._errors: dict[int, BaseException] = {}
        for i, (_, cfg) in enumerate(self.cells):
            try:
                self._caves[i] = build_caves(cfg)
            except Exception as e:  # e.g. an unreadable sites file: that cell fails, the others go on
                self._errors[i] = e
        self.progress.stage("planning", sum(n_stances(cfg) for i, (_, cfg) in enumerate(self.cells)
                                            if i in self._caves))
        self._pool = None
        self._parts: dict[int, dict[int, tuple[dict, dict, float]]] = {i: {} for i in self._caves}
        self._read_cached()
        n_jobs = sum(len(c) - len(self._parts[i]) for i, c in self._caves.items())
        self.workers = resolve_workers(workers, n_jobs)
        self._futures: dict[cf.Future, tuple[int, int]] = {}
        self._deferred: dict[str, list[tuple[int, int]]] = {}  # digest -> jobs waiting for its first plan
        self._digest_of: dict[tuple[int, int], str] = {}
        self._broken = False  # a worker died: the pool takes no more jobs, the rest is planned here
        import jax

        self.select_here = jax.default_backend() != "cpu" if select_here is None else bool(select_here)
        if self.workers > 1:
            ctx = multiprocessing.get_context("spawn")

            self._pool = cf.ProcessPoolExecutor(self.workers, mp_context=ctx, initializer=_worker_init,
                                                initargs=(jax.config.jax_compilation_cache_dir,
                                                          max(1, (os.cpu_count() or 1) // self.workers)))
            self._submit_all()

    def _read_cached(self) -> None:
        """Take the caves whose plans are all in the cache now (a resumed or re-run sweep): reading
        them here is faster than starting a worker."""
        for i, caves in self._caves.items():
            cfg = self.cells[i][1]
            if self._cache_for(cfg) is None:
                continue
            for ci, cave in enumerate(caves):
                t0 = time.perf_counter()
                try:
                    part = plan_cave(cfg, cave, ci, self._cache_for(cfg), cache_only=True)
                except Exception:  # e.g. a task that cannot be built: its planning job reports it
                    part = None
                if part is not None:
                    self._parts[i][ci] = (*part, time.perf_counter() - t0)
                    self.progress.advance(len(part[1]))

    # -- pool ----------------------------------------------------------------------------------
    def _cache_for(self, cfg: Config) -> str | None:
        return self.cache_dir if cfg.planning.cache else None

    def _submit_all(self) -> None:
        first: set[str] = set()
        for i, (_, cfg) in enumerate(self.cells):
            if i not in self._caves:
                continue
            digests = plan_inputs_digests(cfg) if self._cache_for(cfg) else [None] * len(self._caves[i])
            for ci, digest in enumerate(digests):
                if ci in self._parts[i]:  # read from the cache
                    continue
                if digest is not None and digest in first:
                    self._deferred.setdefault(digest, []).append((i, ci))
                    continue
                if digest is not None:
                    first.add(digest)
                    self._digest_of[i, ci] = digest
                self._submit(i, ci)

    def _submit(self, i: int, ci: int) -> None:
        cfg = self.cells[i][1]
        if not self._broken:
            try:
                with _main_module_hidden():  # a submit may start a worker
                    self._futures[self._pool.submit(_pool_job, cfg, ci, self._cache_for(cfg),
                                                    self.select_here)] = (i, ci)
                return
            except BrokenProcessPool:  # a worker died: the pool takes no more jobs
                self._broken = True
        self._plan_here(i, ci)

    def _collect(self, fut: cf.Future) -> None:
        i, ci = self._futures.pop(fut)
        try:
            part = fut.result()
        except Exception as e:  # a worker that died: plan that cave here instead
            self._plan_here(i, ci, e)
            return
        self._store(i, ci, part)

    def _plan_here(self, i: int, ci: int, worker_error: BaseException | None = None) -> None:
        """Plan cave ci of cell i in this process (its job failed or could not be submitted)."""
        t0 = time.perf_counter()
        cfg = self.cells[i][1]
        try:
            tasks, plans = plan_cave(cfg, self._caves[i][ci], ci, self._cache_for(cfg))
            part = (tasks, plans, time.perf_counter() - t0)
        except Exception as e:
            self._errors[i] = worker_error or e
            part = ({}, {}, 0.0)
        self._store(i, ci, part)

    def _store(self, i: int, ci: int, part: tuple[dict, dict, float]) -> None:
        """Keep a planned cave (running here the robust selections its worker deferred) and submit
        the jobs that waited for its plans (they read the cache)."""
        if any(isinstance(p, DeferredSelection) for p in part[1].values()):
            t0 = time.perf_counter()
            cfg = self.cells[i][1]
            resolve_deferred(cfg, self._caves[i][ci], ci, part[0], part[1], self._cache_for(cfg))
            part = (part[0], part[1], part[2] + time.perf_counter() - t0)
        self._parts[i][ci] = part
        self.progress.advance(len(part[1]))
        digest = self._digest_of.pop((i, ci), None)
        for j, cj in self._deferred.pop(digest, []):
            self._submit(j, cj)

    def _planned(self, i: int) -> bool:
        return i in self._errors or len(self._parts.get(i, {})) == len(self._caves.get(i, []))

    def _result(self, i: int):
        if i in self._errors:
            return self._errors[i]
        cfg = self.cells[i][1]
        tasks, plans, seconds = {}, {}, 0.0
        for ci in sorted(self._parts[i]):
            t, p, s = self._parts[i][ci]
            tasks.update(t)
            plans.update(p)
            seconds += s
        return PlannedCell(cfg, self._caves[i], tasks, plans, seconds, time.perf_counter() - self.started)

    # -- public ----------------------------------------------------------------------------------
    def ready(self) -> list[tuple[object, PlannedCell | BaseException]]:
        todo = [i for i in range(len(self.cells)) if i not in self._returned]
        if not todo:
            return []
        if self._pool is None:  # in this process: every cell planned already (cached), else plan the next
            i = todo[0]
            if not any(self._planned(j) for j in todo):
                cfg = self.cells[i][1]
                for ci, cave in enumerate(self._caves[i]):
                    if ci in self._parts[i]:
                        continue
                    t0 = time.perf_counter()
                    tasks, plans = plan_cave(cfg, cave, ci, self._cache_for(cfg), self.progress)
                    self._parts[i][ci] = (tasks, plans, time.perf_counter() - t0)
            done = [j for j in todo if self._planned(j)]
        else:
            while not any(self._planned(i) for i in todo):
                finished, _ = cf.wait(list(self._futures), return_when=cf.FIRST_COMPLETED)
                for fut in finished:
                    self._collect(fut)
            for fut in [f for f in list(self._futures) if f.done()]:
                self._collect(fut)
            done = [i for i in todo if self._planned(i)]
        self._returned.update(done)
        return [(self.cells[i][0], self._result(i)) for i in done]

    def close(self) -> None:
        if self._pool is not None:
            for fut in self._futures:
                fut.cancel()
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def __enter__(self) -> "StancePlanner":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def plan_cell(cfg: Config, cache_dir: str | None, progress: Progress | None = None,
              workers: int | str = 1) -> PlannedCell:
    """Plan one cell (``StancePlanner`` of one cell; workers 1: in this process). Raises what
    stopped it (e.g. a cave that could not be built)."""
    with StancePlanner([(0, cfg)], cache_dir, workers, progress, ) as planner:
        (_, cell), = planner.ready()
    if isinstance(cell, BaseException):
        raise cell
    return cell
