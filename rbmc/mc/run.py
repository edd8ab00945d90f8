"""Running a config: sweep cells into a run directory, resumable, never losing finished work.

Layout of a run directory (all files written atomically; see rbmc.mc.rundir for the first two):
    .rbmc-run                marker: results format and config hash (a folder without it is never written)
    .rbmc-lock               advisory lock (flock) held by the running ``rbmc run``
    config.json              the fully resolved config, sweep table included
    summary.json             the finished cells' summaries, "complete" false until all are done;
                             written when the run starts and after each cell, so it is consistent
                             wherever the run is killed
    cells/<cell>/config.json the resolved config of the cell
    cells/<cell>/stances.json  the stance of every (cave, family, task, planner)
    cells/<cell>/records.parquet  one row per trial
    cells/<cell>/timings.json per-stage timings, trials/s, device, versions (vary run to run)
    cells/<cell>/summary.json failure rates. Holds only results, so the same config gives the same
                             bytes (resumed or not, any chunking or executor).
    cells/<cell>/checksums.json  sha256 of each file above, the cell's name and content hash;
                             written last: it seals the cell as finished.
A cell whose seal carries the same content hash (cell config + rbmc version + results format) and
whose files all match their sha256 is kept on a re-run; anything else is redone. (The records'
hash lives in the seal, not in summary.json: float columns differ at 1e-15 with the chunk size, so
the records' bytes do too, while summary.json must not.)
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import os
import platform
import time
import traceback

import jax
import numpy as np

import rbmc
from rbmc.config import Config, expand_sweep
from rbmc.mc.evaluator import CellResult, batch_signature, evaluate_planned
from rbmc.mc.planning import StancePlanner, n_stances, n_tasks, plan_cell
from rbmc.mc.progress import StageLog, as_progress
from rbmc.mc.rundir import claim, remove_derived
from rbmc.results import RESULTS_FORMAT, SEAL, provenance, read_json, seal_cell, seal_problem, summarise, write_json, write_parquet
from rbmc.vocab import labels as labels_of


#: Keys that only say where and how the trials are executed; the results do not depend on them
#: (tests/reliability: same bytes across chunk sizes and sharding; the float64 re-check's chunking:
#: same decisions, numbers to float64 rounding, tests/mc/test_evaluator.py), so they are left out of
#: the cell hash and a run resumed with another chunk size, device count or progress bar keeps its cells.
EXECUTION_ONLY = ("output", "evaluation.chunk_size", "evaluation.refine_chunk", "evaluation.shard",
                  "evaluation.host_threads", "evaluation.progress", "evaluation.batch_cells", "planning.workers")


def _results_keys(cfg: Config) -> dict:
    """The resolved config as a dict without the EXECUTION_ONLY keys."""
    data = cfg.model_dump(mode="json")
    for dotted in EXECUTION_ONLY:
        *parents, leaf = dotted.split(".")
        node = data
        for part in parents:
            node = node[part]
        node.pop(leaf)
    return data


def cell_hash(cell_cfg: Config) -> str:
    """Content hash of a cell: its config (execution-only keys aside), rbmc version, results format."""
    payload = json.dumps({"config": _results_keys(cell_cfg), "version": rbmc.__version__, "format": RESULTS_FORMAT},
                         sort_keys=True)
    return hashlib.sha256(payload.encode()).hexdigest()[:16]


def config_hash(cfg: Config) -> str:
    """Hash of a run's resolved config (sweep included, execution-only keys aside): the identity a
    run directory's marker records. Another rbmc version with the same config is the same run
    (its cells are redone by their cell hash)."""
    return hashlib.sha256(json.dumps(_results_keys(cfg), sort_keys=True).encode()).hexdigest()[:16]


def cell_name(index: int) -> str:
    """A cell's folder name: its position in the sweep (its point is in its config and summary)."""
    return f"cell-{index:04d}"


def _versions() -> dict:
    import cvxpy
    import scipy

    return {"rbmc": rbmc.__version__, "jax": jax.__version__, "numpy": np.__version__, "scipy": scipy.__version__,
            "cvxpy": cvxpy.__version__, "python": platform.python_version()}


#: The files of a finished cell, all sealed by checksums.json.
CELL_FILES = ("config.json", "stances.json", "records.parquet", "timings.json", "summary.json")


