"""Wall-clock check of ``plan_stance(time_limit=...)`` on large caves (not a test: timings vary
with load). Writes results/bench/time_limit.json: per (sites, formulation, limit) the elapsed
planning time (``solve_time_s``), the scoring time and the status.

    python experiments/bench_time_limit.py --sites 100 500 --limits 5 30
"""

from __future__ import annotations

import argparse
import json
import os
import time

from rbmc.models import Robot, hold_task, sample_cave
from rbmc.plan.stance import plan_stance
from rbmc.results import provenance


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--sites", type=int, nargs="+", default=[100, 500])
    ap.add_argument("--limits", type=float, nargs="+", default=[5.0, 30.0])
    ap.add_argument("--formulations", nargs="+", default=["fast"])
    ap.add_argument("--out", default="results/bench/time_limit.json")
    a = ap.parse_args()
    robot = Robot()
    task = hold_task(robot)
    rows = []
    for n in a.sites:
        cave = sample_cave(n, 0)
        for form in a.formulations:
            for lim in a.limits:
                t0 = time.perf_counter()
                plan = plan_stance(robot, cave, task, "optimal", formulation=form, time_limit=lim)
                wall = time.perf_counter() - t0
                row = {"sites": n, "formulation": form, "time_limit_s": lim, "wall_s": round(wall, 3),
                       "solve_time_s": round(plan.solve_time_s, 3),
                       "score_time_s": round(plan.details.get("score_time_s", 0.0), 3), "status": plan.status,
                       "stopped_in": plan.details.get("deadline", {}).get("stopped_in"),
                       "overshoot_s": round(plan.solve_time_s - lim, 3)}
                print(json.dumps(row), flush=True)
                rows.append(row)
    os.makedirs(os.path.dirname(a.out), exist_ok=True)
    with open(a.out, "w") as f:
        json.dump({"cpu_count": os.cpu_count(), "rows": rows, "provenance": provenance()}, f, indent=1)


if __name__ == "__main__":
    main()
