"""Running a config: sweep cells into a run directory, resumable, never losing finished work.

Layout of a run directory (all files written atomically):
    config.json              the fully resolved config, sweep table included
    summary.json             every cell's summary (written after each cell)
    cells/<cell>/config.json the resolved config of the cell
    cells/<cell>/stances.json  the stance of every (cave, family, task, planner)
    cells/<cell>/records.parquet  one row per trial
    cells/<cell>/timings.json per-stage timings, trials/s, device, versions (vary run to run)
    cells/<cell>/summary.json failure rates; written last: it marks the cell finished. Holds only
                             results, so the same config gives the same bytes.
A cell whose summary.json carries the same content hash (cell config + rbmc version + results
format) is kept on a re-run; anything else is redone.
"""

from __future__ import annotations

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
from rbmc.mc.evaluator import LABELS, evaluate_cell
from rbmc.mc.progress import StageLog, as_progress
from rbmc.results import RESULTS_FORMAT, read_json, summarise, write_json, write_parquet


#: Keys that only say where and how the trials are executed; the results do not depend on them
#: (tests/reliability: same bytes across chunk sizes and sharding), so they are left out of the
#: cell hash and a run resumed with another chunk size, device count or progress bar keeps its cells.
EXECUTION_ONLY = ("output", "evaluation.chunk_size", "evaluation.shard", "evaluation.progress")


def cell_hash(cell_cfg: Config) -> str:
    data = cell_cfg.model_dump(mode="json")
    for dotted in EXECUTION_ONLY:
        *parents, leaf = dotted.split(".")
        node = data
        for part in parents:
            node = node[part]
        node.pop(leaf)
    payload = json.dumps({"config": data, "version": rbmc.__version__, "format": RESULTS_FORMAT}, sort_keys=True)
    return hashlib.sha256(payload.encode()).hexdigest()[:16]


def cell_name(index: int, point: dict) -> str:
    return f"cell-{index:04d}"


def _versions() -> dict:
    import cvxpy
    import scipy

    return {"rbmc": rbmc.__version__, "jax": jax.__version__, "numpy": np.__version__, "scipy": scipy.__version__,
            "cvxpy": cvxpy.__version__, "python": platform.python_version()}


def _cell_done(cell_dir: str, digest: str) -> dict | None:
    path = os.path.join(cell_dir, "summary.json")
    if not os.path.exists(path):
        return None
    try:
        summary = read_json(path)
    except (OSError, ValueError):
        return None  # unreadable: redo the cell
    if not isinstance(summary, dict):
        return None
    if summary.get("format") != RESULTS_FORMAT or summary.get("hash") != digest or summary.get("status") != "done":
        return None
    if not _records_ok(os.path.join(cell_dir, "records.parquet"), summary.get("n_trials")):
        return None
    return summary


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


def prepare(cfg: Config, output: str | None = None) -> tuple[str, list[CellJob]]:
    """Create the run directory, store the resolved config, and list the sweep's cells."""
    out = os.path.abspath(output or cfg.output)
    if os.path.exists(out) and not os.path.isdir(out):
        raise ValueError(f"output {out!r}: exists and is not a directory")
    os.makedirs(out, exist_ok=True)
    _check_existing(out)
    write_json(os.path.join(out, "config.json"), cfg.model_dump(mode="json"))
    jobs = []
    for index, (point, cell_cfg) in enumerate(expand_sweep(cfg)):
        name = cell_name(index, point)
        jobs.append(CellJob(index, name, point, cell_cfg, cell_hash(cell_cfg), os.path.join(out, "cells", name),
                            os.path.join(out, "stance-cache")))
    return out, jobs


def finished(job: CellJob) -> dict | None:
    """The cell's summary if it finished earlier with the same content hash, else None."""
    return _cell_done(job.cell_dir, job.digest)