def _cell_done(cell_dir: str, digest: str, name: str | None = None) -> tuple[dict | None, str | None]:
    """(summary, None) when the cell finished with this content hash and every file matches its
    seal; else (None, why not)."""
    problem = seal_problem(cell_dir, CELL_FILES, cell=name, digest=digest)
    if problem is not None:
        return None, problem
    path = os.path.join(cell_dir, "summary.json")
    try:
        summary = read_json(path)
    except (OSError, ValueError, RecursionError):
        return None, f"{path}: unreadable"
    if not isinstance(summary, dict):
        return None, f"{path}: not a summary"
    if summary.get("format") != RESULTS_FORMAT or summary.get("hash") != digest or summary.get("status") != "done":
        return None, f"{path}: of another format, config or not done"
    if not _records_ok(os.path.join(cell_dir, "records.parquet"), summary.get("n_trials")):
        return None, f"{os.path.join(cell_dir, 'records.parquet')}: not the records of this summary"
    failed = sorted(k for k in (summary.get("stances") or {}) if k.endswith(":error"))
    if failed:  # a crashed stance solve is never cached: redoing the cell retries it
        return None, f"{path}: stance solves failed earlier ({', '.join(failed)})"
    return summary, None


def _records_ok(path: str, n_trials) -> bool:
    """records.parquet exists, is a whole Parquet file of this format with the summary's row count."""
    import pyarrow.parquet as pq

    try:
        meta = pq.read_metadata(path)
    except Exception:  # missing, truncated or not Parquet: redo the cell
        return False
    fmt = (meta.metadata or {}).get(b"rbmc.format")
    return fmt == str(RESULTS_FORMAT).encode() and meta.num_rows == n_trials


@dataclasses.dataclass(frozen=True)
class CellJob:
    """One sweep cell to evaluate: everything a worker (local or remote) needs."""

    index: int
    name: str
    point: dict
    config: Config
    digest: str
    cell_dir: str
    cache_dir: str


@contextlib.contextmanager
def opened(cfg: Config, output: str | None = None, *, overwrite: bool = False, stance_cache: str | None = None):
    """Claim the run directory (rbmc.mc.rundir.claim: marker, lock, --overwrite) for the ``with``
    block, store the resolved config, and write the top-level summary of the cells finished so
    far (0 of N for a new run). Yields (out, jobs, done, why): the absolute run directory, every
    sweep cell's CellJob, the summaries of the cells finished earlier by cell name, and why each
    other cell that has a folder is redone (damaged, unfinished, another config, ...).
    ``stance_cache``: the stance cache folder (default ``<run dir>/stance-cache``)."""
    out = os.path.abspath(output or cfg.output)
    cache_dir = os.path.abspath(stance_cache) if stance_cache else os.path.join(out, "stance-cache")
    with claim(out, config_hash(cfg), overwrite=overwrite):
        write_json(os.path.join(out, "config.json"), cfg.model_dump(mode="json"))
        jobs = []
        for index, (point, cell_cfg) in enumerate(expand_sweep(cfg)):
            name = cell_name(index)
            jobs.append(CellJob(index, name, point, cell_cfg, cell_hash(cell_cfg), os.path.join(out, "cells", name),
                                cache_dir))
        done, why = {}, {}
        for job in jobs:
            summary, problem = _cell_done(job.cell_dir, job.digest, job.name)
            if summary is not None:
                done[job.name] = summary
            elif os.path.isdir(job.cell_dir):
                why[job.name] = problem
        if len(done) < len(jobs):
            remove_derived(out)
        write_top(out, cfg, list(done.values()), len(jobs))
        yield out, jobs, done, why


def finished(job: CellJob) -> dict | None:
    """The cell's summary if it finished earlier with the same content hash (files verified), else None."""
    return _cell_done(job.cell_dir, job.digest, job.name)[0]


def run(cfg: Config, output: str | None = None, *, progress: bool | None = None, log=print,
        overwrite: bool = False, stance_cache: str | None = None) -> dict:
    """Evaluate every sweep cell of ``cfg`` into ``output`` (default cfg.output); return the
    top-level summary. Finished cells with a matching hash and checksums are reused; ``overwrite``
    replaces a run directory of another config (see rbmc.mc.rundir); ``stance_cache``: a stance
    cache folder shared with other runs (default: the run directory's own).

    The unfinished cells' stances are planned in a process pool (``planning.workers``), and the
    cells are evaluated as their stances become ready: all cells ready at that moment that share a
    ``batch_signature`` are evaluated together in one batch (``evaluation.batch_cells``; off:
    cell by cell). Each cell's files are written as soon as its batch is done; its summary does not
    depend on the batching."""
    show = cfg.evaluation.progress if progress is None else progress
    with opened(cfg, output, overwrite=overwrite, stance_cache=stance_cache) as (out, jobs, done, why):
        summaries = dict(done)
        todo = []
        for job in jobs:
            tag = f"[{job.index + 1}/{len(jobs)}] {job.name} {_fmt(job.point)}"
            if job.name in done:
                log(f"{tag}: finished earlier, kept")
                continue
            log(f"{tag}: evaluating" + (f" (redone: {why[job.name]})" if job.name in why else ""))
            todo.append(job)
        top = None
        if todo:
            bar = StageLog(log, prefix="  ") if show is True else as_progress(show)
            for job, summary in _evaluate_jobs(cfg, todo, bar, log):
                summaries[job.name] = summary
                top = write_top(out, cfg, list(summaries.values()), len(jobs))
        return top or write_top(out, cfg, list(summaries.values()), len(jobs))


