"""Benchmark: stance planner wall time, fast vs paper formulation (issue 3).

For each size in --sizes and seeds 0 .. --caves-1 (``sample_cave(n, seed)``), two tasks:
single-pose hold (robot defaults, t_max 30 N) and the original's 4-pose pick-and-place (t_max
100 N, as manip_task.py). Plans with formulation "fast" (every size) and "paper" (only
--paper-sizes, first --paper-caves caves, with --paper-time-limit; reported as time_limit where
it stops), plus the local-search heuristic alone with its ratio to the proven optimum. Writes
median / max wall time, statuses, gaps and metrics to results/bench/stance.json.

    python experiments/bench_stance.py     # default, bounded (~30 min on the shared 2-core machine):
        # sizes 10 20 30 50, 5 caves, fast limit 30 s; paper at 10 and 20 sites, 5 caves, 120 s
    python experiments/bench_stance.py --paper-sizes 10 20 30 --paper-time-limit 300   # the paper at 300 s
    python experiments/bench_stance.py --paper-sizes 10 20 30 50 --paper-process   # paper solves in a
        # second process, concurrently with the fast ones (one core each on the 2-core machine)

Rows carry the fast search's node / leaf / tuple counts (``details``): a load-independent measure.
Before the timed plans, one 10-site hold cave (seed 1000, not in any size's seeds) is planned
untimed with the fast formulation (and the paper one when it runs in this process), so that a
process's one-off costs (imports, solver set-up, the exact search's compiled loops loaded from
numba's cache) are not charged to the first instance.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time

import numpy as np


def _machine():
    import cvxpy
    import highspy
    import jax

    return {"platform": platform.platform(), "processor": platform.processor(), "cpus": os.cpu_count(),
            "python": sys.version.split()[0], "numpy": np.__version__, "jax": jax.__version__,
            "cvxpy": cvxpy.__version__, "highspy": getattr(highspy, "__version__", "1.16"),
            # threads of the exact search's compiled loops (numba reads NUMBA_NUM_THREADS; default: every core)
            "search_threads": int(os.environ.get("NUMBA_NUM_THREADS") or os.cpu_count() or 1),
            "note": "shared 2-core CPU machine (other jobs running): wall times are indicative and noisy",
            "load_avg_1_5_15": list(os.getloadavg())}


def _summary(rows):
    times = [r["solve_time_s"] for r in rows]
    return {"n": len(rows), "median_s": statistics.median(times) if times else None,
            "max_s": max(times) if times else None,
            "statuses": {s: sum(r["status"] == s for r in rows) for s in sorted({r["status"] for r in rows})},
            "max_gap": max((r["gap"] for r in rows if r["gap"] is not None), default=None)}


def _plan_row(n: int, seed: int, tk: str, form: str, method: str, limit: float) -> dict:
    """Plan one (size, cave, task) with one formulation and return its benchmark row."""
    from rbmc.models import Robot, hold_task, pick_and_place_task, sample_cave
    from rbmc.plan.stance import plan_stance

    robot = Robot() if tk == "hold" else Robot(t_max=100.0)
    task = hold_task(robot) if tk == "hold" else pick_and_place_task(robot)
    plan = plan_stance(robot, sample_cave(n, seed), task, method, formulation="fast" if form == "-" else form,
                       time_limit=limit)
    row = {"n_sites": n, "seed": seed, "task": tk, "formulation": form, "method": method,
           "metric": plan.metric if np.isfinite(plan.metric) else None, "status": plan.status,
           "gap": plan.gap if np.isfinite(plan.gap) else None, "solve_time_s": plan.solve_time_s,
           "assignment": plan.assignment.tolist(), "incumbent_source": plan.incumbent_source,
           "details": {k: v for k, v in plan.details.items() if isinstance(v, (int, float, str))}}
    print(f"n={n:3d} seed={seed} {tk:15s} {method:9s} {form:5s} {plan.status:10s} "
          f"metric={plan.metric:9.4f} gap={plan.gap:.1e} t={plan.solve_time_s:7.2f}s", flush=True)
    return row


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[10, 20, 30, 50])
    ap.add_argument("--caves", type=int, default=5)
    ap.add_argument("--tasks", nargs="+", default=["hold", "pick_and_place"])
    ap.add_argument("--fast-time-limit", type=float, default=30.0)
    ap.add_argument("--paper-sizes", type=int, nargs="*", default=[10, 20])
    ap.add_argument("--paper-caves", type=int, default=5)
    ap.add_argument("--paper-time-limit", type=float, default=120.0)
    ap.add_argument("--out", default="results/bench/stance.json")
    ap.add_argument("--paper-process", action="store_true",
                    help="run the paper formulation's solves in a second process, concurrently")
    args = ap.parse_args(argv)

    machine = _machine()  # load average at the start
    for form in ["fast"] + (["paper"] if args.paper_sizes and not args.paper_process else []):
        _plan_row(10, 1000, "hold", form, "optimal", args.fast_time_limit)  # untimed warm-up (module doc)
    t_start = time.perf_counter()
    jobs = []
    for n in args.sizes:
        for seed in range(args.caves):
            for tk in args.tasks:
                jobs.append((n, seed, tk, "fast", "optimal", args.fast_time_limit))
                if n in args.paper_sizes and seed < args.paper_caves:
                    jobs.append((n, seed, tk, "paper", "optimal", args.paper_time_limit))
                jobs.append((n, seed, tk, "-", "heuristic", args.fast_time_limit))
    if args.paper_process:
        # The paper formulation's solves run in one worker process (its own core of the two), the
        # fast ones here: the same caves, one run, and each wall time measured on one core.
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        pool = ProcessPoolExecutor(max_workers=1, mp_context=mp.get_context("spawn"))
        futures = [pool.submit(_plan_row, *j) for j in jobs if j[3] == "paper"]
        rows = [_plan_row(*j) for j in jobs if j[3] != "paper"]
        rows += [f.result() for f in futures]
        pool.shutdown()
        order = {j[:5]: i for i, j in enumerate(jobs)}
        rows.sort(key=lambda r: order[(r["n_sites"], r["seed"], r["task"], r["formulation"], r["method"])])
    else:
        rows = [_plan_row(*j) for j in jobs]
    # heuristic optimality ratio against the proven fast optimum
    best = {(r["n_sites"], r["seed"], r["task"]): r["metric"] for r in rows
            if r["formulation"] == "fast" and r["status"] == "optimal"}
    for r in rows:
        if r["method"] == "heuristic":
            ref = best.get((r["n_sites"], r["seed"], r["task"]))
            r["optimality_ratio"] = (r["metric"] / ref) if (ref and r["metric"] is not None) else None
    summary = {}
    for n in args.sizes:
        for tk in args.tasks:
            for form, method in (("fast", "optimal"), ("paper", "optimal"), ("-", "heuristic")):
                sel = [r for r in rows if r["n_sites"] == n and r["task"] == tk and r["formulation"] == form
                       and r["method"] == method]
                if sel:
                    s = _summary(sel)
                    if method == "heuristic":
                        ratios = [r["optimality_ratio"] for r in sel if r.get("optimality_ratio") is not None]
                        s["median_ratio"] = statistics.median(ratios) if ratios else None
                        s["min_ratio"] = min(ratios) if ratios else None
                    summary[f"{tk}/{n}/{method if method == 'heuristic' else form}"] = s
    # agreement of fast and paper where both proved optimality
    agree = []
    for r in rows:
        if r["formulation"] == "paper" and r["status"] == "optimal":
            f = best.get((r["n_sites"], r["seed"], r["task"]))
            if f is not None:
                agree.append(abs(f - r["metric"]) / max(abs(r["metric"]), 1e-12))
    from rbmc.results.provenance import provenance

    out = {"benchmark": "stance", "provenance": provenance(), "machine": machine,
           "load_avg_end_1_5_15": list(os.getloadavg()), "args": vars(args),
           "total_time_s": time.perf_counter() - t_start, "summary": summary,
           "fast_vs_paper_max_rel_diff": max(agree) if agree else None, "rows": rows}
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    tmp = args.out + ".tmp"
    with open(tmp, "w") as f:
        json.dump(out, f, indent=1)
    os.replace(tmp, args.out)
    print(json.dumps(summary, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
