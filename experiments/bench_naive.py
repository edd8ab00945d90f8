"""Benchmark: the naive stance planner per stance on the 10 Fig. 7 caves (issue 21), this tree vs
the pristine previous tree, each in its own process, in one script run.

Every (cave, family, task) of configs/paper/fig7.toml (20 stances, 20 sites) is planned --repeat
times after one untimed plan (the scorer's JAX compile). Per stance: wall time of the whole
``plan_stance`` call (qualities, pruning, solve and the final scoring), ``solve_time_s`` (planning
without the scoring) and ``details.score_time_s``. Writes median / max of each, the machine's
load average before and after each side, rbmc version and commit to results/bench/naive.json, and
whether both trees returned identical stances (experiments/check_naive_identical.py's test).

    python experiments/bench_naive.py [--before /work/main/.before] [--repeat 3]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import check_naive_identical as chk  # noqa: E402


def _stats(rows, key):
    v = [r[key] for r in rows if r[key] is not None]
    return {"median_s": statistics.median(v), "max_s": max(v), "mean_s": statistics.fmean(v), "n": len(v)}


def _side(pythonpath: str, repeat: int) -> dict:
    load_before = list(os.getloadavg())
    res = chk.run_worker(pythonpath, repeat=repeat)
    rows = res["rows"]
    return {"rbmc_file": res["rbmc_file"], "load_avg_1_5_15_before": load_before,
            "load_avg_1_5_15_after": list(os.getloadavg()), "wall": _stats(rows, "wall_s"),
            "solve": _stats(rows, "solve_time_s"), "score": _stats(rows, "score_time_s"),
            "solvers": sorted({r["naive_solver"] for r in rows}), "rows": rows}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--before", default="/work/main/.before")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--out", default=os.path.join(chk.ROOT, "results", "bench", "naive.json"))
    a = ap.parse_args(argv)
    sys.path.insert(0, chk.ROOT)
    import rbmc  # this tree (ROOT first on sys.path)
    from rbmc.results.provenance import provenance

    new = _side(chk.ROOT, a.repeat)
    old = _side(a.before, a.repeat)
    identical = not chk.compare({"rows": [r for r in new["rows"] if r["repeat"] == 0]},
                                {"rows": [r for r in old["rows"] if r["repeat"] == 0]})
    prov = provenance(devices=False)
    doc = {"provenance": prov, "benchmark": "naive stance planner per stance, Fig. 7 caves (20 sites, single_pose + pick_and_place)",
           "target": "< 0.3 s per stance at 20 sites on 2 CPU cores (paper: 0.244 s, MOSEK)",
           "rbmc_version": rbmc.__version__, "commit": prov["commit"], "dirty": prov["dirty"],
           "machine": {"platform": platform.platform(), "cpus": os.cpu_count(), "python": sys.version.split()[0],
                       "note": "shared 2-core CPU machine (other jobs running): wall times are indicative"},
           "repeat": a.repeat, "identical_stances": identical, "new": new, "before": old,
           "speedup_median_wall": old["wall"]["median_s"] / new["wall"]["median_s"]}
    os.makedirs(os.path.dirname(a.out), exist_ok=True)
    with open(a.out, "w") as f:
        json.dump(doc, f, indent=1)
    for name, side in (("new", new), ("before", old)):
        print(f"{name:7s} wall median {side['wall']['median_s']:.3f} s max {side['wall']['max_s']:.3f} s | solve median "
              f"{side['solve']['median_s']:.3f} max {side['solve']['max_s']:.3f} | score median "
              f"{side['score']['median_s']:.3f} | load {side['load_avg_1_5_15_before']}")
    print(f"identical stances: {identical}; wrote {a.out}")
    return 0 if identical else 1


if __name__ == "__main__":
    sys.exit(main())