def _evaluate_jobs(cfg: Config, todo: list[CellJob], bar, log):
    """Plan (in parallel) and evaluate the cells of ``todo``; yield (job, summary) as each is written."""
    batch = cfg.evaluation.batch_cells
    # every batch of a signature is padded to the whole run's stance and task counts, so that its
    # programs' shapes do not depend on which cells happen to be ready together
    capacity: dict = {}
    for job in todo:
        c = job.config
        n = capacity.get(batch_signature(c), (0, 0))
        capacity[batch_signature(c)] = (n[0] + n_stances(c), n[1] + n_tasks(c))
    with StancePlanner([(job, job.config) for job in todo], todo[0].cache_dir, cfg.planning.workers, bar) as planner:
        while ready := planner.ready():
            groups: dict = {}
            for job, cell in ready:
                if isinstance(cell, BaseException):
                    yield job, _failed(job, cell, None, log)
                    continue
                key = batch_signature(job.config) if batch else job.name
                groups.setdefault(key, []).append((job, cell))
            for members in groups.values():
                yield from _evaluate_group(members, bar, log, capacity[batch_signature(members[0][0].config)],
                                           planner.started)


def _evaluate_group(members, bar, log, capacity=None, started=None):
    """Evaluate planned cells together and write each; if the batch fails, each cell alone."""
    t0 = time.perf_counter()
    try:
        results = evaluate_planned([cell for _, cell in members], progress=bar, capacity=capacity)
    except Exception as e:
        if len(members) == 1:
            job, _ = members[0]
            yield job, _failed(job, e, traceback.format_exc(limit=8), log)
            return
        log(f"  a batch of {len(members)} cells failed ({type(e).__name__}: {e}); evaluating them one by one")
        for member in members:
            yield from _evaluate_group([member], bar, log, capacity, started)
        return
    wall = time.perf_counter() - t0
    names = [job.name for job, _ in members]
    for (job, _), result in zip(members, results):
        summary = write_cell(job, result, started=t0 if started is None else started,
                             batch={"cells": names, "evaluation_s": wall,
                                    "n_trials": sum(int(r.records["outcome"].size) if r.records else 0 for r in results)},
                             log=log)
        if len(members) > 1:
            log(f"  {job.name}: done (evaluated with {len(members) - 1} other cells)")
        yield job, summary


def _fmt(point: dict) -> str:
    return " ".join(f"{k}={v}" for k, v in point.items())


def _failed(job: CellJob, e: BaseException, tb: str | None, log) -> dict:
    """Record a cell that failed (status "error", unsealed, so a re-run redoes it); never raise."""
    os.makedirs(job.cell_dir, exist_ok=True)
    with contextlib.suppress(FileNotFoundError):
        os.unlink(os.path.join(job.cell_dir, SEAL))
    summary = {"format": RESULTS_FORMAT, "hash": job.digest, "cell": job.name, "point": job.point,
               "status": "error", "error": f"{type(e).__name__}: {e}",
               "traceback": tb or "".join(traceback.format_exception(e, limit=8))}
    write_json(os.path.join(job.cell_dir, "summary.json"), summary)
    log(f"  {job.name}: FAILED ({type(e).__name__}: {e}); continuing")
    return summary


def run_cell(job: CellJob, *, progress=False, log=print) -> dict:
    """Plan and evaluate one cell alone (in this process) and write its files (summary.json, then
    the seal checksums.json last); return its summary. A failing cell is recorded with status
    "error" and its message (unsealed, so a re-run redoes it), never raised."""
    bar = StageLog(log, prefix=f"  {job.name}") if progress is True else as_progress(progress)
    try:
        started = time.perf_counter()
        cell = plan_cell(job.config, job.cache_dir, bar, workers=1)
        t0 = time.perf_counter()
        result = evaluate_planned([cell], progress=bar)[0]
        wall = time.perf_counter() - t0
    except Exception as e:  # a broken cell is recorded and the sweep goes on
        return _failed(job, e, traceback.format_exc(limit=8), log)
    n = int(result.records["outcome"].size) if result.records else 0
    return write_cell(job, result, started=started, batch={"cells": [job.name], "evaluation_s": wall, "n_trials": n},
                      log=log)


