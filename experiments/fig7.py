"""The paper's Fig. 7 under three named model variants, its four statements checked per variant,
and (``--study sensitivity``) the effect of every model choice the paper leaves open.

Variants (one process; the stance cache is shared, so a stance that two variants plan alike is
planned once):
    paper         configs/paper/fig7.toml: site quality from the limit surface (eq. 8 and 11)
    unit-quality  the original code's q = 1 (planning.quality = "unit")
    cone-checked  the paper model with the boom cones checked at every sampled pose

    python experiments/fig7.py [--study main|sensitivity|both] [--config configs/paper/fig7.toml]
                               [--output runs/fig7] [--set k=v ...]

Writes results/paper/fig7.json and fig7.png (main) and results/paper/fig7-sensitivity.json
(sensitivity: 10 caves x 200 trials per setting, one setting changed at a time, same seeds).
Each run directory (runs/fig7/<variant>, runs/fig7/sensitivity/<setting>) is an ordinary
``rbmc run`` directory: a re-run keeps finished cells.
"""

from __future__ import annotations

import argparse
import os
import time

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

import rbmc  # noqa: E402
from rbmc.config import load_config  # noqa: E402
from rbmc.mc.programs import enable_compilation_cache  # noqa: E402
from rbmc.mc.run import cell_name, run  # noqa: E402
from rbmc.results import provenance, read_json, write_json  # noqa: E402
from rbmc.results.summary import wilson  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
OUT_DIR = os.path.join(ROOT, "results", "paper")

VARIANTS = {
    "paper": ([], "the paper's model: site quality q = 95 % limit-surface lower bound / t_max caps tensions "
                  "by t_max q in the stance planner (eq. 8) and the tension planner (eq. 11); cones unchecked"),
    "unit-quality": (["planning.quality=unit"], "the original code: q = 1 for every site (tensions capped by t_max)"),
    "cone-checked": (["evaluation.cone_check=true"], "the paper's model, and a trial also fails geometrically "
                                                      "when a boom leaves its 90-degree cone at a sampled pose"),
}

#: Sensitivity settings: one model choice changed at a time from the paper variant (10 caves x
#: 200 trials, same seeds). "randomised-tasks" changes the sampling protocol: 10 nominal tasks per
#: (cave, family), each with its own stances, x 20 realisations, instead of one nominal task x 200.
SENSITIVITY = {
    "baseline": [],
    "unit-quality": ["planning.quality=unit"],
    "cone-checked": ["evaluation.cone_check=true"],
    "strength-constant": ["evaluation.strength=constant"],
    "confidence-0.99": ["planning.confidence=0.99"],
    "no-noise": ["tasks.wrench_std=[0,0,0,0,0,0]", "tasks.position_std=0", "tasks.orientation_std_deg=0"],
    "torque-std-0.1": ["tasks.wrench_std=[1,1,1,0.1,0.1,0.1]"],
    "noise-x2": ["tasks.wrench_std=[2,2,2,0.6,0.6,0.6]", "tasks.position_std=0.1", "tasks.orientation_std_deg=4"],
    "object-mass-0": ["tasks.object_mass=0"],
    "object-mass-2": ["tasks.object_mass=2"],
    "orientation-heuristic": ["tasks.orientation_heuristic=true"],
    "randomised-tasks": ["tasks.count=10", "tasks.trials=20", "tasks.single_pose.position_range=2.0",
                         "tasks.pick_and_place.position_range=1.0"],
}
SENSITIVITY_SIZE = ["caves.count=10", "tasks.trials=200"]

PLANNERS, MORPHOLOGIES, FAMILIES = ("naive", "optimal"), ("cable", "boom"), ("single_pose", "pick_and_place")
OUTCOMES = ("success", "geometric_failure", "stochastic_failure")
ADEQUATE, HIGH, DROP = 0.75, 0.80, 0.10  # thresholds of claims (b) and (c), stated in CLAIMS
MIN_FEASIBLE = 100  # claim (d): geometrically feasible trials a group needs for its stochastic rate to count


# ----------------------------------------------------------------------------------------------
# running


