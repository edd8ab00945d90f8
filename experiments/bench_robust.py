"""Benchmark: the cost of one robust stance (issue 19's target: < 5 s on one H100, < 60 s on 2
CPU cores, for 20 sites and K = 64), in this process, on JAX's default device.

For the first --caves caves of configs/paper/fig7.toml (20 sites, both families, cables and booms
scored together as the robust planner does), every robust stance is planned --repeat times:

- ``candidates_s``: the top-K optimal search (``plan_stance(..., top_k=K)``), uncached;
- ``selection_s``: successive halving over the candidates on their selection trials (the
  evaluator's stage programs, compiled once per process: the first stance's selection pays the
  compile, reported apart as ``first_selection_s``; later stances reuse the programs, as a sweep's
  planning does);
- ``total_s`` = the whole ``plan_robust`` call (candidates and selection, nothing cached).

Writes median / max of each, the trials spent, the device, the load average before and after,
the persistent compilation cache's hits and misses (the first selection is cold only with an
empty cache: run with RBMC_JAX_CACHE=<a new folder>), rbmc version and commit to
results/bench/robust-<platform>.json (or --out).

    python experiments/bench_robust.py [--caves 3] [--repeat 1] [--set planning.top_k=64 ...]
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import tempfile
import time

import jax

from rbmc.config import load_config
from rbmc.mc.programs import PROGRAMS, enable_compilation_cache, persistent_cache_counts
from rbmc.mc.robust import plan_robust
from rbmc.results import provenance, write_json
from rbmc.scenario import build_caves, build_robot, build_tasks

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _stats(values: list[float]) -> dict:
    return {"median": statistics.median(values), "max": max(values), "min": min(values), "n": len(values)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--config", default=os.path.join(ROOT, "configs/paper/fig7.toml"))
    ap.add_argument("--caves", type=int, default=3, help="first N caves of the config (each: both families)")
    ap.add_argument("--repeat", type=int, default=1, help="plans per stance (each uncached)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--note", default="", help="the machine's load or other context, stored in the JSON")
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    enable_compilation_cache()
    cfg = load_config(args.config, overrides=["planning.planners=[\"optimal\", \"robust\"]", *args.set])
    robot = build_robot(cfg, "cable")
    caves = build_caves(cfg)[: args.caves]
    load_before = list(os.getloadavg())
    rows = []
    t_all = time.perf_counter()
    for ci, cave in enumerate(caves):
        for family in cfg.tasks.families:
            for ti, task in enumerate(build_tasks(cfg, robot, family, ci)):
                for rep in range(args.repeat):
                    with tempfile.TemporaryDirectory() as cache:  # nothing cached: the whole cost
                        t0 = time.perf_counter()
                        plan = plan_robust(cfg, robot, cave, task, ci, family, ti, cache)
                        wall = time.perf_counter() - t0
                    d = plan.details
                    rows.append({"cave": ci, "family": family, "task": ti, "repeat": rep, "total_s": wall,
                                 "candidates_s": d.get("candidates_time_s"), "selection_s": d.get("selection_time_s"),
                                 "candidates": len(d.get("metrics", [])), "trials": d.get("trials"),
                                 "resolved": d.get("resolved"), "estimate": d.get("estimate"),
                                 "chosen": d.get("chosen"), "status": plan.status})
                    print(f"cave {ci} {family} rep {rep}: total {wall:.2f} s (candidates {rows[-1]['candidates_s']:.2f}"
                          f", selection {rows[-1]['selection_s']:.2f}), {rows[-1]['candidates']} candidates, "
                          f"{rows[-1]['trials']} trials", flush=True)
    sel = [r for r in rows if r["selection_s"] is not None]
    device = jax.devices()[0]
    out = {
        "what": "cost of one robust stance (top-K search + successive-halving selection), in one process",
        "provenance": provenance(), "config": os.path.relpath(args.config, ROOT), "overrides": args.set,
        "top_k": cfg.planning.top_k, "sites": cfg.caves.sites, "morphologies": list(cfg.robot.morphologies),
        "device": {"platform": device.platform, "kind": getattr(device, "device_kind", str(device))},
        "machine": {"node": platform.node(), "cpus": os.cpu_count(), "load_avg_1_5_15_before": load_before,
                    "load_avg_1_5_15_after": list(os.getloadavg()), "note": args.note},
        "wall_s": time.perf_counter() - t_all, "programs_compiled": len(PROGRAMS),
        "compilation_cache": {"folder": jax.config.jax_compilation_cache_dir, **persistent_cache_counts()},
        "first_selection_s": sel[0]["selection_s"] if sel else None,
        "selection_s_after_first": _stats([r["selection_s"] for r in sel[1:]]) if len(sel) > 1 else None,
        "candidates_s": _stats([r["candidates_s"] for r in sel]) if sel else None,
        "total_s_after_first": _stats([r["total_s"] for r in rows[1:]]) if len(rows) > 1 else None,
        "total_s": _stats([r["total_s"] for r in rows]),
        "trials": _stats([r["trials"] for r in sel]) if sel else None,
        "rows": rows,
    }
    path = args.out or os.path.join(ROOT, "results/bench", f"robust-{device.platform}.json")
    write_json(path, out)
    print(f"wrote {path}: first selection {out['first_selection_s']}, after first "
          f"{out['selection_s_after_first']}, candidates {out['candidates_s']}")


if __name__ == "__main__":
    main()
