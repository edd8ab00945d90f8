"""Run a sweep on a Ray cluster: the same run directory as ``rbmc.mc.run.run``, cell for cell.

``run_ray(cfg, output, address=...)`` is what ``rbmc run CONFIG --executor ray`` calls. Ray is an
optional extra (``pip install rbmc[ray]``); nothing outside this module imports it.

How the work is split (Ray schedules it; the driver only submits tasks and writes the top summary):
  1. Stance planning, one Ray task per (cell, cave) (num_cpus=1, never a GPU, JAX on CPU): plans
     every (family, task, planner) stance of that cave through ``plan_stance`` with the run's
     on-disk plan cache (``<output>/stance-cache``; writes are atomic). Identical planning inputs
     in several cells (a sweep over trials or task uncertainty, say) are planned once.
  2. Trial evaluation, one Ray task per cell once its caves are planned: ``rbmc.mc.run.run_cell``,
     which finds every stance in the cache and writes the cell's files, checksums.json (the seal) last. It asks
     for one GPU when the cluster has GPUs (``num_gpus=1``), else one CPU.
Results are those of the local executor: the same layout and, for the same config, the same
summary.json bytes and records (timings.json and the plans' solve times differ run to run, as they
do between two local runs). Cells finished earlier (``finished(job)``) are skipped; a crashed
worker's task is retried by Ray (``max_retries``); a cell that still fails is recorded with status
"error" and redone on the next run. Because each cell task writes its own files, a killed driver
loses no finished cell.

Same code everywhere: the numbers of a cell depend on the code that computes them, not only on
its config (the cell hash holds rbmc's version, not its source). Every task is started with the
driver's rbmc folder first on its PYTHONPATH (where that folder exists on the node) and, before it
computes anything, compares its ``code_identity()`` (a sha256 of the rbmc source files it imported
and the versions of the numeric libraries) with the driver's; a worker that differs refuses the
task with a one-line error naming what differs, so its cell is recorded as "error" (and redone on
the next run), never with other numbers. Given the same code, the results do not depend on which
worker runs a task, in what order, or on two workers sharing the stance cache at once
(tests/mc/test_ray.py; experiments/bench_sweep.py checks a 32-cell sweep).

Shared file system or not: the driver writes a random token into the run directory; a task that
can read it writes straight into the run directory (NFS, one machine). A task on a node that
cannot see it works in a local temporary folder and ships the files back, and the driver writes
them (checksums.json last); then a killed driver loses the cells whose files it had not yet written.
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib.metadata
import os
import platform
import socket
import shutil
import tempfile
import time
import traceback
import uuid

import rbmc
from rbmc.config import Config
from rbmc._validate import integer, number
from rbmc.mc.planning import plan_inputs_digests
from rbmc.mc.run import CellJob, finished, opened, run_cell, write_top
from rbmc.results import RESULTS_FORMAT, SEAL, write_json

TOKEN_FILE = ".rbmc-ray-token"
MAX_RETRIES = 3


#: Distributions whose version can change a cell's numbers (checked equal on every worker).
NUMERIC_LIBRARIES = ("jax", "jaxlib", "numpy", "scipy", "cvxpy", "highspy")


def _source_digest(package_dir: str) -> str:
    """sha256 of every .py file under ``package_dir`` (relative path and bytes, sorted by path)."""
    h = hashlib.sha256()
    files = []
    for d, dirs, names in os.walk(package_dir):
        dirs[:] = sorted(x for x in dirs if x != "__pycache__")
        files += [os.path.join(d, n) for n in names if n.endswith(".py")]
    for path in sorted(files, key=lambda f: os.path.relpath(f, package_dir)):
        with open(path, "rb") as f:
            data = f.read()
        h.update(os.path.relpath(path, package_dir).encode() + b"\0" + str(len(data)).encode() + b"\0" + data)
    return h.hexdigest()


def _library_versions() -> dict[str, str | None]:
    out: dict[str, str | None] = {"python": platform.python_version()}
    for name in NUMERIC_LIBRARIES:
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = None
    return out


#: This process's code identity, taken when this module is first imported: in a Ray worker that
#: is when its first task is unpickled, right after rbmc.mc.run (and with it the evaluator, the
#: kernels and the planners) has been imported, so it describes the code the task runs.
CODE_IDENTITY = {"rbmc_version": rbmc.__version__, "rbmc_source_sha256": _source_digest(os.path.dirname(rbmc.__file__)),
                 "libraries": _library_versions()}


def code_identity() -> dict:
    """{"rbmc_version", "rbmc_source_sha256", "libraries": {name: version}} of this process."""
    return CODE_IDENTITY


def _identity_differences(mine: dict, theirs: dict) -> list[str]:
    diffs = []
    for key in ("rbmc_version", "rbmc_source_sha256"):
        if mine.get(key) != theirs.get(key):
            diffs.append(f"{key} {str(mine.get(key))[:16]} (driver {str(theirs.get(key))[:16]})")
    for name in sorted(set(mine.get("libraries", {})) | set(theirs.get("libraries", {}))):
        a, b = mine.get("libraries", {}).get(name), theirs.get("libraries", {}).get(name)
        if a != b:
            diffs.append(f"{name} {a} (driver {b})")
    return diffs


def _worker() -> dict:
    return {"host": socket.gethostname(), "pid": os.getpid(), "rbmc": os.path.dirname(rbmc.__file__)}


def _check_identity(driver: dict) -> None:
    """Raise a one-line RuntimeError when this worker's code differs from the driver's."""
    diffs = _identity_differences(code_identity(), driver)
    if diffs:
        w = _worker()
        raise RuntimeError(f"Ray worker pid {w['pid']} on {w['host']} runs other code than the driver (rbmc from "
                           f"{w['rbmc']}): {'; '.join(diffs)}; its numbers could differ, so it refuses the task. "
                           "Give every node the driver's rbmc source and library versions.")


def _worker_env(extra: dict | None = None) -> dict:
    """The tasks' runtime_env: the driver's rbmc folder first on PYTHONPATH (unless rbmc is an
    installed package, whose site-packages must not leak into another environment). This matters
    on a cluster started from another environment (``ray start`` elsewhere); note that Ray puts
    the driver's working directory before PYTHONPATH on every worker's sys.path, so an rbmc folder
    there wins: the identity check is what guarantees the code."""
    env = dict(extra or {})
    root = os.path.dirname(os.path.dirname(os.path.abspath(rbmc.__file__)))
    if os.path.basename(root) not in ("site-packages", "dist-packages"):
        rest = [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p and p != root]
        env["PYTHONPATH"] = os.pathsep.join([root, *rest])
    return {"env_vars": env} if env else {}


def _rendezvous(barrier, stage: str) -> None:
    """Testing hook: wait at a barrier actor until its quota of ``stage`` tasks is running."""
    if barrier is not None:
        import ray

        ray.get(barrier.arrive.remote(stage, _worker()), timeout=900)  # the timeout only guards a hang


def _import_ray():
    try:
        import ray
    except ImportError as e:  # pragma: no cover - depends on the environment
        raise ImportError("--executor ray needs Ray: pip install 'rbmc[ray]' (or pip install 'ray[default]>=2.9')") from e
    return ray


def _visible(out: str, token: str) -> bool:
    """Whether this process sees the driver's run directory (shared file system or same machine)."""
    try:
        with open(os.path.join(out, TOKEN_FILE)) as f:
            return f.read() == token
    except OSError:
        return False