def run_one(cfg, out: str, cache_dir: str, log=print) -> dict:
    """``rbmc run`` of the (single-cell) config into ``out`` with the shared stance cache (a
    finished cell is kept). Returns the cell summary plus what was measured about the run."""
    load0 = os.getloadavg()
    t0 = time.perf_counter()
    timings_path = os.path.join(out, "cells", cell_name(0), "timings.json")
    before = os.stat(timings_path).st_mtime_ns if os.path.exists(timings_path) else None
    top = run(cfg, out, progress=False, log=log, stance_cache=cache_dir)
    (summary,) = top["cells"]
    if summary.get("status") != "done":
        raise RuntimeError(f"{out}: cell failed: {summary.get('error')}")
    timings = read_json(timings_path)
    return {"summary": summary, "run_dir": os.path.relpath(os.path.abspath(out), ROOT),
            "reused_finished_cell": os.stat(timings_path).st_mtime_ns == before,
            "wall_s": round(time.perf_counter() - t0, 2), "load_average_start": [round(x, 2) for x in load0],
            "load_average_end": [round(x, 2) for x in os.getloadavg()], "dtype": timings["dtype"],
            "device": timings["device"], "cell_timings_s": {k: round(v, 2) for k, v in timings["timings_s"].items()}}


def groups_of(summary: dict) -> dict:
    """(planner, morphology, family) -> {n, success, geometric_failure, stochastic_failure,
    stochastic_given_geometric_ok}: counts, rates, 95 % Wilson intervals."""
    out = {}
    for g in summary["groups"]:
        key = (g["planner"], g["morphology"], g["family"])
        row = {"n": g["n_evaluated"], "n_trials": g["n_trials"]}
        for k in OUTCOMES:
            row[k] = {"count": g[k]["count"], "rate": g[k]["rate"], "ci95": g[k]["ci95"]}
        c = g["stochastic_given_geometric_ok"]
        row["stochastic_given_geometric_ok"] = {"count": c["count"], "n": c["n"], "rate": c["rate"], "ci95": c["ci95"],
                                                "predicted_rate": c["predicted_rate"]}
        out[key] = row
    return out


# ----------------------------------------------------------------------------------------------
# the paper's statements

CLAIMS = {
    "a_naive_failures_mostly_geometric": {
        "statement": "the main failure mode for the naive planner is geometric",
        "criterion": "pooled over the naive planner's four (morphology, family) groups, the geometric share of "
                     "failures k_geo / (k_geo + k_sto) has its 95 % Wilson interval above 0.5",
    },
    "b_naive_booms_adequate_simple_degrading_complex": {
        "statement": "passive torque resistance allows a naive stance with booms to perform adequately on simple "
                     "tasks, though as the task complexity increases, performance degrades significantly",
        "criterion": f"naive boom single-pose success: Wilson lower bound >= {ADEQUATE} and interval above naive "
                     f"cable single-pose success; naive boom pick-and-place success at least {DROP} below "
                     "single-pose, the two Wilson intervals disjoint",
    },
    "c_optimal_high_simple_and_complex": {
        "statement": "our optimal stance planner demonstrates high task performance across both simple and complex "
                     "tasks",
        "criterion": f"for every optimal (morphology, family) group, success Wilson lower bound >= {HIGH} and "
                     "interval above the naive planner's success in the same group",
    },
    "d_stochastic_always_present_mitigated_by_good_stances": {
        "statement": "stochastic failure is generally always present, but a good configuration can also mitigate "
                     "the chance of failure",
        "criterion": "stochastic failure is evaluated only on geometrically feasible trials (the paper's protocol), "
                     "so rates are among those: every group with at least " + str(MIN_FEASIBLE) + " feasible trials has at least "
                     "one stochastic failure (Wilson lower bound > 0), and in every (morphology, family) where both "
                     "planners have at least " + str(MIN_FEASIBLE) + " feasible trials (at least 2 such pairs) the optimal "
                     "stance's rate has its Wilson interval below the naive stance's",
    },
}


def _rate(k: int, n: int) -> dict:
    return {"count": k, "n": n, "rate": k / n if n else None, "ci95": list(wilson(k, n))}


