"""Benchmark: the exact stance search (``rbmc.plan.stance.bnb``) of this tree against an earlier
revision's, on the same seeded caves and the same heuristic incumbents, in one process.

The earlier ``bnb.py`` is read with ``git show REV:rbmc/plan/stance/bnb.py`` and imported as a
module (it uses only the rest of the package, which both share). Each search runs --repeats
times, alternating; the minimum wall time counts (the shared machine is noisy). Node counts and
metrics are reported too: an exact search must return the same optimum.

    python experiments/bench_stance_search.py --baseline 8ca80d0 [--sites 30] [--caves 5] [--task pick_and_place]

Rows also carry each search's status, bound and gap (time-limited searches are compared by them)
and the load average before and after each cave.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _load_revision(rev: str):
    src = subprocess.run(["git", "show", f"{rev}:rbmc/plan/stance/bnb.py"], cwd=ROOT, check=True,
                         capture_output=True, text=True).stdout
    path = os.path.join(tempfile.mkdtemp(prefix="rbmc-bnb-"), "bnb_baseline.py")
    with open(path, "w") as f:
        f.write(src)
    spec = importlib.util.spec_from_file_location("bnb_baseline", path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses look their module up there
    spec.loader.exec_module(mod)
    return mod


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", required=True, help="git revision of the earlier search")
    ap.add_argument("--sites", type=int, default=30)
    ap.add_argument("--caves", type=int, default=5)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--time-limit", type=float, default=60.0)
    ap.add_argument("--task", choices=["hold", "pick_and_place"], default="hold")
    ap.add_argument("--out", default=os.path.join(ROOT, "results", "bench", "stance-search.json"))
    args = ap.parse_args(argv)

    from rbmc.models import Robot, hold_task, pick_and_place_task, sample_cave
    from rbmc.plan.stance import bnb, heuristic
    from rbmc.plan.stance.problem import build_problem
    from rbmc.plan.stance.quality import site_qualities
    from rbmc.results.provenance import provenance

    searches = {"baseline": _load_revision(args.baseline).branch_and_bound, "current": bnb.branch_and_bound}
    robot = Robot() if args.task == "hold" else Robot(t_max=100.0)  # as bench_stance.py
    task = hold_task(robot) if args.task == "hold" else pick_and_place_task(robot)
    rows = []
    for seed in range(args.caves):
        cave = sample_cave(args.sites, seed)
        prob = build_problem(robot, cave, task, site_qualities(robot, cave, task, "unit"))
        inc = heuristic.search(prob, n_starts=6, seed=0)  # the incumbents plan_stance passes
        starts = [(np.array(k), v) for k, v in inc.local_optima if v > -1e5]
        row = {"seed": seed, "load_before": list(os.getloadavg())}
        for _ in range(args.repeats):
            for name, search in searches.items():
                r = search(prob, starts, time_limit=args.time_limit)
                prev = row.get(name)
                row[name] = {"time_s": min(r.time_s, prev["time_s"]) if prev else r.time_s, "nodes": r.nodes,
                             "metric": r.metric, "status": r.status, "bound": r.bound, "gap": r.gap,
                             "tuples": r.tuples}
        row["load_after"] = list(os.getloadavg())
        rows.append(row)
        print(seed, {k: (round(v["time_s"], 2), v["status"], round(v["metric"], 4), round(v["gap"], 4))
                     for k, v in row.items() if isinstance(v, dict)}, flush=True)
    summary = {name: {"median_s": statistics.median(r[name]["time_s"] for r in rows),
                      "max_s": max(r[name]["time_s"] for r in rows),
                      "optimal": sum(r[name]["status"] == "optimal" for r in rows),
                      "max_gap": max(r[name]["gap"] for r in rows)} for name in searches}
    # an exact search must return the same optimum where both proved it
    summary["same_metrics"] = all(abs(r["baseline"]["metric"] - r["current"]["metric"])
                                  <= 1e-6 * abs(r["baseline"]["metric"]) for r in rows
                                  if r["baseline"]["status"] == r["current"]["status"] == "optimal")
    out = {"benchmark": "stance search, current vs baseline revision", "provenance": provenance(), "baseline": args.baseline,
           "sites": args.sites, "task": args.task, "time_limit_s": args.time_limit, "machine": {"platform": platform.platform(), "cpus": os.cpu_count(),
                                                            "load_avg_1_5_15": list(os.getloadavg()),
                                                            "python": sys.version.split()[0]},
           "summary": summary, "rows": rows}
    with open(args.out, "w") as f:
        json.dump(out, f, indent=1)
    print(json.dumps(summary, indent=1))
    return 0 if summary["same_metrics"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