def _write_bytes(path: str, data: bytes) -> None:
    from rbmc.results.io import write_bytes

    write_bytes(path, data)


def _read_folder(folder: str) -> dict[str, bytes]:
    files = {}
    if os.path.isdir(folder):
        for name in sorted(os.listdir(folder)):
            path = os.path.join(folder, name)
            if os.path.isfile(path) and not name.startswith("."):
                with open(path, "rb") as f:
                    files[name] = f.read()
    return files


def _cell_dtype(cfg: Config, gpu: bool) -> str:
    """The dtype the cell task will resolve (``evaluator.resolve_dtype`` on its device)."""
    if cfg.evaluation.dtype != "auto":
        return cfg.evaluation.dtype
    return "float32" if gpu else "float64"


def _plan_cave(cfg: Config, cave_index: int, out: str, token: str, x64: bool, identity: dict,
               barrier=None) -> tuple[dict[str, bytes], dict]:
    """Ray task: plan every (family, task, planner) stance of one cave into the plan cache, with
    the arguments of ``evaluator.plan_stances`` (so the cell task hits the cache). Returns the new
    cache files when the run directory is not visible here (else {}), and who planned them."""
    import jax

    _check_identity(identity)
    _rendezvous(barrier, "plan")

    from rbmc.mc.programs import enable_compilation_cache
    from rbmc.scenario import build_caves, build_robot, build_tasks
    from rbmc.plan.stance import plan_stance

    jax.config.update("jax_enable_x64", x64)  # a Ray task is its worker's entry point: as the driver plans
    enable_compilation_cache()
    shared = _visible(out, token)
    cache_dir = os.path.join(out, "stance-cache") if shared else tempfile.mkdtemp(prefix="rbmc-stance-")
    try:
        robot = build_robot(cfg, "cable")
        cave = build_caves(cfg)[cave_index]
        p = cfg.planning
        for family in cfg.tasks.families:
            for task in build_tasks(cfg, robot, family, cave_index):
                for planner in p.planners:
                    plan_stance(robot, cave, task, planner, formulation=p.formulation, quality=p.quality,
                                confidence=p.confidence, solver=p.solver, time_limit=p.time_limit,
                                cache_dir=cache_dir)
        return ({} if shared else _read_folder(cache_dir)), _worker()
    finally:
        if not shared:
            shutil.rmtree(cache_dir, ignore_errors=True)


