"""Probe: how tight are the linear relaxations of the exact stance search at 50 sites (issue 21)?

For each seeded cave (``sample_cave(sites, seed)``, single-pose hold, robot defaults, as
bench_stance.py), runs the fast planner's local search and exact search (``bnb.branch_and_bound``)
to completion or ``--time-limit``, then, over the search's *final* cut pool (every cut
kappa(x) <= r_q + C_q . x valid for every stance x; ``BnbResult.pool``), measures:

- ``per_cut_root``: the search's own bound at the root (the best single cut, each boom on its
  best site for that cut);
- ``lp_root``: the LP over the pool with the assignment polytope (``lpbound.CutLP``), the bound
  an LP phase at the top levels gives;
- ``lp_one_pair``: the same LP with one (boom, site) pair fixed, for every pair (min, median, and
  how many pairs it would eliminate, i.e. bound <= the optimum): what pair fixing by probing gives;
- ``milp``: the MILP over the pool (x binary, HiGHS), started from the search's best stance, with
  ``--milp-time-limit``: its status, incumbent and dual bound, the "MILP warm-started with the
  search's incumbent and cuts" of the issue;
- ``lp_depth2``: the same search again from the same incumbents with the LP bounding the items at
  depth 2 too (``lp_depths=(0, 2)``, the default before the compiled loops; the default bounds
  only the root): its seconds, nodes, status and optimum, against ``bnb_s``, the default exact
  search's own seconds (``search_s`` adds the local search that gives both their incumbents).

Writes results/bench/stance-relaxation.json.

    python experiments/probe_stance_relaxation.py [--sites 50] [--caves 5] [--time-limit 300] [--milp-time-limit 60]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time

import numpy as np


def _problem(n_sites: int, seed: int):
    from rbmc.models import Robot, hold_task, sample_cave
    from rbmc.plan.stance.margins import Margins, restrict
    from rbmc.plan.stance.problem import build_problem
    from rbmc.plan.stance.quality import site_qualities

    robot = Robot()
    cave, task = sample_cave(n_sites, seed), hold_task(robot)
    return restrict(build_problem(robot, cave, task, site_qualities(robot, cave, task)), robot, cave, task, Margins())


def pool_milp(prob, CT: np.ndarray, r: np.ndarray, start: np.ndarray | None, time_limit: float) -> dict:
    """max t s.t. t <= r_q + C_q . x (every pool cut), one site per boom, one boom per site, x
    binary; HiGHS, started from the pairs ``start`` (one per boom)."""
    import highspy

    n, inf = prob.n_pairs, highspy.kHighsInf
    h = highspy.Highs()
    h.setOptionValue("output_flag", False)
    h.setOptionValue("time_limit", float(time_limit))
    for _ in range(n):
        h.addVar(0.0, 1.0)
    h.addVar(-inf, inf)
    h.changeColCost(n, 1.0)
    h.changeObjectiveSense(highspy.ObjSense.kMaximize)
    h.changeColsIntegrality(n, np.arange(n, dtype=np.int32), np.full(n, highspy.HighsVarType.kInteger))
    for b in range(prob.n_booms):
        idx = np.flatnonzero(prob.boom_of == b).astype(np.int32)
        h.addRow(1.0, 1.0, idx.size, idx, np.ones(idx.size))
    for s in range(prob.n_sites):
        idx = np.flatnonzero(prob.site_of == s).astype(np.int32)
        if idx.size:
            h.addRow(-inf, 1.0, idx.size, idx, np.ones(idx.size))
    for q in range(r.size):
        nz = np.flatnonzero(CT[:, q]).astype(np.int32)
        h.addRow(-inf, float(r[q]), nz.size + 1, np.r_[nz, n].astype(np.int32), np.r_[-CT[nz, q], 1.0])
    if start is not None:
        x = np.zeros(n + 1)
        x[start] = 1.0
        x[n] = float(np.min(r + CT[start].sum(0)))
        sol = highspy.HighsSolution()
        sol.col_value = x.tolist()
        h.setSolution(sol)
    t0 = time.perf_counter()
    run = h.run()
    info = h.getInfo()
    return {"run": str(run), "status": h.modelStatusToString(h.getModelStatus()), "objective": float(info.objective_function_value),
            "dual_bound": float(info.mip_dual_bound), "nodes": int(info.mip_node_count),
            "time_s": time.perf_counter() - t0, "time_limit_s": time_limit}


def probe_cave(n_sites: int, seed: int, time_limit: float, milp_time_limit: float) -> dict:
    from rbmc.plan.stance import heuristic
    from rbmc.plan.stance.bnb import branch_and_bound
    from rbmc.plan.stance.deadline import Deadline
    from rbmc.plan.stance.lpbound import CutLP

    prob = _problem(n_sites, seed)
    t0 = time.perf_counter()
    deadline = Deadline(time_limit)
    inc = heuristic.search(prob, deadline=deadline)  # as rbmc.plan.stance.fast.solve
    starts = [(np.array(k), v) for k, v in inc.local_optima if v > -1e5]
    res = branch_and_bound(prob, starts, deadline=deadline)
    search_s = time.perf_counter() - t0
    deeper = branch_and_bound(prob, starts, time_limit=time_limit, lp_depths=(0, 2))
    lp_depth2 = {"search_s": deeper.time_s, "nodes": deeper.nodes, "status": deeper.status,
                 "metric": deeper.metric}
    CT, r = res.pool
    target = res.metric * (1 + 1e-6)
    relax = np.stack([CT[prob.boom_of == b].max(0) for b in range(prob.n_booms)]).sum(0)
    lp = CutLP(prob)
    lp.sync(CT, r)
    t1 = time.perf_counter()
    root = lp.bound(np.zeros(0, np.int64))
    one = np.array([lp.bound(np.array([e])) for e in range(prob.n_pairs)])
    lp_s = time.perf_counter() - t1
    finite = one[np.isfinite(one)]
    row = {"n_sites": n_sites, "seed": seed, "n_pairs": prob.n_pairs, "status": res.status, "metric": res.metric,
           "bound": res.bound, "search_s": search_s, "bnb_s": res.time_s, "nodes": res.nodes, "cuts": int(r.size),
           "per_cut_root": float(np.min(r + relax)), "lp_root": root,
           "lp_one_pair": {"min": float(finite.min()), "median": float(np.median(finite)),
                           "eliminated": int(np.sum(one <= target)), "time_s": lp_s},
           "milp": pool_milp(prob, CT, r, res.pairs, milp_time_limit), "lp_depth2": lp_depth2}
    m = row["milp"]
    print(f"seed {seed}: {res.status} {res.metric:.4f} in {search_s:.1f} s, {r.size} cuts; root bounds: one cut "
          f"{row['per_cut_root']:.1f}, LP {root:.1f}; one pair fixed: LP >= {finite.min():.1f} "
          f"({row['lp_one_pair']['eliminated']} eliminated); MILP {m['status']} bound {m['dual_bound']:.1f} "
          f"after {m['time_s']:.0f} s; LP at depth 2 too: {lp_depth2['search_s']:.1f} s, {lp_depth2['nodes']} nodes "
          f"(against {res.nodes})", flush=True)
    return row


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sites", type=int, default=50)
    ap.add_argument("--caves", type=int, default=5)
    ap.add_argument("--time-limit", type=float, default=300.0, help="the exact search's limit per cave, s")
    ap.add_argument("--milp-time-limit", type=float, default=60.0)
    ap.add_argument("--out", default="results/bench/stance-relaxation.json")
    args = ap.parse_args(argv)
    from rbmc.results.provenance import provenance

    load_start = list(os.getloadavg())
    rows = [probe_cave(args.sites, seed, args.time_limit, args.milp_time_limit) for seed in range(args.caves)]
    out = {"benchmark": "stance_relaxation", "provenance": provenance(), "args": vars(args),
           "load_avg": {"start": load_start, "end": list(os.getloadavg())}, "cpu_count": os.cpu_count(),
           "note": "one process on the shared 2-core machine", "rows": rows}
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    with open(args.out, "w") as f:
        json.dump(out, f, indent=1, default=lambda v: v.item() if hasattr(v, "item") else str(v))
    print("wrote", args.out)
    return 0 if all(math.isfinite(r_["metric"]) for r_ in rows) else 1


if __name__ == "__main__":
    raise SystemExit(main())