def _above(a: dict, b: dict) -> bool:
    """a's interval lies entirely above b's."""
    return a["ci95"][0] > b["ci95"][1]


def claims(groups: dict) -> dict:
    """Each statement of the paper's Fig. 7 discussion: criterion, holds (bool), the numbers."""
    g = lambda p, m, f: groups[p, m, f]  # noqa: E731
    out = {}

    # (a)
    per, k_geo, k_fail = {}, 0, 0
    for m in MORPHOLOGIES:
        for f in FAMILIES:
            r = g("naive", m, f)
            kg, ks = r["geometric_failure"]["count"], r["stochastic_failure"]["count"]
            per[f"{m}/{f}"] = _rate(kg, kg + ks)
            k_geo, k_fail = k_geo + kg, k_fail + kg + ks
    pooled = _rate(k_geo, k_fail)
    out["a_naive_failures_mostly_geometric"] = {
        "holds": pooled["ci95"][0] > 0.5, "geometric_share_of_failures_pooled": pooled,
        "geometric_share_of_failures_per_group": per}

    # (b)
    simple, pnp, cable = (g("naive", "boom", "single_pose")["success"], g("naive", "boom", "pick_and_place")["success"],
                          g("naive", "cable", "single_pose")["success"])
    drop = simple["rate"] - pnp["rate"]
    parts = {"boom_simple_adequate": simple["ci95"][0] >= ADEQUATE, "boom_simple_above_cable": _above(simple, cable),
             "boom_degrades_on_pick_and_place": drop >= DROP and _above(simple, pnp)}
    out["b_naive_booms_adequate_simple_degrading_complex"] = {
        "holds": all(parts.values()), "parts": parts, "naive_boom_single_pose_success": simple,
        "naive_boom_pick_and_place_success": pnp, "naive_cable_single_pose_success": cable,
        "drop": round(drop, 4)}

    # (c)
    parts, nums = {}, {}
    for m in MORPHOLOGIES:
        for f in FAMILIES:
            opt, nai = g("optimal", m, f)["success"], g("naive", m, f)["success"]
            parts[f"{m}/{f}"] = opt["ci95"][0] >= HIGH and _above(opt, nai)
            nums[f"{m}/{f}"] = {"optimal_success": opt, "naive_success": nai}
    out["c_optimal_high_simple_and_complex"] = {"holds": all(parts.values()), "parts": parts, "success": nums}

    # (d)
    cond_of = lambda p, m, f: {k: g(p, m, f)["stochastic_given_geometric_ok"][k] for k in ("count", "n", "rate", "ci95")}  # noqa: E731
    present = {f"{p}/{m}/{f}": cond_of(p, m, f) for p in PLANNERS for m in MORPHOLOGIES for f in FAMILIES}
    judged = {k: v["count"] > 0 for k, v in present.items() if v["n"] >= MIN_FEASIBLE}
    mitigated, cond = {}, {}
    for m in MORPHOLOGIES:
        for f in FAMILIES:
            o, n = cond_of("optimal", m, f), cond_of("naive", m, f)
            cond[f"{m}/{f}"] = {"optimal": o, "naive": n}
            if min(o["n"], n["n"]) >= MIN_FEASIBLE:
                mitigated[f"{m}/{f}"] = _above(n, o)
    always = all(judged.values())
    out["d_stochastic_always_present_mitigated_by_good_stances"] = {
        "holds": always and len(mitigated) >= 2 and all(mitigated.values()),
        "parts": {"present_in_every_judged_group": always, "groups_judged": len(judged),
                  **{f"mitigated_{k}": v for k, v in mitigated.items()}},
        "stochastic_given_geometric_ok": cond,
        "stochastic_failure_of_all_trials": {f"{p}/{m}/{f}": groups[p, m, f]["stochastic_failure"] for p in PLANNERS
                                             for m in MORPHOLOGIES for f in FAMILIES}}
    return {k: {**CLAIMS[k], **v} for k, v in out.items()}


# ----------------------------------------------------------------------------------------------
# reporting


