"""Benchmark: a 100-cell sweep of 10,000 trials a cell (configs/bench/grid.toml), end to end.

10 position-noise levels x 10 strength limits t_max; stances read from a prepared stance cache
(``--stances DIR``, planned first when empty). Each run is ``rbmc.mc.run.run`` in its own process:
    cold    an empty JAX compilation cache
    warm    a second process with the cache the cold run filled
    before  with ``--before TREE``: that earlier revision's run() on the first ``--before-cells``
            cells (one t_max; the old code compiles per cell, so the whole grid would take long),
            cold, reported per cell, never extrapolated
wall_s is the run() call (run directory, planning from the cache, evaluation, files); process_s adds
interpreter start and imports. Writes results/bench/grid[-<device>].json.

    python experiments/bench_grid.py [--stances DIR] [--before TREE] [--set k=v ...] [--out PATH]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CONFIG = os.path.join(ROOT, "configs", "bench", "grid.toml")

CHILD = r"""
import json, os, sys, time
t0 = time.perf_counter()
import jax
from rbmc.config import load_config
from rbmc.mc.run import run
cfg = load_config(sys.argv[1], json.loads(sys.argv[3]))
out = sys.argv[2]
t_imports = time.perf_counter() - t0
from rbmc.mc.programs import enable_compilation_cache
enable_compilation_cache()  # the entry point's choice (the library leaves it alone)
t = time.perf_counter()
top = run(cfg, out, progress=False, log=lambda m: None)
wall = time.perf_counter() - t
try:
    from rbmc.mc.programs import persistent_cache_counts
    cache = persistent_cache_counts()
except ImportError:
    cache = None
rows = []
for c in sorted(os.listdir(os.path.join(out, "cells"))):
    with open(os.path.join(out, "cells", c, "timings.json")) as f:
        rows.append(json.load(f))
print("RESULT " + json.dumps({"wall_s": wall, "imports_s": t_imports, "complete": top["complete"],
                              "cells": len(rows), "persistent_cache": cache, "cell_timings": rows,
                              "device": rows[0]["device"] if rows else None}), flush=True)
"""


def _spawn(config, out, overrides, env, label, pythonpath=None) -> dict:
    env = {**env, **({"PYTHONPATH": pythonpath} if pythonpath else {})}
    t = time.perf_counter()
    p = subprocess.run([sys.executable, "-c", CHILD, config, out, json.dumps(overrides)], cwd=pythonpath or ROOT,
                       env=env, capture_output=True, text=True)
    if p.returncode != 0:
        raise RuntimeError(f"{label}: exit {p.returncode}\n{p.stderr[-3000:]}")
    row = json.loads([x for x in p.stdout.splitlines() if x.startswith("RESULT ")][-1][len("RESULT "):])
    row["process_s"] = time.perf_counter() - t
    cells = row.pop("cell_timings")
    batches = {}
    for c in cells:
        batches.setdefault(tuple((c.get("batch") or {}).get("cells", [c["cell"]])), c)
    tot = lambda k, rs: float(sum(r["timings_s"].get(k, 0.0) for r in rs))  # noqa: E731
    b = list(batches.values())
    row.update(batches=len(b), compile_s=tot("compile", b), planning_s=tot("planning", cells),
               kernels_s=sum(tot(k, b) for k in ("sampling", "geometry", "tensions", "transfer", "refine")),
               n_trials=int(sum(c.get("batch", {}).get("n_trials", 0) for c in b)) or None,
               programs=sorted({(p["program"], p["source"]) for c in cells for p in c.get("programs", [])}))
    row["per_cell_wall_s"] = row["wall_s"] / max(row["cells"], 1)
    print(f"{label}: {row['cells']} cells in {row['wall_s']:.1f} s ({row['batches']} batches; compile "
          f"{row['compile_s']:.1f} s, kernels {row['kernels_s']:.1f} s), process {row['process_s']:.1f} s, "
          f"persistent cache {row['persistent_cache']}", flush=True)
    return row


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default=CONFIG)
    ap.add_argument("--stances", default=None, help="prepared stance cache (copied into each run directory)")
    ap.add_argument("--before", default=None, help="source tree of an earlier rbmc revision")
    ap.add_argument("--before-cells", type=int, default=10)
    ap.add_argument("--set", dest="overrides", action="append", default=[])
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    work = tempfile.mkdtemp(prefix="rbmc-bench-grid-")
    stances = os.path.abspath(args.stances) if args.stances else os.path.join(work, "stances")
    load_before = os.getloadavg()
    env = {**os.environ, "RBMC_JAX_CACHE": os.path.join(work, "jit")}
    over = args.overrides + ["evaluation.progress=false"]
    runs = {}
    if not os.path.isdir(stances) or not os.listdir(stances):
        runs["planning"] = _spawn(args.config, os.path.join(work, "plan"), over, {**env, "RBMC_JAX_CACHE": os.path.join(work, "jit-plan")},
                                  "planning run (fills the stance cache)")
        shutil.copytree(os.path.join(work, "plan", "stance-cache"), stances, dirs_exist_ok=True)
    for label in ("cold", "warm"):
        out = os.path.join(work, label)
        shutil.copytree(stances, os.path.join(out, "stance-cache"))
        runs[label] = _spawn(args.config, out, over, env, label)
    if args.before:
        from rbmc.config import load_config

        cfg = load_config(args.config, over)
        first = {k: list(v)[:1] for k, v in list(cfg.sweep.items())[1:]}  # every axis but the first at its first value
        sub = over + [f"sweep.{k}={json.dumps(v)}" for k, v in first.items()]
        out = os.path.join(work, "before")
        shutil.copytree(stances, os.path.join(out, "stance-cache"))
        runs["before_cold"] = _spawn(args.config, out, sub, {**env, "RBMC_JAX_CACHE": os.path.join(work, "jit-before")},
                                     "before (cold)", pythonpath=os.path.abspath(args.before))
        runs["before_cold"]["sweep_subset"] = first
    import jax

    from rbmc.results import provenance

    dev = jax.devices()[0]
    out = args.out or os.path.join(ROOT, "results", "bench",
                                   "grid.json" if dev.platform == "cpu" else f"grid-{dev.device_kind.replace(' ', '_')}.json")
    for r in runs.values():
        r["programs"] = [list(p) for p in r["programs"]]
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    with open(out, "w") as f:
        json.dump({"benchmark": "grid sweep end to end", "config": os.path.relpath(args.config, ROOT),
                   "overrides": args.overrides, "runs": runs, "provenance": provenance(),
                   "before_tree": args.before and os.path.basename(os.path.abspath(args.before)),
                   "machine": {"platform": platform.platform(), "cpu_count": os.cpu_count(),
                               "load_avg_before": load_before, "load_avg_after": os.getloadavg()},
                   "device": dev.device_kind, "backend": jax.default_backend()}, f, indent=1)
    shutil.rmtree(work, ignore_errors=True)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