def _crash_once(fault_dir: str | None, name: str) -> None:
    """Testing hook: the first attempt of each cell task kills its worker process (os._exit)."""
    if fault_dir is None:
        return
    marker = os.path.join(fault_dir, f"{name}.crashed")
    if not os.path.exists(marker):
        with open(marker, "w") as f:
            f.write(str(os.getpid()))
        os._exit(17)


def _evaluate(job: CellJob, out: str, token: str, cache_files: dict[str, bytes], fault_dir: str | None,
              identity: dict, barrier=None):
    """Ray task: run one cell. Returns (summary, files or None, new cache files or None, worker):
    the files come back only when the run directory is not visible here; worker says who ran it
    (host, pid, the rbmc folder it imported)."""
    from rbmc.mc.programs import enable_compilation_cache

    _check_identity(identity)
    _crash_once(fault_dir, job.name)
    _rendezvous(barrier, "cell")
    enable_compilation_cache()  # a Ray task is an entry point of its worker process
    if _visible(out, token):
        done = finished(job)  # a retried task whose first attempt finished the cell
        if done is not None:
            return done, None, None, _worker()
        return run_cell(job, progress=False, log=print), None, None, _worker()
    tmp = tempfile.mkdtemp(prefix="rbmc-cell-")
    try:
        cache = os.path.join(tmp, "stance-cache")
        for name, data in cache_files.items():
            _write_bytes(os.path.join(cache, name), data)
        local = dataclasses.replace(job, cell_dir=os.path.join(tmp, "cells", job.name), cache_dir=cache)
        summary = run_cell(local, progress=False, log=print)
        new = {k: v for k, v in _read_folder(cache).items() if k not in cache_files}
        return summary, _read_folder(local.cell_dir), new, _worker()
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _store_cell(job: CellJob, files: dict[str, bytes]) -> None:
    for name, data in files.items():
        if name != SEAL:
            _write_bytes(os.path.join(job.cell_dir, name), data)
    if SEAL in files:  # last: it marks the cell finished
        _write_bytes(os.path.join(job.cell_dir, SEAL), files[SEAL])


