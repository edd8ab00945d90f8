"""The tension planner's lane schedules against each other, on one device, in one process.

    python experiments/bench_tension_schedule.py [--sizes 262144 1000000] [--dtype float32]
        [--morphologies cable boom] [--schedules plain compacted refill/16 refill/32] [--repeats 3]
        [--out results/bench/tension-schedule.json]

Schedules (each a fresh ``jax.jit`` of ``solve_tensions`` on ``bench_tension``'s instances):
- ``plain``: one vmapped while-loop over the whole batch (``chunk_size=None``), which runs until
  the batch's slowest instance has finished;
- ``compacted``: lane compaction (``compact=True``: unfinished instances re-packed every
  COMPACT_BUDGET iterations onto shrinking stages);
- ``refill/S``: refilled lanes (``compact="refill"``) with ``solver.ACCEL_LANE_SHARE = S``
  (ceil(B / S) lanes, at least ACCEL_MIN_LANES; on a CPU the lanes are REFILL_LANES whatever S);
- ``compacted@B,S,N,L``: compaction with COMPACT_BUDGET B, COMPACT_SHRINK S, COMPACT_STAGES N and
  COMPACT_MIN_LANES L (a prefix of them may be given; the others keep their current values: set
  by the previous schedule that named them, so list the defaults again to restore them).
Each row: compile seconds, best-of-``--repeats`` run seconds, solves/s, status counts, and the
plans' agreement with the first schedule's (status differences and their pairs, max |log_p|
and |t| differences): every schedule takes each instance through the same iterations, so plans
agree to rounding.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import jax
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_tension import make_instances  # noqa: E402


def run_schedule(data, schedule: str, boom: bool, repeats: int) -> tuple[dict, dict]:
    from rbmc.plan.tension import solve_tensions, solver

    schedule, _, knobs = schedule.partition("@")
    if knobs:  # compaction constants for this schedule: budget,shrink,stages,min_lanes
        values = [int(v) for v in knobs.split(",")]
        for name, v in zip(("COMPACT_BUDGET", "COMPACT_SHRINK", "COMPACT_STAGES", "COMPACT_MIN_LANES"), values):
            setattr(solver, name, v)
    if schedule == "plain":
        kw = dict(chunk_size=None, compact=False)
    elif schedule == "compacted":
        kw = dict(compact=True)
    elif schedule.startswith("refill/"):
        solver.ACCEL_LANE_SHARE = int(schedule.split("/")[1])
        kw = dict(compact="refill")
    else:
        raise SystemExit(f"--schedules: unknown schedule {schedule!r}")
    fn = jax.jit(lambda G, w, u, m, s, sh: solve_tensions(G, w, u, m, s, sh if boom else None, **kw))
    args = [jax.device_put(data[k]) for k in ("G", "w", "upper", "mu", "sigma", "shoulder")]
    t0 = time.perf_counter()
    compiled = fn.lower(*args).compile()
    compile_s = time.perf_counter() - t0
    plan = jax.block_until_ready(compiled(*args))
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        plan = jax.block_until_ready(compiled(*args))
        times.append(time.perf_counter() - t0)
    B = len(data["G"])
    st = np.asarray(plan.status)
    row = dict(schedule=schedule + (f"@{knobs}" if knobs else ""),
               compaction={k: getattr(solver, k) for k in ("COMPACT_BUDGET", "COMPACT_SHRINK", "COMPACT_STAGES",
                                                             "COMPACT_MIN_LANES")}, batch=B, compile_s=compile_s, run_s=min(times), run_s_all=times,
               solves_per_s=B / min(times), status_counts=np.bincount(st, minlength=7).tolist(),
               median_iterations=float(np.median(np.asarray(plan.iterations))),
               max_iterations=int(np.asarray(plan.iterations).max()))
    keep = dict(status=st, log_p=np.asarray(plan.log_p, np.float64), t=np.asarray(plan.t, np.float64))
    return row, keep


def agreement(ref: dict, now: dict) -> dict:
    diff = ref["status"] != now["status"]
    both = (ref["status"] == 0) & (now["status"] == 0)
    return dict(status_differs=int(diff.sum()),
                pairs=sorted({f"{a}->{b}" for a, b in zip(ref["status"][diff].tolist(), now["status"][diff].tolist())}),
                max_abs_log_p_diff_both_optimal=float(np.max(np.abs(ref["log_p"] - now["log_p"])[both], initial=0.0)),
                max_abs_t_diff_both_optimal=float(np.max(np.abs(ref["t"] - now["t"])[both], initial=0.0)))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[262144, 1000000])
    ap.add_argument("--dtype", default="float32", choices=["float32", "float64"])
    ap.add_argument("--morphologies", nargs="+", default=["cable", "boom"])
    ap.add_argument("--schedules", nargs="+", default=["plain", "compacted", "refill/16", "refill/32"])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", default="results/bench/tension-schedule.json")
    args = ap.parse_args(argv)
    if args.dtype == "float64":
        jax.config.update("jax_enable_x64", True)
    from rbmc.results import provenance

    dtype = np.dtype(args.dtype).type
    inst = make_instances(np.random.default_rng(0), 20000)
    rows = []
    for morph in args.morphologies:
        for size in args.sizes:
            reps = int(np.ceil(size / len(inst["G"])))
            data = {k: np.concatenate([v] * reps)[:size].astype(dtype) for k, v in inst.items()}
            ref = None
            for schedule in args.schedules:
                row, keep = run_schedule(data, schedule, morph == "boom", args.repeats)
                row["morphology"] = morph
                if ref is None:
                    ref, row["agreement_with"] = keep, None
                else:
                    row["agreement_with"] = args.schedules[0]
                    row["agreement"] = agreement(ref, keep)
                rows.append(row)
                print(f"{morph} {size:>8} {schedule:>10}: compile {row['compile_s']:5.1f} s, "
                      f"{row['solves_per_s']:.3g} solves/s, statuses {row['status_counts']}, "
                      f"{row.get('agreement', '')}", flush=True)
    d = jax.devices()[0]
    out = dict(benchmark="tension_schedule", provenance=provenance(), device=dict(platform=d.platform, kind=d.device_kind),
               args=vars(args), rows=rows)
    os.makedirs(os.path.dirname(args.out) or ".", exist_ok=True)
    with open(args.out, "w") as f:
        json.dump(out, f, indent=1)


if __name__ == "__main__":
    main()