def run(cfg: Config, output: str | None = None, *, progress: bool | None = None, log=print) -> dict:
    """Evaluate every sweep cell of ``cfg`` into ``output`` (default cfg.output); return the
    top-level summary. Finished cells with a matching hash are reused."""
    out, jobs = prepare(cfg, output)
    show = cfg.evaluation.progress if progress is None else progress
    summaries = []
    for job in jobs:
        done = finished(job)
        tag = f"[{job.index + 1}/{len(jobs)}] {job.name} {_fmt(job.point)}"
        if done is not None:
            log(f"{tag}: finished earlier, kept")
            summaries.append(done)
            continue
        log(f"{tag}: evaluating")
        summaries.append(run_cell(job, progress=show, log=log))
        write_top(out, cfg, summaries, len(jobs))
    return write_top(out, cfg, summaries, len(jobs))


def _fmt(point: dict) -> str:
    return " ".join(f"{k}={v}" for k, v in point.items())


def _check_existing(out: str) -> None:
    path = os.path.join(out, "summary.json")
    if os.path.exists(path):
        try:
            top = read_json(path)
        except (OSError, ValueError):
            return
        fmt = top.get("format") if isinstance(top, dict) else None
        if fmt != RESULTS_FORMAT:
            raise ValueError(f"output {out!r}: holds results of format {fmt!r} (this rbmc writes format "
                             f"{RESULTS_FORMAT}); choose another output folder")


def run_cell(job: CellJob, *, progress=False, log=print) -> dict:
    """Evaluate one cell and write its files (summary.json last); return its summary. A failing
    cell is recorded with status "error" and its message, never raised."""
    cell_cfg, cell_dir, name, point, digest, cache_dir = (job.config, job.cell_dir, job.name, job.point, job.digest,
                                                          job.cache_dir)
    show = progress
    os.makedirs(cell_dir, exist_ok=True)
    write_json(os.path.join(cell_dir, "config.json"), cell_cfg.model_dump(mode="json"))
    # progress: a rbmc.mc.progress.Progress (the CLI's view), or True: one line per stage through log
    bar = StageLog(log, prefix=f"  {name}") if show is True else as_progress(show)
    t0 = time.perf_counter()
    base = {"format": RESULTS_FORMAT, "hash": digest, "cell": name, "point": point}
    try:
        result = evaluate_cell(cell_cfg, cache_dir=cache_dir, progress=bar)
    except Exception as e:  # a broken cell is recorded and the sweep goes on
        summary = {**base, "status": "error", "error": f"{type(e).__name__}: {e}",
                   "traceback": traceback.format_exc(limit=8)}
        write_json(os.path.join(cell_dir, "summary.json"), summary)
        log(f"  {name}: FAILED ({type(e).__name__}: {e}); continuing")
        return summary
    t_report = time.perf_counter()
    write_json(os.path.join(cell_dir, "stances.json"), result.stances)
    rec = result.records
    write_parquet(os.path.join(cell_dir, "records.parquet"), rec,
                  metadata={"rbmc.labels": json.dumps(LABELS), "rbmc.format": str(RESULTS_FORMAT)})
    groups = summarise(rec, LABELS) if rec else []
    timings = dict(result.timings)
    timings["reporting"] = time.perf_counter() - t_report
    timings["total"] = time.perf_counter() - t0
    n = int(rec["outcome"].size) if rec else 0
    # summary.json holds only results, so the same config gives the same bytes (resumed or not,
    # any chunking); what varies between runs (timings, device, versions) goes to timings.json.
    write_json(os.path.join(cell_dir, "timings.json"), {
        "cell": name, "timings_s": timings, "trials_per_s": n / max(timings["total"] - timings["planning"], 1e-9),
        "dtype": result.dtype, "device": result.device, "versions": _versions(), "machine": _machine()})
    summary = {**base, "status": "done", "dtype": result.dtype, "n_trials": n, "groups": groups,
               "stances": _stance_status_counts(result.stances)}
    write_json(os.path.join(cell_dir, "summary.json"), summary)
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
