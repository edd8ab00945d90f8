"""Benchmark the Monte-Carlo evaluator end to end on the paper's Fig. 7 study.

Runs configs/paper/fig7.toml (10 caves x 1000 tasks x {naive, optimal} x {cable, boom} x
{single-pose, pick-and-place} = 80,000 trials) twice in one process: first with an empty stance
cache (uncached: planning included), then again with the plans cached. Reports the time of each
stage (planning, compile, sampling, geometry, tensions, transfer, reporting) and trials per second,
and writes results/bench/mc[-<device>].json.

    python experiments/bench_mc.py [--trials-total 1e6] [--dtype float32] [--set key=value ...]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import tempfile
import time

import jax

from rbmc.config import load_config
from rbmc.mc.evaluator import evaluate_cell
from rbmc.mc.run import _versions
from rbmc.results.provenance import provenance

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default=os.path.join(ROOT, "configs", "paper", "fig7.toml"))
    ap.add_argument("--trials-total", type=float, default=None,
                    help="total trials (spread over the config's groups); default: the config's")
    ap.add_argument("--cache-dir", default=None, help="reuse this stance cache (default: a fresh temp dir)")
    ap.add_argument("--skip-uncached", action="store_true", help="only the cached run (needs --cache-dir)")
    ap.add_argument("--set", dest="overrides", action="append", default=[])
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    cfg = load_config(args.config, args.overrides + ["evaluation.progress=false"])
    groups = (cfg.caves.count * cfg.tasks.count * len(cfg.tasks.families) * len(cfg.planning.planners)
              * len(cfg.robot.morphologies))
    if args.trials_total:
        cfg = load_config(args.config, args.overrides + ["evaluation.progress=false",
                                                         f"tasks.trials={max(1, int(args.trials_total) // groups)}"])
    cache = args.cache_dir or tempfile.mkdtemp(prefix="rbmc-bench-cache-")
    runs = {}
    for label in ("uncached", "cached"):
        if label == "uncached" and args.skip_uncached:
            continue
        t0 = time.perf_counter()
        res = evaluate_cell(cfg, cache_dir=cache)
        wall = time.perf_counter() - t0
        n = int(res.records["outcome"].size)
        t = res.timings
        trial_time = t["sampling"] + t["geometry"] + t["tensions"] + t["transfer"]
        runs[label] = {"wall_s": wall, "n_trials": n, "timings_s": t, "trials_per_s_end_to_end": n / wall,
                       "trials_per_s_kernels": n / max(trial_time, 1e-12),
                       "n_stances": len(res.stances), "dtype": res.dtype, "device": res.device}
        print(f"{label}: {n} trials in {wall:.1f} s ({n / wall:.0f} trials/s end to end; kernels "
              f"{n / max(trial_time, 1e-12):.0f} trials/s); stages: "
              + ", ".join(f"{k} {v:.2f}" for k, v in t.items()))
    if not args.cache_dir:
        shutil.rmtree(cache, ignore_errors=True)
    dev = jax.devices()[0]
    out = args.out or os.path.join(ROOT, "results", "bench",
                                   "mc.json" if dev.platform == "cpu" else f"mc-{dev.device_kind.replace(' ', '_')}.json")
    os.makedirs(os.path.dirname(out), exist_ok=True)
    with open(out, "w") as f:
        json.dump({"benchmark": "mc", "provenance": provenance(), "config": os.path.relpath(args.config, ROOT), "overrides": args.overrides,
                   "trials_per_group": cfg.tasks.trials, "groups": groups, "runs": runs,
                   "machine": {"platform": platform.platform(), "cpu_count": os.cpu_count(),
                               "load_avg": os.getloadavg()},
                   "device": dev.device_kind, "backend": jax.default_backend(), "versions": _versions(),
                   "note": "shared 2-core machine: other processes were running" if dev.platform == "cpu" else ""},
                  f, indent=1)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