def _store_cache(out: str, files: dict[str, bytes] | None) -> None:
    for name, data in (files or {}).items():
        path = os.path.join(out, "stance-cache", name)
        if not os.path.exists(path):
            _write_bytes(path, data)


def _one_line(e: BaseException) -> str:
    """The task's own exception in one line (a RayTaskError's str holds the remote traceback)."""
    cause = getattr(e, "cause", None)
    e = cause if isinstance(cause, BaseException) else e
    return f"{type(e).__name__}: {' '.join(str(e).split())}"


def _error_summary(job: CellJob, e: BaseException) -> dict:
    return {"format": RESULTS_FORMAT, "hash": job.digest, "cell": job.name, "point": job.point, "status": "error",
            "error": _one_line(e), "traceback": traceback.format_exc(limit=8)}


def run_ray(cfg: Config, output: str | None = None, *, address: str | None = None, log=print,
            max_retries: int = MAX_RETRIES, gpus_per_cell: float | None = None, _fault_dir: str | None = None,
            _unshared: bool = False, overwrite: bool = False, _barrier=None,
            _driver_identity: dict | None = None) -> dict:
    """Evaluate every sweep cell of ``cfg`` into ``output`` on a Ray cluster; return the
    top-level summary (the dict of ``rbmc.mc.run.run``).

    Arguments:
      address: the cluster (``ray.init(address=...)``: "auto", "HOST:6379", "ray://HOST:10001");
        None: the cluster Ray finds (RAY_ADDRESS, the latest ``ray start`` here) or a new local one.
        Ignored when Ray is already initialised in this process.
      max_retries: Ray retries of a task whose worker died (>= 0).
      gpus_per_cell: GPUs a cell's trial task asks for; None: 1 when the cluster has GPUs, else 0.
      _fault_dir: testing only: kill the first attempt of every cell task (see ``_crash_once``).
      _unshared: testing only: tasks act as if the run directory were not visible to them (they
        work in temporary folders and ship their files back to the driver).
      overwrite: replace a run directory of another config (rbmc.mc.rundir); the driver holds
        the run directory's lock for the whole run.
      _barrier: testing only: an actor whose ``arrive(stage, worker)`` each planning task and each
        cell task calls first (to hold tasks until several run at once, in different workers).
      _driver_identity: testing only: the identity the tasks compare theirs with, in place of
        ``code_identity()`` (as if the driver ran other code).
    """
    max_retries = integer("max_retries", max_retries, lo=0)  # True is not 1 (rbmc._validate's rules)
    if gpus_per_cell is not None:
        gpus_per_cell = number("gpus_per_cell", gpus_per_cell, lo=0, hi=64)
    ray = _import_ray()
    with opened(cfg, output, overwrite=overwrite) as (out, jobs, done, _):
        return _drive(ray, cfg, out, jobs, done, address, log, max_retries, gpus_per_cell, _fault_dir, _unshared,
                      _barrier, _driver_identity)


