"""Benchmark: one 21^3 = 9261-point workspace grid for one stance (seed-0 cave), cables and booms,
float64 and float32, compile time apart from run time. Writes results/bench/workspace.json.

Device-agnostic: runs on whatever JAX's default device is (CPU here, an H100 later).

    python experiments/bench_workspace.py [--repeats 5] [--out results/bench/workspace.json]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

from rbmc.models import Robot, sample_cave  # noqa: E402
from rbmc.results.provenance import provenance  # noqa: E402
from rbmc.workspace import WorkspaceOptions, workspace  # noqa: E402

STANCES = {"optimal": [4, 9, 12, 7, 15, 11, 14, 0], "naive": [7, 1, 4, 10, 11, 17, 8, 2]}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--spacing", type=float, default=1.0)
    ap.add_argument("--out", default="results/bench/workspace.json")
    args = ap.parse_args(argv)
    cave = sample_cave(20, 0)
    limits = [[-10.0, 10.0]] * 3
    rows = []
    for dtype in (np.float64, np.float32):
        for morph in ("cable", "boom"):
            robot = Robot(morphology=morph)
            for sname, asg in STANCES.items():
                for oname, opts in (("wrench-only", WorkspaceOptions(cone=False, cave="off")), ("full", WorkspaceOptions(max_reach=20.0))):
                    t0 = time.perf_counter()
                    ws = workspace(robot, cave, asg, limits=limits, spacing=args.spacing, options=opts, dtype=dtype)
                    first = time.perf_counter() - t0
                    times = []
                    for _ in range(args.repeats):
                        t0 = time.perf_counter()
                        ws = workspace(robot, cave, asg, limits=limits, spacing=args.spacing, options=opts, dtype=dtype)
                        times.append(time.perf_counter() - t0)
                    run = float(np.median(times))
                    row = {"dtype": np.dtype(dtype).name, "morphology": morph, "stance": sname, "filters": oname,
                           "points": int(ws.points.shape[0]), "first_call_s": first, "compile_s_estimate": max(first - run, 0.0),
                           "run_s_median": run, "run_s_min": float(np.min(times)), "points_per_s": ws.points.shape[0] / run,
                           "feasible_points": int(ws.volume["count"]), "boom_points_solved": int(ws.checks.solved.sum()),
                           "undecided": int(ws.checks.undecided.sum())}
                    rows.append(row)
                    print(f"{row['dtype']:8} {morph:6} {sname:8} {oname:12} run {run:7.3f} s  first call {first:6.2f} s  "
                          f"feasible {row['feasible_points']:5d}  solved {row['boom_points_solved']:5d}  undecided {row['undecided']}")
    out = {
        "benchmark": "workspace grid, one stance, task = hold against gravity (seed-0 20-site cave)",
        "provenance": provenance(),
        "grid": {"limits": limits, "spacing": args.spacing, "points": rows[0]["points"]},
        "repeats": args.repeats,
        "notes": ("Shared 2-core CPU machine (other engineers' jobs running): figures are indicative. "
                  "first_call_s includes JIT compilation (one compile per grid size / boom solve bucket); "
                  "run_s is the median of repeated calls, end to end (host padding + JAX + host reductions). "
                  "Booms solve only the points the cheap tests leave open (boom_points_solved)."),
        "machine": {"platform": platform.platform(), "processor": platform.processor(), "cpu_count": os.cpu_count(),
                    "python": platform.python_version(), "jax": jax.__version__, "device": str(jax.devices()[0]),
                    "backend": jax.default_backend()},
        "rows": rows,
    }
    os.makedirs(os.path.dirname(args.out), exist_ok=True)
    with open(args.out, "w") as f:
        json.dump(out, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