def group_rows(groups: dict) -> list[dict]:
    return [{"planner": p, "morphology": m, "family": f, **groups[p, m, f]} for p in PLANNERS for m in MORPHOLOGIES
            for f in FAMILIES if (p, m, f) in groups]


def pct(r: dict) -> str:
    return f"{100 * r['rate']:.1f} [{100 * r['ci95'][0]:.1f}, {100 * r['ci95'][1]:.1f}]"


def markdown(variants: dict) -> str:
    lines = []
    for name, v in variants.items():
        lines += [f"### {name}", "", "| planner | morphology | task | n | success % | geometric % | stochastic % |",
                  "|---|---|---|---|---|---|---|"]
        for r in v["groups"]:
            lines.append(f"| {r['planner']} | {r['morphology']} | {r['family'].replace('_', '-')} | {r['n']} | "
                         + " | ".join(pct(r[k]) for k in OUTCOMES) + " |")
        lines.append("")
    lines += ["| claim | " + " | ".join(variants) + " |", "|---|" + "---|" * len(variants)]
    for c in CLAIMS:
        lines.append(f"| {c} | " + " | ".join("holds" if v["claims"][c]["holds"] else "does not hold"
                                              for v in variants.values()) + " |")
    return "\n".join(lines)


def plot(variants: dict, path: str, title: str) -> None:
    """Stacked bars (success / geometric / stochastic) per (planner, morphology), one column per
    variant, one row per task family; whiskers: each segment's 95 % Wilson interval, drawn at the
    segment's top edge."""
    names = list(variants)
    fig, axes = plt.subplots(2, len(names), figsize=(4.6 * len(names), 7.4), sharey=True, squeeze=False)
    colors = {"success": "#4c9a5b", "geometric_failure": "#d1495b", "stochastic_failure": "#edae49"}
    offset = {"success": -0.22, "geometric_failure": 0.0, "stochastic_failure": 0.22}  # whiskers side by side
    for col, name in enumerate(names):
        rows = {(r["planner"], r["morphology"], r["family"]): r for r in variants[name]["groups"]}
        for row, fam in enumerate(FAMILIES):
            ax = axes[row][col]
            keys = [(p, m) for p in PLANNERS for m in MORPHOLOGIES]
            bottom = [0.0] * len(keys)
            for out, color in colors.items():
                vals = [100 * rows[p, m, fam][out]["rate"] for p, m in keys]
                ax.bar(range(len(keys)), vals, bottom=bottom, color=color, width=0.7,
                       label=out.replace("_", " ") if (row, col) == (0, 0) else None)
                for i, (p, m) in enumerate(keys):
                    lo, hi = (100 * x for x in rows[p, m, fam][out]["ci95"])
                    top = bottom[i] + vals[i]
                    ax.errorbar(i + offset[out], top, yerr=[[max(0.0, vals[i] - lo)], [max(0.0, hi - vals[i])]],
                                color="k", capsize=2.5, lw=0.8)
                    if vals[i] > 5:
                        ax.text(i, bottom[i] + vals[i] / 2, f"{vals[i]:.0f}", ha="center", va="center", fontsize=8)
                bottom = [b + v for b, v in zip(bottom, vals)]
            ax.set_xticks(range(len(keys)), [f"{p}\n{m}" for p, m in keys], fontsize=8)
            ax.set_ylim(0, 102)
            ax.set_title(f"{name}: {fam.replace('_', '-')}", fontsize=10)
            if col == 0:
                ax.set_ylabel("% of trials")
    fig.legend(loc="upper right", fontsize=8, ncol=3, frameon=False)
    fig.suptitle(title, fontsize=11, x=0.01, ha="left")
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    fig.savefig(path, dpi=120)
    plt.close(fig)


# ----------------------------------------------------------------------------------------------
# studies


