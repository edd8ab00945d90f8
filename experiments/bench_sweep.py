"""Benchmark: a 32-cell seed sweep of tiny cells, batched vs cell by cell vs Ray, and vs an earlier revision.

Each cell: 1 cave of 10 sites, 1 single-pose task, both planners, cables, 50 trials (unit site
quality, so that every stance is evaluable). Every measurement runs in its own process with its own
JAX compilation cache folder and an empty stance cache (planning included), after one warm-up cell
in the same process (the protocol of the earlier benchmark):
    local     rbmc.mc.run.run, the default: planning pool + ready cells evaluated in shared batches
    cellwise  the same with evaluation.batch_cells = false (cell by cell, programs kept in-process)
    second    a new process with the folder ``local`` filled: must compile nothing (0 cache misses)
    ray<N>    the Ray executor on a fresh local cluster of N CPUs (each cell a task)
    before    with ``--before TREE``: that tree's own bench_sweep.py (local only), same machine, same run
Checks that every run's top and cell summary.json bytes equal the local run's, that integer record
columns are equal and float ones equal to 1e-12. Writes results/bench/sweep.json with the machine,
its load before and after, and the figures of each issue-18 target.

    python experiments/bench_sweep.py [--cells 32] [--ray-cpus 1,2] [--before TREE] [--out results/bench/sweep.json]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time

os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")  # keep the local cluster on 127.0.0.1

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BASE = ["name=bench_sweep", "caves.count=1", "caves.sites=10", "tasks.families=['single_pose']", "tasks.trials=50",
        "robot.morphologies=['cable']", "planning.planners=['naive','optimal']", "evaluation.chunk_size=1024",
        "evaluation.progress=false",
        # unit site quality: under the default limit-surface quality most of these 10-site caves have
        # no feasible stance, and a sweep of unevaluable cells would time nothing but planning
        "planning.quality=unit"]


def _cells(out: str) -> list[dict]:
    rows = []
    for cell in sorted(os.listdir(os.path.join(out, "cells"))):
        with open(os.path.join(out, "cells", cell, "timings.json")) as f:
            rows.append(json.load(f))
    return rows


def _stage_sums(out: str) -> dict:
    """Planning summed over cells (each cell's own); the batch stages summed over distinct batches."""
    rows = _cells(out)
    batches = {}
    for r in rows:
        batches.setdefault(tuple((r.get("batch") or {}).get("cells", [r["cell"]])), r)
    b = list(batches.values())
    tot = lambda k, rs: float(sum(r["timings_s"].get(k, 0.0) for r in rs))  # noqa: E731
    kernels = sum(tot(k, b) for k in ("sampling", "geometry", "tensions", "transfer", "refine"))
    return {"cells": len(rows), "batches": len(b), "planning_s": tot("planning", rows), "compile_s": tot("compile", b),
            "kernels_s": kernels,
            "programs": sorted({(p["program"], p["source"]) for r in rows for p in r.get("programs", [])})}


def child(args) -> None:
    """One measurement in this process: warm-up cell, then the sweep. Prints one JSON line."""
    import jax

    jax.config.update("jax_enable_x64", True)
    from rbmc.config import load_config
    from rbmc.mc.programs import enable_compilation_cache, persistent_cache_counts
    from rbmc.mc.run import run

    enable_compilation_cache()  # the entry point's choice (the library leaves it alone)

    quiet = lambda m: None  # noqa: E731
    mode, out = args.child, args.work
    extra = ["evaluation.batch_cells=false"] if mode == "cellwise" else []
    cfg = load_config(None, BASE + extra + [f"sweep.seed={list(range(100, 100 + args.cells))}"])
    row = {"mode": mode}
    if mode != "second":
        t = time.perf_counter()
        run(load_config(None, BASE + extra + ["seed=99"]), out + "-warmup", progress=False, log=quiet)
        row["warmup_s"] = time.perf_counter() - t
    before = persistent_cache_counts()
    t = time.perf_counter()
    if mode.startswith("ray"):
        import ray

        from rbmc.mc.ray_executor import run_ray

        temp = tempfile.mkdtemp(prefix="rbr", dir="/tmp")
        ray.init(address="local", num_cpus=int(mode[3:]), num_gpus=0, include_dashboard=False, log_to_driver=False,
                 _temp_dir=temp)
        row["cluster_start_s"] = time.perf_counter() - t
        t = time.perf_counter()
        try:
            top = run_ray(cfg, out, log=quiet)
        finally:
            row["wall_s"] = time.perf_counter() - t
            ray.shutdown()
            shutil.rmtree(temp, ignore_errors=True)
    else:
        top = run(cfg, out, progress=False, log=quiet)
        row["wall_s"] = time.perf_counter() - t
    after = persistent_cache_counts()
    row["complete"] = top["complete"]
    row["persistent_cache_in_sweep"] = {k: after[k] - before[k] for k in after}
    row.update(_stage_sums(out))
    if mode == "cellwise":  # compile share of every cell after the first, within this process
        shares = [r["timings_s"]["compile"] / r["timings_s"]["total"] for r in _cells(out)[1:]]
        row["further_cells_compile_share_max"] = max(shares) if shares else None
        row["further_cells_compile_share_mean"] = sum(shares) / len(shares) if shares else None
    row["programs"] = [list(p) for p in row["programs"]]
    print("RESULT " + json.dumps(row), flush=True)


def _spawn(args, mode, work, jit, label=None) -> dict:
    argv = [sys.executable, os.path.abspath(__file__), "--child", mode, "--work", os.path.join(work, mode),
            "--cells", str(args.cells)]
    env = {**os.environ, "RBMC_JAX_CACHE": jit}
    t = time.perf_counter()
    p = subprocess.run(argv, cwd=ROOT, env=env, capture_output=True, text=True)
    if p.returncode != 0:
        raise RuntimeError(f"{mode}: exit {p.returncode}\n{p.stderr[-3000:]}")
    row = json.loads([x for x in p.stdout.splitlines() if x.startswith("RESULT ")][-1][len("RESULT "):])
    row["process_s"] = time.perf_counter() - t
    print(f"{label or mode}: sweep {row['wall_s']:.1f} s (planning {row['planning_s']:.1f} s summed over cells, "
          f"compile {row['compile_s']:.1f} s, kernels {row['kernels_s']:.1f} s, {row['batches']} batches), "
          f"persistent cache {row['persistent_cache_in_sweep']}", flush=True)
    return row


def _same_results(ref: str, out: str) -> dict:
    """Top and cell summary bytes; records: integer columns equal, float columns to 1e-12."""
    import numpy as np

    from rbmc.results import read_parquet

    read = lambda p: open(p, "rb").read()  # noqa: E731
    summaries, records = True, True
    for cell in sorted(os.listdir(os.path.join(ref, "cells"))):
        a, b = os.path.join(ref, "cells", cell), os.path.join(out, "cells", cell)
        summaries &= read(os.path.join(a, "summary.json")) == read(os.path.join(b, "summary.json"))
        ra, rb = read_parquet(os.path.join(a, "records.parquet")), read_parquet(os.path.join(b, "records.parquet"))
        if sorted(ra) != sorted(rb):
            records = False
            continue
        for k in ra:
            x, y = np.asarray(ra[k]), np.asarray(rb[k])
            if x.dtype.kind == "f":
                records &= bool(np.allclose(x, y, rtol=1e-12, atol=1e-12, equal_nan=True))
            else:
                records &= bool(np.array_equal(x, y))
    return {"summary_identical_to_local": read(os.path.join(ref, "summary.json")) == read(os.path.join(out, "summary.json")),
            "cell_summaries_identical_to_local": bool(summaries), "records_equal_to_local": bool(records)}


def _before(args, tree: str, work: str) -> dict:
    out = os.path.join(work, "before.json")
    env = {**os.environ, "PYTHONPATH": tree, "RBMC_JAX_CACHE": os.path.join(work, "jit-before")}
    t = time.perf_counter()
    p = subprocess.run([sys.executable, os.path.join(tree, "experiments", "bench_sweep.py"), "--cells", str(args.cells),
                        "--ray-cpus", "", "--out", out], cwd=tree, env=env, capture_output=True, text=True)
    if p.returncode != 0:
        raise RuntimeError(f"before: exit {p.returncode}\n{p.stderr[-3000:]}")
    with open(out) as f:
        old = json.load(f)
    if "runs" in old:  # this script's own format: one row per run under "runs"
        local = old["runs"]["local"]
        planning, compile_s, warmup = local["planning_s"], local["compile_s"], local["warmup_s"]
    else:  # the earliest one's (8fa3277): flat, with sums
        local = old["local"]
        planning, compile_s, warmup = local["sum_planning_s"], local["sum_compile_s"], old["warmup_cell_s"]
    row = {"wall_s": local["wall_s"], "planning_s": planning, "compile_s": compile_s, "warmup_s": warmup,
           "kernels_s": local.get("kernels_s"), "process_s": time.perf_counter() - t,
           "provenance": old.get("provenance")}
    print(f"before: sweep {row['wall_s']:.1f} s (planning {row['planning_s']:.1f} s, compile {row['compile_s']:.1f} s)",
          flush=True)
    return row


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cells", type=int, default=32)
    ap.add_argument("--ray-cpus", default="1,2", help="comma-separated CPU counts of the local Ray clusters")
    ap.add_argument("--before", default=None, help="source tree of an earlier rbmc revision to measure too")
    ap.add_argument("--out", default="results/bench/sweep.json")
    ap.add_argument("--child", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--work", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.cells < 2:
        raise ValueError(f"--cells: {args.cells} must be >= 2")
    if args.child:
        return child(args)
    load_before = os.getloadavg()
    work = tempfile.mkdtemp(prefix="rbmc-bench-sweep-")
    jit = os.path.join(work, "jit-local")
    runs = {"local": _spawn(args, "local", work, jit)}
    runs["second"] = _spawn(args, "second", work, jit, "second process, cache warm")
    runs["cellwise"] = _spawn(args, "cellwise", work, os.path.join(work, "jit-cellwise"))
    for cpus in [int(c) for c in args.ray_cpus.split(",") if c]:
        runs[f"ray{cpus}"] = _spawn(args, f"ray{cpus}", work, os.path.join(work, f"jit-ray{cpus}"))
    ref = os.path.join(work, "local")
    for mode in runs:
        if mode != "local":
            runs[mode].update(_same_results(ref, os.path.join(work, mode)))
    if args.before:
        runs["before"] = _before(args, os.path.abspath(args.before), work)

    from rbmc.results import provenance

    loc = runs["local"]
    targets = {
        "further_cells_compile_share_max (< 0.05)": runs["cellwise"]["further_cells_compile_share_max"],
        "second_process_cache_misses (0)": runs["second"]["persistent_cache_in_sweep"]["misses"],
        "local_wall_over_planning_plus_kernels (<= 2)": loc["wall_s"] / (loc["planning_s"] + loc["kernels_s"]),
    }
    if "ray1" in runs and "ray2" in runs:
        targets["ray2_speedup_over_ray1 (>= 1.6)"] = runs["ray1"]["wall_s"] / runs["ray2"]["wall_s"]
    if "before" in runs:
        targets["local_speedup_over_before"] = runs["before"]["wall_s"] / loc["wall_s"]
    for k, v in targets.items():
        print(f"  {k}: {v}")
    import jax

    result = {
        "benchmark": "sweep: batched vs cell by cell vs Ray (local cluster), and vs an earlier revision",
        "cells": args.cells, "cell": {"caves": 1, "sites": 10, "families": ["single_pose"],
                                      "planners": ["naive", "optimal"], "morphologies": ["cable"], "trials": 50,
                                      "sweep": "seed"},
        "runs": runs, "targets": targets, "before_tree": args.before and os.path.basename(os.path.abspath(args.before)),
        "provenance": provenance(),
        "notes": ("Every run in its own process, with its own JAX compilation cache folder, an empty stance cache "
                  "and a warm-up cell first; wall_s is the sweep after the warm-up. planning_s sums the cells' "
                  "own planning wall times (parallel in the pool, so it can exceed the sweep's wall time); "
                  "compile_s and kernels_s sum over distinct batches. Shared 2-core machine: load in machine."),
        "machine": {"platform": platform.platform(), "cpu_count": os.cpu_count(), "python": platform.python_version(),
                    "jax": jax.__version__, "backend": jax.default_backend(),
                    "load": {"before": load_before, "after": os.getloadavg()}},
    }
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    with open(args.out, "w") as f:
        json.dump(result, f, indent=1)
        f.write("\n")
    shutil.rmtree(work, ignore_errors=True)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
