"""Benchmark: a sweep of tiny cells, local executor vs the Ray executor on this machine.

Each cell: 1 cave of 10 sites, 1 single-pose task, both planners, cables, 50 trials. The sweep is
over the seed (N cells with the same shapes, so the JAX persistent compilation cache serves every
cell after the first compile). Runs, in order: a warm-up cell (fills the compilation cache), the
local executor, then Ray on a fresh local cluster for each of --ray-cpus (1 CPU: Ray's overhead
alone; all CPUs: with concurrency). Checks that every run's summary.json (top level and each
cell's) has the same bytes as the local run's and that every cell's records.parquet holds the same
columns bit for bit. Writes results/bench/sweep.json with the machine, its load average before and
after, and the rbmc source hash the driver and (checked by the executor) every worker ran.

    python experiments/bench_sweep.py [--cells 32] [--ray-cpus 1,2] [--out results/bench/sweep.json]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import tempfile
import time

os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")  # keep the local cluster on 127.0.0.1

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

from rbmc.config import load_config  # noqa: E402
from rbmc.results import provenance  # noqa: E402
from rbmc.mc.run import run as run_local  # noqa: E402

BASE = ["name=bench_sweep", "caves.count=1", "caves.sites=10", "tasks.families=['single_pose']", "tasks.trials=50",
        "robot.morphologies=['cable']", "planning.planners=['naive','optimal']", "evaluation.chunk_size=1024",
        "evaluation.progress=false",
        # unit site quality: under the default limit-surface quality most of these 10-site caves have
        # no feasible stance, and a sweep of unevaluable cells would time nothing but planning
        "planning.quality=unit"]


def _cell_times(out: str) -> dict:
    rows = []
    for cell in sorted(os.listdir(os.path.join(out, "cells"))):
        with open(os.path.join(out, "cells", cell, "timings.json")) as f:
            rows.append(json.load(f)["timings_s"])
    tot = lambda k: float(sum(r.get(k, 0.0) for r in rows))  # noqa: E731
    return {"cells": len(rows), "sum_total_s": tot("total"), "sum_planning_s": tot("planning"),
            "sum_compile_s": tot("compile"), "mean_total_s": tot("total") / max(len(rows), 1)}


def _read(path):
    with open(path, "rb") as f:
        return f.read()


def _same_results(ref: str, out: str) -> dict:
    """Top summary bytes, each cell's summary bytes and each cell's records, column by column, bit
    for bit (NaN payloads included), of run directory ``out`` against ``ref``."""
    from rbmc.results import read_parquet

    cells = sorted(os.listdir(os.path.join(ref, "cells")))
    summaries = records = True
    for cell in cells:
        a, b = os.path.join(ref, "cells", cell), os.path.join(out, "cells", cell)
        summaries &= _read(os.path.join(a, "summary.json")) == _read(os.path.join(b, "summary.json"))
        if not os.path.exists(os.path.join(b, "records.parquet")):  # a cell that failed
            records = False
            continue
        ra, rb = read_parquet(os.path.join(a, "records.parquet")), read_parquet(os.path.join(b, "records.parquet"))
        same = lambda x, y: x.dtype == y.dtype and x.tobytes() == y.tobytes()  # noqa: E731
        records &= sorted(ra) == sorted(rb) and all(same(np.asarray(ra[k]), np.asarray(rb[k])) for k in ra)
    top = _read(os.path.join(ref, "summary.json")) == _read(os.path.join(out, "summary.json"))
    return {"summary_identical_to_local": top, "cell_summaries_identical_to_local": bool(summaries),
            "records_identical_to_local": bool(records)}


def _load() -> list[float] | None:
    try:
        return list(os.getloadavg())
    except OSError:
        return None


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cells", type=int, default=32)
    ap.add_argument("--ray-cpus", default="1,2", help="comma-separated CPU counts of the local Ray clusters")
    ap.add_argument("--out", default="results/bench/sweep.json")
    args = ap.parse_args(argv)
    if args.cells < 1:
        raise ValueError(f"--cells: {args.cells} must be >= 1")
    import ray

    from rbmc.mc.ray_executor import code_identity, run_ray

    load_before = _load()
    work = tempfile.mkdtemp(prefix="rbmc-bench-sweep-")
    quiet = lambda m: None  # noqa: E731
    seeds = list(range(100, 100 + args.cells))
    cfg = load_config(None, BASE + [f"sweep.seed={seeds}"])
    t = time.perf_counter()
    run_local(load_config(None, BASE + ["seed=99"]), os.path.join(work, "warmup"), progress=False, log=quiet)
    warmup = time.perf_counter() - t
    print(f"warm-up cell {warmup:.1f} s", flush=True)

    t = time.perf_counter()
    top_local = run_local(cfg, os.path.join(work, "local"), progress=False, log=quiet)
    local_wall = time.perf_counter() - t
    local = {"wall_s": local_wall, "per_cell_s": local_wall / args.cells, "complete": top_local["complete"],
             **_cell_times(os.path.join(work, "local"))}
    print(f"local: {local_wall:.1f} s ({local['per_cell_s']:.2f} s/cell)", flush=True)

    rays = []
    for cpus in [int(c) for c in args.ray_cpus.split(",") if c]:
        temp = tempfile.mkdtemp(prefix="rbr", dir="/tmp")
        t = time.perf_counter()
        ray.init(address="local", num_cpus=cpus, num_gpus=0, include_dashboard=False, log_to_driver=False,
                 _temp_dir=temp)
        init = time.perf_counter() - t
        out = os.path.join(work, f"ray{cpus}")
        try:
            t = time.perf_counter()
            top = run_ray(cfg, out, log=quiet)
            wall = time.perf_counter() - t
        finally:
            ray.shutdown()
            shutil.rmtree(temp, ignore_errors=True)
        ideal = local_wall / min(cpus, args.cells)
        row = {"ray_cpus": cpus, "cluster_start_s": init, "wall_s": wall, "per_cell_s": wall / args.cells,
               "speedup_vs_local": local_wall / wall, "ideal_wall_s": ideal,
               # worker-seconds per cell beyond the local executor's seconds per cell
               "overhead_per_cell_s": (wall * min(cpus, args.cells) - local_wall) / args.cells,
               "complete": top["complete"], **_same_results(os.path.join(work, "local"), out), **_cell_times(out)}
        rays.append(row)
        print(f"ray {cpus} CPU: start {init:.1f} s, sweep {wall:.1f} s ({row['per_cell_s']:.2f} s/cell, "
              f"x{row['speedup_vs_local']:.2f} vs local, overhead {row['overhead_per_cell_s']:.2f} worker-s/cell), "
              f"summary identical: {row['summary_identical_to_local']}, records identical: "
              f"{row['records_identical_to_local']}", flush=True)

    load = {"before": load_before, "after": _load()}
    result = {
        "benchmark": "sweep executor: local vs Ray (local cluster on this machine)",
        "cells": args.cells, "cell": {"caves": 1, "sites": 10, "families": ["single_pose"], "planners": ["naive", "optimal"],
                                      "morphologies": ["cable"], "trials": 50, "sweep": "seed"},
        "warmup_cell_s": warmup, "local": local, "ray": rays, "provenance": provenance(),
        "notes": ("Shared 2-core CPU machine with other engineers' jobs running (load average in machine.load): "
                  "figures are indicative. Every cell is tiny, so a cell's time is mostly JAX tracing and loading "
                  "the compiled programs from the persistent cache (sum_compile_s), not trials. overhead_per_cell_s "
                  "= (Ray wall x concurrent tasks - local wall) / cells: the extra worker-seconds a cell costs under "
                  "Ray (task hops for the planning and the cell task, worker start-up, contention of concurrent "
                  "tasks on 2 cores). The identity flags compare with the local run: the top summary.json bytes, every cell's "
                  "summary.json bytes, every cell's records.parquet columns bit for bit. Every Ray task checks "
                  "that it runs the driver's rbmc source (code.rbmc_source_sha256) and library versions."),
        "code": code_identity(),
        "machine": {"platform": platform.platform(), "cpu_count": os.cpu_count(), "python": platform.python_version(),
                    "jax": jax.__version__, "ray": ray.__version__, "backend": jax.default_backend(),
                    "device": str(jax.devices()[0]),
                    "load": load, "load_note": "os.getloadavg() (1, 5, 15 min) before and after the benchmark"},
    }
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    with open(args.out, "w") as f:
        json.dump(result, f, indent=1)
        f.write("\n")
    shutil.rmtree(work, ignore_errors=True)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