def write_cell(job: CellJob, result: CellResult, *, batch: dict, started: float, log=print) -> dict:
    """Write a cell's files (config, stances, records, timings, summary, then the seal last) and
    return its summary. ``batch``: the cells evaluated together with this one ("cells"), their
    trials ("n_trials") and the wall time of their evaluation ("evaluation_s", planning excluded);
    ``started``: time.perf_counter() when planning began (timings' "total" runs from there)."""
    cell_dir, name, digest = job.cell_dir, job.name, job.digest
    os.makedirs(cell_dir, exist_ok=True)
    with contextlib.suppress(FileNotFoundError):
        os.unlink(os.path.join(cell_dir, SEAL))  # unsealed until every file of this attempt is written
    t_report = time.perf_counter()
    write_json(os.path.join(cell_dir, "config.json"), job.config.model_dump(mode="json"))
    write_json(os.path.join(cell_dir, "stances.json"), result.stances)
    rec = result.records
    labels = labels_of(job.config.planning.planners)
    write_parquet(os.path.join(cell_dir, "records.parquet"), rec,
                  metadata={"rbmc.labels": json.dumps(labels), "rbmc.format": str(RESULTS_FORMAT)})
    groups = summarise(rec, labels) if rec else []
    timings = dict(result.timings)
    timings["reporting"] = time.perf_counter() - t_report
    timings["total"] = time.perf_counter() - started  # measured: planning began -> this cell's records written
    n = int(rec["outcome"].size) if rec else 0
    rejected = [s["details"]["cache_rejected"] for s in result.stances if "cache_rejected" in (s.get("details") or {})]
    if rejected:
        log(f"  {name}: {len(rejected)} bad stance-cache entries re-planned and overwritten ({rejected[0]})")
    # summary.json holds only results, so the same config gives the same bytes (resumed or not,
    # any chunking or batching); what varies between runs (timings, device, versions) goes to timings.json.
    write_json(os.path.join(cell_dir, "timings.json"), {
        "cell": name, "timings_s": timings,
        "timings_note": ("planning (its stance solves, summed over its caves, which may run in parallel), "
                         "stances_ready, reporting and total (from the start of planning to this cell's records "
                         "written) are this cell's; the other stages were measured on its batch (batch.cells), "
                         "shared by every cell in it"),
        "batch": batch, "programs": result.programs,
        "trials_per_s": batch["n_trials"] / max(batch["evaluation_s"], 1e-9),
        "stance_cache_rejected": len(rejected),
        "dtype": result.dtype, "device": result.device, "versions": _versions(), "machine": _machine(),
        "provenance": provenance()})
    summary = {"format": RESULTS_FORMAT, "hash": digest, "cell": name, "point": job.point, "status": "done",
               "dtype": result.dtype, "n_trials": n, "groups": groups, "stances": _stance_status_counts(result.stances)}
    write_json(os.path.join(cell_dir, "summary.json"), summary)
    seal_cell(cell_dir, name, digest, list(CELL_FILES))  # last: it marks the cell finished
    return summary


def _machine() -> dict:
    return {"platform": platform.platform(), "processor": platform.processor() or platform.machine(),
            "cpu_count": os.cpu_count()}


def _stance_status_counts(stances: list[dict]) -> dict:
    counts: dict[str, int] = {}
    for s in stances:
        key = f"{s['planner']}:{s['status']}"
        counts[key] = counts.get(key, 0) + 1
    return counts


def write_top(out: str, cfg: Config, summaries: list[dict], n_cells: int) -> dict:
    """Write the run's summary.json from the cell summaries (in cell order)."""
    summaries = sorted(summaries, key=lambda s: s["cell"])
    top = {"format": RESULTS_FORMAT, "name": cfg.name, "n_cells": n_cells,
           "sweep": {k: list(v) for k, v in cfg.sweep.items()},
           "cells": [{k: v for k, v in s.items() if k not in ("traceback",)} for s in summaries],
           "complete": len(summaries) == n_cells and all(s.get("status") == "done" for s in summaries)}
    write_json(os.path.join(out, "summary.json"), top)
    return top
