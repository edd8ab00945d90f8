"""Robust vs optimal stances on Fig. 7's caves (issue 19's acceptance benchmark).

For each model variant of experiments/fig7.py (paper, unit-quality, cone-checked), and
"cone-margin" (cone-checked, with the stance optimisation's cone margin from the task's pose
uncertainty, planning.pose_confidence = 0.99, for the optimal planner and the robust planner's
candidates alike), "cone-margin-20" (as cone-margin, with a fixed 20-degree cone margin
beside it) and "cone-margin-ladder" (as cone-margin; the robust planner also draws candidates
planned with the 20-degree margin and prefers, among the near-best, the most cone slack), one ``rbmc run``
of configs/paper/fig7.toml with ``planning.planners = ["optimal", "robust"]``: the robust planner
(rbmc.mc.robust) picks among the top-K optimal stances by successive halving on its own selection
trials, and the evaluator scores both planners' stances on the cell's evaluation trials, a stream
disjoint from the selection trials (held out: no selection trial equals an evaluation trial,
tests/mc/test_robust.py). Reported per (variant, morphology, family): each planner's success with
its 95 % Wilson interval and geometric failure, robust minus optimal, whether the intervals are
disjoint; per robust stance: the candidates, selection trials, estimate and CI, metric-vs-success
Spearman, and the planning time (top-K search and selection, each stance in one planning worker);
the cost summary (median / max seconds per robust stance) with the machine it ran on.

    python experiments/robust.py [--config configs/paper/fig7.toml] [--output runs/robust]
                                 [--variants paper unit-quality cone-checked] [--set k=v ...]
                                 [--results results/paper/robust.json]
    python experiments/robust.py --merge PART.json ... [--results results/paper/robust.json]
    python experiments/robust.py --figure [--results results/paper/robust.json]

The figure (results/paper/robust.png, beside the JSON; drawn from the JSON alone, also after a run
or a merge): per variant, each cell's held-out success of both planners with its 95 % interval,
and where in the metric's order the chosen stance stood among its candidates.

The JSON is rewritten after every variant (a run cut short keeps the finished ones). ``--merge``
joins the variants of several such files (e.g. variants run in separate device calls) into one,
keeping each part's provenance and machine.

Each run directory (runs/robust/<variant>) is an ordinary ``rbmc run`` directory (a re-run keeps
finished cells) and the stance cache (runs/robust/stance-cache) is shared by the variants.
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, HERE)

from fig7 import VARIANTS as FIG7_VARIANTS, groups_of, run_one  # noqa: E402

from rbmc.config import load_config  # noqa: E402
from rbmc.mc.programs import enable_compilation_cache  # noqa: E402
from rbmc.results import provenance, read_json, write_json  # noqa: E402

PLANNERS = ["optimal", "robust"]
VARIANTS = {**FIG7_VARIANTS, "cone-margin": (
    ["evaluation.cone_check=true", "planning.pose_confidence=0.99"],
    "cone-checked, and both planners keep every boom inside its cone at all of a trial's sampled poses with "
    "probability >= 0.99 (planning.pose_confidence: a per-pair cone margin from the task's pose uncertainty)"),
    "cone-margin-20": (
        ["evaluation.cone_check=true", "planning.pose_confidence=0.99", "planning.cone_margin=0.35"],
        "as cone-margin, and every boom at least 0.35 rad (20 degrees) inside its cone at the nominal pose "
        "(planning.cone_margin: the margin that makes the cone-checked Fig. 6 workspace at least the naive stance's, "
        "README Fig. 6 section)"),
    "cone-margin-ladder": (
        ["evaluation.cone_check=true", "planning.pose_confidence=0.99", "planning.robust_cone_margins=[0.35]",
         "planning.robust_prefer='cone_slack'"],
        "as cone-margin, and the robust planner also takes the top-K stances planned with the 0.35 rad "
        "(20-degree) cone margin (planning.robust_cone_margins) and, among the candidates certified within "
        "robust_tolerance of the best, returns the one furthest inside its cones (planning.robust_prefer = "
        "'cone_slack'); the optimal planner is cone-margin's")}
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
            go, gr = o["geometric_failure"], r["geometric_failure"]
            rows.append({"morphology": m, "family": f,
                         "optimal": {"count": so["count"], "n": o["n_trials"], "rate": so["rate"], "ci95": so["ci95"],
                                     "geometric_failure": {"count": go["count"], "rate": go["rate"], "ci95": go["ci95"]}},
                         "robust": {"count": sr["count"], "n": r["n_trials"], "rate": sr["rate"], "ci95": sr["ci95"],
                                    "geometric_failure": {"count": gr["count"], "rate": gr["rate"], "ci95": gr["ci95"]}},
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
            metrics = [-math.inf if m is None else m for m in d.get("metrics", [])]
            rank = (sum(m > metrics[d["chosen"]] for m in metrics)
                    if d.get("chosen") is not None and d["chosen"] < len(metrics) else None)
            pool = d.get("pool_of_candidate")
            out.append({"cave": s["cave"], "family": s["family"], "task": s["task"], "status": s["status"],
                        "assignment": s["assignment"], "candidates": len(d.get("metrics", [])),
                        "chosen": d.get("chosen"), "metric_rank": rank,
                        "pool": pool[d["chosen"]] if pool and d.get("chosen") is not None else None,
                        "cone_slack": d["cone_slack"][d["chosen"]] if d.get("cone_slack") and d.get("chosen") is not None
                        else None, "estimate": d.get("estimate"), "ci": d.get("ci"),
                        "trials": d.get("trials"), "trials_chosen": d.get("trials_chosen"),
                        "resolved": d.get("resolved"), "spearman": d.get("spearman"),
                        "candidates_time_s": d.get("candidates_time_s"), "selection_time_s": d.get("selection_time_s"),
                        "cached": "selection_time_s" in d and s.get("cached", False)})
    return out


def cost(stances: list[dict]) -> dict:
    """Seconds per robust stance planned in this run (not served from the cache): top-K search,
    selection and their sum, median and max; trials spent."""
    fresh = [s for s in stances if not s["cached"] and s["candidates_time_s"] is not None]
    out = {"stances": len(fresh)}
    for name, f in (("candidates_s", lambda s: s["candidates_time_s"]), ("selection_s", lambda s: s["selection_time_s"]),
                    ("total_s", lambda s: s["candidates_time_s"] + s["selection_time_s"]),
                    ("trials", lambda s: s["trials"])):
        v = sorted(f(s) for s in fresh)
        out[name] = {"median": v[len(v) // 2] if v else None, "max": v[-1] if v else None}
    return out


def machine() -> dict:
    import jax

    d = jax.devices()[0]
    return {"platform": platform.platform(), "cpus": os.cpu_count(), "device": f"{d.platform}:{d.device_kind}",
            "load_average": [round(x, 2) for x in os.getloadavg()]}


def merge(paths: list[str]) -> dict:
    """One document of the variants of several robust.json parts (later parts win a variant)."""
    parts = [read_json(p) for p in paths]
    variants = {}
    for doc in parts:
        for name, v in doc["variants"].items():
            # a part that is itself a merge keeps each variant's own provenance and machine
            variants[name] = {"provenance": doc["provenance"], "machine": doc.get("machine"), **v}
    return {**{k: v for k, v in parts[-1].items() if k != "variants"}, "merged_from": [
        {"path": os.path.basename(p), "provenance": d["provenance"], "machine": d.get("machine"),
         "variants": list(d["variants"])} for p, d in zip(paths, parts)], "variants": variants}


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


def figure(doc: dict, path: str) -> None:
    """results/paper/robust.png from a robust.json document (module docstring)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    names = list(doc["variants"])
    fig, axes = plt.subplots(2, len(names), figsize=(4.6 * len(names), 7.2), squeeze=False)
    short = {"single_pose": "hold", "pick_and_place": "pick-place"}
    for j, name in enumerate(names):
        v = doc["variants"][name]
        ax = axes[0, j]
        rows = v["comparison"]
        x = np.arange(len(rows))
        for k, (planner, colour) in enumerate((("optimal", "tab:blue"), ("robust", "tab:orange"))):
            rate = np.array([100 * r[planner]["rate"] for r in rows])
            ci = np.array([[100 * r[planner]["ci95"][0], 100 * r[planner]["ci95"][1]] for r in rows])
            ax.bar(x + (k - 0.5) * 0.38, rate, 0.38, color=colour, label=planner,
                   yerr=[rate - ci[:, 0], ci[:, 1] - rate], capsize=3)
        ax.set_xticks(x, [f"{r['morphology']}\n{short[r['family']]}" for r in rows])
        low = min(min(r["optimal"]["rate"], r["robust"]["rate"]) for r in rows)
        ax.set_ylim(max(0.0, 100 * low - 10), 100.5)
        ax.set_title(f"{name}: held-out success %")
        ax.legend(loc="lower left", fontsize=8)
        ax = axes[1, j]
        chosen = [s.get("metric_rank", s["chosen"]) for s in v["robust_stances"] if s.get("chosen") is not None]
        k = max((s["candidates"] for s in v["robust_stances"]), default=1)
        ax.hist(chosen, bins=np.arange(0, k + 2) - 0.5, color="tab:orange")
        ax.set_xlabel(f"chosen stance's rank by the metric (0 = optimum, of {k})")
        ax.yaxis.get_major_locator().set_params(integer=True)
        ax.set_ylabel("robust stances")
        ax.set_title(f"{name}: {sum(c == 0 for c in chosen)} of {len(chosen)} chose the optimum")
    made = {}  # commit -> the variants it made (merged documents keep each part's provenance)
    for name in names:
        prov = doc["variants"][name].get("provenance") or doc.get("provenance", {})
        made.setdefault(f"rbmc {prov.get('rbmc')} at {str(prov.get('commit'))[:7]}", []).append(name)
    where = "; ".join(f"{k} ({', '.join(v)})" if len(made) > 1 else k for k, v in made.items())
    fig.suptitle(f"Robust vs optimal stances on Fig. 7's caves, evaluation trials held out from selection ({where})")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _figure_path(results: str) -> str:
    return os.path.splitext(results)[0] + ".png"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default=os.path.join(ROOT, "configs", "paper", "fig7.toml"))
    ap.add_argument("--output", default=os.path.join(ROOT, "runs", "robust"))
    ap.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=list(VARIANTS))
    ap.add_argument("--set", dest="overrides", action="append", default=[])
    ap.add_argument("--results", default=os.path.join(ROOT, "results", "paper", "robust.json"))
    ap.add_argument("--merge", nargs="+", default=None, metavar="PART", help="join these robust.json parts")
    ap.add_argument("--figure", action="store_true", help="only draw the figure from --results")
    args = ap.parse_args()
    if args.figure:
        figure(read_json(args.results), _figure_path(args.results))
        print(f"wrote {_figure_path(args.results)}")
        return
    if args.merge:
        doc = merge(args.merge)
        write_json(args.results, doc)
        figure(doc, _figure_path(args.results))
        print(markdown(doc["variants"]))
        return
    enable_compilation_cache()
    log = lambda msg: print(msg, flush=True)  # noqa: E731
    cache_dir = os.path.join(args.output, "stance-cache")
    t0 = time.perf_counter()
    variants, cfg = {}, None
    os.makedirs(os.path.dirname(os.path.abspath(args.results)), exist_ok=True)
    for name in args.variants:
        over = ["planning.planners=['optimal', 'robust']"] + VARIANTS[name][0] + args.overrides
        cfg = load_config(args.config, over)
        out = os.path.join(args.output, name)
        log(f"{name}: {cfg.caves.count} caves x {cfg.tasks.trials} trials, top_k {cfg.planning.top_k}")
        got = run_one(cfg, out, cache_dir, log=log)
        chosen = selections(out)
        variants[name] = {"description": VARIANTS[name][1], "overrides": over, "comparison": compare(groups_of(got["summary"])),
                          "cost": cost(chosen), "robust_stances": chosen,
                          "run": {k: v for k, v in got.items() if k != "summary"}}
        doc = {"what": "robust vs optimal stance success on Fig. 7's caves, evaluation trials held out from selection",
               "provenance": provenance(), "machine": machine(), "wall_s": round(time.perf_counter() - t0, 1),
               "config": os.path.relpath(args.config, ROOT), "overrides": args.overrides,
               "resolved_config": cfg.model_dump(mode="json"), "variants": variants}
        write_json(args.results, doc)
        log(f"{name}: done, cost {variants[name]['cost']}")
    figure(doc, _figure_path(args.results))
    log(markdown(variants))


if __name__ == "__main__":
    main()
