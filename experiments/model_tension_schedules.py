"""The work of the tension planner's lane schedules, replayed from measured iteration counts.

    python experiments/model_tension_schedules.py [--instances 20000] [--sizes 65536 262144 1000000]
        [--shares 8 16 32] [--out results/bench/tension-schedule-model.json]

Each instance's phase-1 and phase-2 iteration counts are measured once (``bench_tension``'s
instances, float32, this machine's backend; each schedule takes an instance through the same
iterations, so the counts do not depend on the schedule). A batch of B instances (drawn with
replacement, seed 0) is then replayed through each schedule's rules, per phase:

- ``plain``: one vmapped while-loop: B lanes for as many iterations as the slowest instance;
- ``compacted``: ``solver._stage_sizes(B)`` stages of COMPACT_BUDGET iterations, each stage
  running while more instances are unfinished than the next stage holds (``_compacted_loop``);
- ``refill/S``: ceil(B / S) lanes (at least ACCEL_MIN_LANES), each taking the next unstarted
  instance as soon as its own finishes (``_refill_loop``), until the last finishes.

Recorded per (morphology, B, schedule): lane-iterations per instance (the loop's work, what a
memory-bound GPU pays) and sequential loop iterations (what launch overhead multiplies). A model,
not a timing: it leaves out the refilled loop's per-iteration gathers and the compaction's
re-packing (``bench_tension_schedule.py`` times the schedules on a device).
"""

from __future__ import annotations

import argparse
import heapq
import json
import os
import sys

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_tension import make_instances  # noqa: E402


def iteration_counts(inst, boom: bool) -> tuple[np.ndarray, np.ndarray]:
    """(phase-1 iterations of every instance, phase-2 iterations of the feasible ones)."""
    from rbmc.plan.tension import ipm, solver

    def run(G, w, u, m, s, sh):
        tol = ipm.tolerances(G.dtype)
        G, w, u, m, s, sh, _, _ = solver._prepare(G, w, u, m, s, sh if boom else None, True)
        ctx, d, st1 = jax.vmap(lambda *x: solver._stage1(*x, boom=boom))(G, w, u, m, s, sh)
        st1 = solver._compacted_loop(d, st1, phase1=True, boom=boom, tol=tol, max_iter=40)
        ctx, d2, st2 = jax.vmap(lambda c, d1, s1: solver._stage2(c, d1, s1, boom=boom))(ctx, d, st1)
        st2 = solver._compacted_loop(d2, st2, phase1=False, boom=boom, tol=tol, max_iter=60)
        return st1.it, st2.it, ctx["feasible"]

    args = [jnp.asarray(inst[k], jnp.float32) for k in ("G", "w", "upper", "mu", "sigma", "shoulder")]
    i1, i2, feasible = (np.asarray(x) for x in jax.jit(run)(*args))
    return i1, i2[feasible]


def plain(it: np.ndarray) -> tuple[float, int]:
    return float(it.max()), int(it.max())


def compacted(it: np.ndarray) -> tuple[float, int]:
    from rbmc.plan.tension import solver

    B, budget = it.size, solver.COMPACT_BUDGET
    sizes = solver._stage_sizes(B)
    work = loops = t = 0
    for j, W in enumerate(sizes):
        rest = sizes[j + 1] if j + 1 < len(sizes) else 0
        while np.count_nonzero(it > t) > rest:
            work += W * budget
            loops += budget
            t += budget
    return work / B, loops


def refill(it: np.ndarray, lanes: int) -> tuple[float, int]:
    free = [0] * min(lanes, it.size)  # the iteration at which each lane is next free
    for n in it:
        t = heapq.heappop(free)
        heapq.heappush(free, t + max(int(n), 1))
    end = max(free)
    return end * len(free) / it.size, end


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--instances", type=int, default=20000)
    ap.add_argument("--sizes", type=int, nargs="+", default=[65536, 262144, 1000000])
    ap.add_argument("--shares", type=int, nargs="+", default=[8, 16, 32])
    ap.add_argument("--out", default="results/bench/tension-schedule-model.json")
    args = ap.parse_args(argv)
    from rbmc.plan.tension import solver
    from rbmc.results import provenance

    inst = make_instances(np.random.default_rng(0), args.instances)
    rng = np.random.default_rng(0)
    rows, counts = [], {}
    for morph in ("cable", "boom"):
        phases = iteration_counts(inst, morph == "boom")
        counts[morph] = {f"phase{p + 1}": dict(mean=float(x.mean()), median=float(np.median(x)), max=int(x.max()),
                                               p90=float(np.percentile(x, 90)), n=int(x.size))
                         for p, x in enumerate(phases)}
        for B in args.sizes:
            draws = [rng.choice(x, B) for x in phases]
            sched = {"plain": plain, "compacted": compacted}
            for S in args.shares:
                sched[f"refill/{S}"] = lambda it, S=S: refill(it, max(solver.ACCEL_MIN_LANES, -(-it.size // S)))
            for name, f in sched.items():
                per = [f(it) for it in draws]
                rows.append(dict(morphology=morph, batch=B, schedule=name,
                                 lane_iterations_per_instance=sum(w for w, _ in per),
                                 loop_iterations=sum(n for _, n in per),
                                 mean_iterations=float(sum(it.mean() for it in draws))))
                r = rows[-1]
                print(f"{morph} {B:>8} {name:>10}: {r['lane_iterations_per_instance']:6.2f} lane-iterations per instance "
                      f"(mean {r['mean_iterations']:.2f}), {r['loop_iterations']} loop iterations", flush=True)
    out = dict(benchmark="tension_schedule_model", provenance=provenance(), backend=jax.default_backend(),
               args=vars(args), iteration_counts=counts,
               constants=dict(COMPACT_BUDGET=solver.COMPACT_BUDGET, COMPACT_SHRINK=solver.COMPACT_SHRINK,
                              COMPACT_STAGES=solver.COMPACT_STAGES, COMPACT_MIN_LANES=solver.COMPACT_MIN_LANES,
                              ACCEL_MIN_LANES=solver.ACCEL_MIN_LANES), rows=rows)
    os.makedirs(os.path.dirname(args.out) or ".", exist_ok=True)
    with open(args.out, "w") as f:
        json.dump(out, f, indent=1)


if __name__ == "__main__":
    main()