def _drive(ray, cfg, out, jobs, done, address, log, max_retries, gpus_per_cell, _fault_dir, _unshared,
           _barrier, _driver_identity) -> dict:
    """run_ray's work once the run directory is held: submit the unfinished cells, collect them."""
    summaries: dict[str, dict] = {}
    todo = []
    for job in jobs:
        if job.name in done:
            log(f"[{job.index + 1}/{len(jobs)}] {job.name} {_fmt(job.point)}: finished earlier, kept")
            summaries[job.name] = done[job.name]
        else:
            todo.append(job)
    if not todo:
        return write_top(out, cfg, list(summaries.values()), len(jobs))

    started = False
    if not ray.is_initialized():
        ray.init(address=address, log_to_driver=True)
        started = True
    try:
        if gpus_per_cell is None:
            gpus_per_cell = 1.0 if float(ray.cluster_resources().get("GPU", 0)) >= 1 else 0.0
        cell_gpus = float(gpus_per_cell)
        token = uuid.uuid4().hex
        _write_bytes(os.path.join(out, TOKEN_FILE), token.encode())
        if _unshared:
            token = "not-" + token
        res = ray.cluster_resources()
        log(f"ray: {len(todo)} cells to evaluate on {res.get('CPU', 0):g} CPUs, {res.get('GPU', 0):g} GPUs "
            f"(per cell task: 1 CPU, {cell_gpus:g} GPU; per stance-planning task: 1 CPU)")

        identity = code_identity() if _driver_identity is None else _driver_identity
        # keep the planners' JAX off the GPUs the cell tasks hold
        plan_env = _worker_env({"JAX_PLATFORMS": "cpu"} if cell_gpus > 0 else {})
        plan_task = ray.remote(_plan_cave).options(num_cpus=1, num_gpus=0, max_retries=max_retries,
                                                   runtime_env=plan_env)
        cell_task = ray.remote(_evaluate).options(num_cpus=1, num_gpus=cell_gpus, max_retries=max_retries,
                                                  runtime_env=_worker_env())

        pending: dict = {}  # ObjectRef -> ("plan", digest) | ("cell", job)
        needs: dict[str, set[str]] = {}  # cell -> digests of its caves' plans
        submitted: set[str] = set()
        for job in todo:
            needs[job.name] = set()
            if not job.config.planning.cache:  # without the cache each cell plans its own stances
                continue
            x64 = _cell_dtype(job.config, cell_gpus > 0) == "float64"
            for ci, digest in enumerate(plan_inputs_digests(job.config)):
                digest += "-x64" if x64 else ""
                if digest not in submitted:
                    submitted.add(digest)
                    pending[plan_task.remote(job.config, ci, out, token, x64, identity, _barrier)] = ("plan", digest)
                needs[job.name].add(digest)
        waiting = set(needs)
        by_name = {job.name: job for job in todo}
        planned: set[str] = set()
        plan_files: dict[str, dict[str, bytes]] = {}

        def submit_ready():
            for name in sorted(waiting):
                if needs[name] <= planned:
                    waiting.discard(name)
                    job = by_name[name]
                    files = {}
                    for d in sorted(needs[name]):
                        files.update(plan_files.get(d, {}))
                    pending[cell_task.remote(job, out, token, files, _fault_dir, identity, _barrier)] = ("cell", job)

        submit_ready()
        t0 = time.perf_counter()
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            ref = ready[0]
            kind, what = pending.pop(ref)
            if kind == "plan":
                try:
                    plan_files[what], worker = ray.get(ref)
                    _store_cache(out, plan_files[what])
                    log(f"  stances planned by {_fmt_worker(worker)}")
                except Exception as e:  # the cell task will plan what is missing
                    log(f"  stance planning task failed ({_one_line(e)}); its cells plan for themselves")
                planned.add(what)
                submit_ready()
                continue
            job, worker = what, None
            try:
                summary, files, cache_new, worker = ray.get(ref)
                if files is not None:
                    _store_cell(job, files)
                    _store_cache(out, cache_new)
            except Exception as e:  # the task failed beyond its retries: record it, go on
                summary = _error_summary(job, e)
                write_json(os.path.join(job.cell_dir, "summary.json"), summary)
            summaries[job.name] = summary
            status = summary.get("status")
            log(f"[{job.index + 1}/{len(jobs)}] {job.name} {_fmt(job.point)}: {status}"
                + (f" ({summary.get('error')})" if status != "done" else "")
                + (f" by {_fmt_worker(worker)}" if worker else "")
                + f"  [{len(summaries)}/{len(jobs)} cells, {time.perf_counter() - t0:.1f} s]")
            write_top(out, cfg, list(summaries.values()), len(jobs))
    finally:
        try:
            os.unlink(os.path.join(out, TOKEN_FILE))
        except OSError:
            pass
        if started:
            ray.shutdown()
    return write_top(out, cfg, list(summaries.values()), len(jobs))


def _fmt_worker(w: dict) -> str:
    return f"pid {w['pid']} on {w['host']} (rbmc {w['rbmc']})"


def _fmt(point: dict) -> str:
    return " ".join(f"{k}={v}" for k, v in point.items())
