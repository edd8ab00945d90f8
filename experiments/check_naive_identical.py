"""Check: the naive planner returns the same stances as the pristine previous tree.

For every Fig. 7 input (configs/paper/fig7.toml: its caves, families and tasks, the paper
planning settings) plans the naive stance in two processes, one importing rbmc from this tree and
one from --before (default /work/main/.before), and compares assignment (equal), status (equal)
and metric (equal to 1e-12 relative). Exit status 0 when all agree. Also prints, per input, how far the
naive MILP's optimum is from its runner-up (a tie would make the stance depend on the solver).

    python experiments/check_naive_identical.py [--before /work/main/.before]

``--worker`` (internal, also used by experiments/bench_naive.py): plan every input with the rbmc
on PYTHONPATH and print one JSON document (plans and per-stance wall times) on the last line.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
CONFIG = os.path.join(ROOT, "configs", "paper", "fig7.toml")


def worker(config: str, repeat: int, margin: bool = False) -> dict:
    """Plan every (cave, family, task) naive stance of ``config``; ``repeat`` timed passes.
    ``margin``: also the gap between the naive MILP's optimum and its runner-up per input
    (needs rbmc.plan.stance.naive_bnb, i.e. this tree)."""
    import rbmc
    from rbmc.config.loader import load_config
    try:
        from rbmc.scenario import build_caves, build_robot, build_tasks
    except ImportError:  # trees where it lived in rbmc.mc
        from rbmc.mc.scenario import build_caves, build_robot, build_tasks
    from rbmc.plan.stance import plan_stance

    cfg = load_config(config)
    robot, p = build_robot(cfg, "cable"), cfg.planning
    args = dict(quality=p.quality, confidence=p.confidence, solver=p.solver, time_limit=p.time_limit)
    inputs = [(ci, f, ti, cave, task) for ci, cave in enumerate(build_caves(cfg)) for f in cfg.tasks.families
              for ti, task in enumerate(build_tasks(cfg, robot, f, ci))]
    for family in cfg.tasks.families:  # compile the scorer for each task shape (not timed)
        _, _, _, cave, task = next(i for i in inputs if i[1] == family)
        plan_stance(robot, cave, task, "naive", **args)
    margins = []
    if margin:  # runner-up objective of the naive MILP: how far the optimum is from a tie
        from rbmc.plan.stance import naive_bnb, site_qualities
        from rbmc.plan.stance.deadline import unlimited
        from rbmc.plan.stance.problem import build_problem

        for ci, f, ti, cave, task in inputs:
            prob = build_problem(robot, cave, task, site_qualities(robot, cave, task, p.quality,
                                                                    confidence=p.confidence))
            best = naive_bnb.solve(prob, unlimited())
            second = naive_bnb.solve(prob, unlimited(), exclude=[best.pairs]) if best.pairs is not None else None
            margins.append(best.objective - second.objective if second is not None and second.pairs is not None
                           else None)
    rows = []
    for rep in range(repeat):
        for ci, f, ti, cave, task in inputs:
            t0 = time.perf_counter()
            plan = plan_stance(robot, cave, task, "naive", **args)
            wall = time.perf_counter() - t0
            rows.append({"cave": ci, "family": f, "task": ti, "repeat": rep,
                         "assignment": [int(a) for a in plan.assignment],
                         "metric": plan.metric if math.isfinite(plan.metric) else str(plan.metric),
                         "status": plan.status, "wall_s": wall, "solve_time_s": plan.solve_time_s,
                         "score_time_s": plan.details.get("score_time_s"),
                         "naive_solver": plan.details.get("naive_solver", "milp"),
                         "naive_nodes": plan.details.get("naive_nodes")})
    return {"rbmc_file": rbmc.__file__, "rbmc_version": getattr(rbmc, "__version__", None), "rows": rows,
            "tie_margins": margins}


def run_worker(pythonpath: str, config: str = CONFIG, repeat: int = 1, margin: bool = False) -> dict:
    """``worker`` in a fresh process importing rbmc from ``pythonpath``."""
    env = dict(os.environ, PYTHONPATH=pythonpath)
    out = subprocess.run([sys.executable, os.path.abspath(__file__), "--worker", "--config", config,
                          "--repeat", str(repeat)] + (["--margin"] if margin else []), env=env, cwd=pythonpath,
                         capture_output=True, text=True)
    if out.returncode != 0:
        raise RuntimeError(f"worker ({pythonpath}) failed:\n{out.stderr[-3000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


def _metric(m):
    return float(m) if not isinstance(m, str) else float(m)


def compare(new: dict, old: dict) -> list[str]:
    """Differences between two workers' plans (empty: identical)."""
    bad = []
    if len(new["rows"]) != len(old["rows"]):
        return [f"{len(new['rows'])} plans vs {len(old['rows'])}"]
    for a, b in zip(new["rows"], old["rows"]):
        where = f"cave {a['cave']} {a['family']} task {a['task']}"
        ma, mb = _metric(a["metric"]), _metric(b["metric"])
        same_metric = ma == mb or (math.isfinite(ma) and abs(ma - mb) <= 1e-12 * abs(mb))
        if a["assignment"] != b["assignment"] or a["status"] != b["status"] or not same_metric:
            bad.append(f"{where}: new {a['assignment']} {a['status']} {ma!r} vs before {b['assignment']} "
                       f"{b['status']} {mb!r}")
    return bad


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--before", default="/work/main/.before")
    ap.add_argument("--config", default=CONFIG)
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--margin", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.worker:
        print(json.dumps(worker(a.config, a.repeat, a.margin)))
        return 0
    new, old = run_worker(ROOT, a.config, margin=True), run_worker(a.before, a.config)
    assert new["rbmc_file"].startswith(ROOT) and old["rbmc_file"].startswith(a.before), (new["rbmc_file"], old["rbmc_file"])
    bad = compare(new, old)
    for r, m in zip(new["rows"], new["tie_margins"]):
        print(f"cave {r['cave']} {r['family']:15s} {r['assignment']} {r['status']} metric={_metric(r['metric']):.12g} "
              f"nodes={r['naive_nodes']} runner-up margin={m if m is None else f'{m:.3e}'}")
    print(f"{len(new['rows'])} naive stances: {'IDENTICAL' if not bad else f'{len(bad)} DIFFER'} "
          f"(new {new['rbmc_file']}, before {old['rbmc_file']})")
    for b in bad:
        print("  " + b)
    m = [x for x in new["tie_margins"] if x is not None]
    if m:  # the MIP gap HiGHS was asked for before was 1e-6 relative; the B&B prunes at 1e-9 absolute
        print(f"no ties: the optimum beats the runner-up by >= {min(m):.3e} (objective units) on all {len(m)} inputs")
    return 0 if not bad else 1


if __name__ == "__main__":
    sys.exit(main())