def study(settings: dict, base_config: str, base_overrides: list[str], output: str, log) -> tuple[dict, dict]:
    """Run each named setting (a list of overrides on the base); returns (results, paper config)."""
    cache = os.path.join(output, "stance-cache")
    results, base = {}, None
    for name, extra in settings.items():
        cfg = load_config(base_config, base_overrides + list(extra))
        base = base or cfg
        log(f"[{name}] {' '.join(extra) or '(base)'}")
        r = run_one(cfg, os.path.join(output, name), cache, log=log)
        summary = r.pop("summary")
        groups = groups_of(summary)
        results[name] = {"overrides": list(extra), **r, "stances": summary["stances"], "groups": group_rows(groups),
                         "claims": claims(groups)}
        log(f"[{name}] {r['wall_s']} s ({'kept' if r['reused_finished_cell'] else 'evaluated'}); claims: "
            + ", ".join(f"{k[0]}={'Y' if v['holds'] else 'N'}" for k, v in results[name]["claims"].items()))
    return results, base


def report_only(results: str) -> None:
    """Re-derive the claims of stored results (the groups are the data) and redraw the figure."""
    for name, part in (("fig7.json", "variants"), ("fig7-sensitivity.json", "settings")):
        path = os.path.join(results, name)
        if not os.path.exists(path):
            continue
        doc = read_json(path)
        for v in doc[part].values():
            v["claims"] = claims({(r["planner"], r["morphology"], r["family"]): r for r in v["groups"]})
        doc["claims_criteria"] = CLAIMS
        write_json(path, doc)
        if part == "variants":
            plot(doc["variants"], os.path.join(results, "fig7.png"), _title(doc["resolved_config"]))
        print(markdown(doc[part]))


def _title(cfg: dict) -> str:
    return (f"Task performance, {cfg['caves']['count']} caves x {cfg['tasks']['trials']} sampled tasks "
            f"(rbmc {rbmc.__version__} reproduction of Fig. 7; whiskers: 95 % Wilson intervals)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--study", choices=["main", "sensitivity", "both"], default="main")
    ap.add_argument("--config", default=os.path.join(ROOT, "configs", "paper", "fig7.toml"))
    ap.add_argument("--output", default=os.path.join(ROOT, "runs", "fig7"))
    ap.add_argument("--set", dest="overrides", action="append", default=[])
    ap.add_argument("--results", default=OUT_DIR, help="folder of fig7.json / fig7.png / fig7-sensitivity.json")
    ap.add_argument("--report-only", action="store_true",
                    help="recompute the claims and redraw fig7.png from the stored JSONs (no trials)")
    args = ap.parse_args()
    if args.report_only:
        report_only(args.results)
        return
    enable_compilation_cache()
    log = lambda msg: print(msg, flush=True)  # noqa: E731
    os.makedirs(args.results, exist_ok=True)
    t0 = time.perf_counter()
    if args.study in ("main", "both"):
        variants, cfg = study({k: v[0] for k, v in VARIANTS.items()}, args.config, args.overrides, args.output, log)
        for k, v in variants.items():
            v["description"] = VARIANTS[k][1]
        doc = {"figure": "Fig. 7", "headline_variant": "paper", "provenance": provenance(),
               "wall_s": round(time.perf_counter() - t0, 1), "config": os.path.relpath(args.config, ROOT),
               "overrides": args.overrides, "resolved_config": cfg.model_dump(mode="json"),
               "claims_criteria": CLAIMS, "variants": variants}
        write_json(os.path.join(args.results, "fig7.json"), doc)
        plot(variants, os.path.join(args.results, "fig7.png"), _title(doc["resolved_config"]))
        log(markdown(variants))
    if args.study in ("sensitivity", "both"):
        t1 = time.perf_counter()
        results, cfg = study(SENSITIVITY, args.config, args.overrides + SENSITIVITY_SIZE,
                             os.path.join(args.output, "sensitivity"), log)
        doc = {"what": "Fig. 7 under the paper model, one model choice changed at a time (same seeds)",
               "provenance": provenance(), "wall_s": round(time.perf_counter() - t1, 1),
               "config": os.path.relpath(args.config, ROOT), "overrides": args.overrides + SENSITIVITY_SIZE,
               "resolved_baseline_config": cfg.model_dump(mode="json"), "claims_criteria": CLAIMS, "settings": results}
        write_json(os.path.join(args.results, "fig7-sensitivity.json"), doc)
        log(markdown({k: v for k, v in results.items()}))


if __name__ == "__main__":
    main()
