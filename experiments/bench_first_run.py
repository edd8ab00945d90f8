"""A newcomer's first run, measured: `rbmc run` with no config (the shipped default, the paper's
Fig. 7 study) into a fresh run directory with empty JAX and numba caches, then the same
command again (every cell kept), and whether the printed study equals the committed headline
(results/paper/fig7.json, variant "paper"): same groups, same counts. Writes
results/bench/first-run.json.

    python experiments/bench_first_run.py [--workdir DIR]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from rbmc.results import provenance  # noqa: E402

RATES = ("success", "geometric_failure", "stochastic_failure")


def _run(cmd: list[str], cwd: str, env: dict) -> tuple[float, subprocess.CompletedProcess]:
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True)
    return time.perf_counter() - t0, proc


def same_as_headline(summary: dict, fig7: dict) -> list[str]:
    """Differences between a run's top summary and fig7.json's headline groups (empty: identical)."""
    head = fig7["variants"][fig7["headline_variant"]]["groups"]
    (cell,) = summary["cells"]
    got = {(g["planner"], g["morphology"], g["family"]): g for g in cell["groups"]}
    diffs = []
    for g in head:
        key = (g["planner"], g["morphology"], g["family"])
        mine = got.get(key)
        if mine is None:
            diffs.append(f"{key}: missing")
            continue
        for k in RATES:
            if (mine[k]["count"], mine["n_trials"]) != (g[k]["count"], g["n_trials"]):
                diffs.append(f"{key} {k}: {mine[k]['count']}/{mine['n_trials']} vs {g[k]['count']}/{g['n_trials']}")
    return diffs


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workdir", default=None, help="scratch folder (default: a new temp folder, removed after)")
    ap.add_argument("--out", default=os.path.join(ROOT, "results", "bench", "first-run.json"))
    args = ap.parse_args()
    work = args.workdir or tempfile.mkdtemp(prefix="rbmc-first-run-")
    # cold compilation caches: JAX's, and numba's for the exact stance search's compiled loops
    # (NUMBA_CACHE_DIR overrides where numba keeps them, beside the installed package by default)
    env = {**os.environ, "RBMC_JAX_CACHE": os.path.join(work, "jax-cache"),
           "NUMBA_CACHE_DIR": os.path.join(work, "numba-cache")}
    out = os.path.join(work, "runs", "default")
    rbmc = [sys.executable, "-m", "rbmc.cli"]
    t_help, p_help = _run(rbmc + ["--help"], work, env)
    t_cold, p_cold = _run(rbmc + ["run", "--output", out], work, env)
    t_again, p_again = _run(rbmc + ["run", "--output", out], work, env)
    with open(os.path.join(out, "summary.json")) as f:
        summary = json.load(f)
    with open(os.path.join(ROOT, "results", "paper", "fig7.json")) as f:
        fig7 = json.load(f)
    diffs = same_as_headline(summary, fig7)
    with open(os.path.join(out, "cells", "cell-0000", "timings.json")) as f:
        timings = json.load(f)["timings_s"]
    result = {
        "benchmark": "first-run", "command": "rbmc run (no config), fresh run directory, empty JAX cache",
        "help_wall_s": round(t_help, 2),
        "cold": {"wall_s": round(t_cold, 1), "returncode": p_cold.returncode, "cell_timings_s":
                 {k: round(v, 1) for k, v in timings.items()}, "load_average_end": os.getloadavg()},
        "again": {"wall_s": round(t_again, 1), "returncode": p_again.returncode,
                  "kept": "finished earlier, kept" in p_again.stderr},
        "table_equals_headline_fig7": not diffs, "differences": diffs[:20],
        "stdout_tail": p_cold.stdout[-4000:], "provenance": provenance(),
    }
    os.makedirs(os.path.dirname(args.out), exist_ok=True)
    with open(args.out, "w") as f:
        json.dump(result, f, indent=1)
    print(json.dumps({k: v for k, v in result.items() if k != "stdout_tail"}, indent=1))
    if not args.workdir:
        shutil.rmtree(work, ignore_errors=True)
    return 0 if (not diffs and p_cold.returncode == 0 and p_again.returncode == 0) else 1


if __name__ == "__main__":
    sys.exit(main())
