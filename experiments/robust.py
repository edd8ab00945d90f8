"""Robust vs optimal stances on Fig. 7's caves (issue 19's acceptance benchmark).

For each model variant of experiments/fig7.py (paper, unit-quality, cone-checked) one ``rbmc run``
of configs/paper/fig7.toml with ``planning.planners = ["optimal", "robust"]``: the robust planner
(rbmc.mc.robust) picks among the top-K optimal stances by successive halving on its own selection
trials, and the evaluator scores both planners' stances on the cell's evaluation trials, a stream
disjoint from the selection trials (held out: no selection trial equals an evaluation trial,
tests/mc/test_robust.py). Reported per (variant, morphology, family): each planner's success with
its 95 % Wilson interval, robust minus optimal, whether the intervals are disjoint; per robust
stance: the candidates, selection trials, estimate and CI, metric-vs-success Spearman, and the
planning time.

    python experiments/robust.py [--config configs/paper/fig7.toml] [--output runs/robust]
                                 [--variants paper unit-quality cone-checked] [--set k=v ...]
                                 [--results results/paper/robust.json]

Each run directory (runs/robust/<variant>) is an ordinary ``rbmc run`` directory (a re-run keeps
finished cells) and the stance cache (runs/robust/stance-cache) is shared by the variants.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, HERE)

from fig7 import VARIANTS, groups_of, run_one  # noqa: E402

from rbmc.config import load_config  # noqa: E402
from rbmc.mc.programs import enable_compilation_cache  # noqa: E402
from rbmc.results import provenance, read_json, write_json  # noqa: E402

PLANNERS = ["optimal", "robust"]
MORPHOLOGIES, FAMILIES = ("cable", "boom"), ("single_pose", "pick_and_place")


def compare(groups: dict) -> list[dict]:
    """One row per (morphology, family): optimal and robust success (count, n, rate, ci95),
    robust - optimal, and whether robust's interval lies above optimal's."""
    rows = []
    for m in MORPHOLOGIES:
        for f in FAMILIES:
            o, r = groups.get(("optimal", m, f)), groups.get(("robust", m, f))
            if o is None or r is None:
                continue
            so, sr = o["success"], r["success"]
            rows.append({"morphology": m, "family": f,
                         "optimal": {"count": so["count"], "n": o["n_trials"], "rate": so["rate"], "ci95": so["ci95"]},
                         "robust": {"count": sr["count"], "n": r["n_trials"], "rate": sr["rate"], "ci95": sr["ci95"]},
                         "difference": None if so["rate"] is None or sr["rate"] is None else sr["rate"] - so["rate"],
                         "robust_above": bool(sr["ci95"][0] > so["ci95"][1])})
    return rows


def selections(run_dir: str) -> list[dict]:
    """The robust stances of a run (cells/*/stances.json): what the selection did."""
    out = []
    for cell in sorted(os.listdir(os.path.join(run_dir, "cells"))):
        for s in read_json(os.path.join(run_dir, "cells", cell, "stances.json")):
            if s["planner"] != "robust":
                continue
            d = s.get("details") or {}
            out.append({"cave": s["cave"], "family": s["family"], "task": s["task"], "status": s["status"],
                        "assignment": s["assignment"], "candidates": len(d.get("metrics", [])),
                        "chosen": d.get("chosen"), "estimate": d.get("estimate"), "ci": d.get("ci"),
                        "trials": d.get("trials"), "trials_chosen": d.get("trials_chosen"),
                        "resolved": d.get("resolved"), "spearman": d.get("spearman"),
                        "candidates_time_s": d.get("candidates_time_s"), "selection_time_s": d.get("selection_time_s"),
                        "cached": "selection_time_s" in d and s.get("cached", False)})
    return out


def markdown(variants: dict) -> str:
    lines = ["| variant | morphology | family | optimal success (95 % CI) | robust success (95 % CI) | robust above |",
             "|---|---|---|---|---|---|"]
    for name, v in variants.items():
        for r in v["comparison"]:
            o, b = r["optimal"], r["robust"]
            lines.append(f"| {name} | {r['morphology']} | {r['family']} | {o['rate']:.3f} [{o['ci95'][0]:.3f}, "
                         f"{o['ci95'][1]:.3f}] | {b['rate']:.3f} [{b['ci95'][0]:.3f}, {b['ci95'][1]:.3f}] | "
                         f"{'yes' if r['robust_above'] else 'no'} |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default=os.path.join(ROOT, "configs", "paper", "fig7.toml"))
    ap.add_argument("--output", default=os.path.join(ROOT, "runs", "robust"))
    ap.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    ap.add_argument("--set", dest="overrides", action="append", default=[])
    ap.add_argument("--results", default=os.path.join(ROOT, "results", "paper", "robust.json"))
    args = ap.parse_args()
    enable_compilation_cache()
    log = lambda msg: print(msg, flush=True)  # noqa: E731
    cache_dir = os.path.join(args.output, "stance-cache")
    t0 = time.perf_counter()
    variants, cfg = {}, None
    for name in args.variants:
        over = ["planning.planners=['optimal', 'robust']"] + VARIANTS[name][0] + args.overrides
        cfg = load_config(args.config, over)
        out = os.path.join(args.output, name)
        log(f"{name}: {cfg.caves.count} caves x {cfg.tasks.trials} trials, top_k {cfg.planning.top_k}")
        got = run_one(cfg, out, cache_dir, log=log)
        variants[name] = {"description": VARIANTS[name][1], "overrides": over, "comparison": compare(groups_of(got["summary"])),
                          "robust_stances": selections(out), "run": {k: v for k, v in got.items() if k != "summary"}}
    doc = {"what": "robust vs optimal stance success on Fig. 7's caves, evaluation trials held out from selection",
           "provenance": provenance(), "wall_s": round(time.perf_counter() - t0, 1),
           "config": os.path.relpath(args.config, ROOT), "overrides": args.overrides,
           "resolved_config": cfg.model_dump(mode="json") if cfg else None, "variants": variants}
    os.makedirs(os.path.dirname(os.path.abspath(args.results)), exist_ok=True)
    write_json(args.results, doc)
    log(markdown(variants))


if __name__ == "__main__":
    main()
