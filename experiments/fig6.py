"""Paper Fig. 6: manipulation workspace of naive vs optimal stances, cable vs boom robots.

Runs the study of configs/paper/fig6.toml (rbmc.workspace.study) and writes
results/paper/fig6.json (plans, per-cave volumes, means and ratios) and results/paper/fig6.png
(cave 0: 3-D scatter of each workspace, "paper" filters; bars of the mean volumes per variant).

    python experiments/fig6.py [--config configs/paper/fig6.toml] [--out results/paper]

With --robust (issue 19's acceptance: "robust + cone margin ... its cone-checked Fig. 6 workspace
is at least the naive stance's"), instead: the cone-checked variant (--variant, default "cones")
of the naive and optimal stances (the config as is), and of the optimal and robust stances with a
cone margin (planning.pose_confidence = --pose-confidence: each (boom, site) pair's margin from
the task's pose uncertainty, rbmc.plan.stance.margins.pose_margins; the largest of them,
``pose_cone_margin``, is reported) and robust selection with cones checked at the sampled poses
(evaluation.cone_check = true), per cave and morphology; JSON to --results (no figure):

    python experiments/fig6.py --robust [--caves N] [--top-k K] [--max-trials T] \
        [--results results/paper/fig6-robust.json] [--set planning.cone_margin=0.35 ...]

``--set`` adds overrides to the margin study only (e.g. a fixed cone margin, rad, beside the
pose-confidence one: each pair keeps the larger).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import jax

jax.config.update("jax_enable_x64", True)  # the boom margin's barrier path wants float64

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from rbmc.results.provenance import provenance  # noqa: E402
from rbmc.workspace.study import format_table, load_study, run_study, study_task  # noqa: E402


def plot(result, cfg, path):
    fig = plt.figure(figsize=(15, 9))
    ws = cfg.workspace
    PLANNERS, MORPHOLOGIES = cfg.planning.planners, cfg.robot.morphologies  # noqa: N806
    first_seed = cfg.seed if cfg.caves.seed is None else cfg.caves.seed
    vname = ws.variants[0].name
    for i, planner in enumerate(PLANNERS):
        for j, morph in enumerate(MORPHOLOGIES):
            ax = fig.add_subplot(2, 3, 3 * i + j + 1, projection="3d")
            pts, feas = result["grids"][(planner, morph, vname)]
            p = pts[feas]
            ax.scatter(p[:, 0], p[:, 1], p[:, 2], s=4, c=p[:, 2], cmap="viridis", alpha=0.6)
            rec = next(r for r in result["records"] if r["cave_seed"] == first_seed and r["planner"] == planner
                       and r["morphology"] == morph and r["variant"] == vname)
            ax.set_title(f"{planner} stance, {morph}: {rec['volume_m3']:.0f} m$^3$ ({vname} filters)", fontsize=9)
            lim = np.asarray(ws.grid.limits)
            ax.set_xlim(*lim[0]); ax.set_ylim(*lim[1]); ax.set_zlim(*lim[2])
            ax.set_xlabel("x (cave axis), m"); ax.set_ylabel("y, m"); ax.set_zlabel("z, m")
    for k, vname in enumerate([v.name for v in ws.variants][:2]):
        ax = fig.add_subplot(2, 3, 3 * k + 3)
        vols = result["summary"][vname]["volumes"]
        x = np.arange(len(MORPHOLOGIES))
        for o, planner in enumerate(PLANNERS):
            m = [vols[f"{planner}_{mo}"]["mean_m3"] for mo in MORPHOLOGIES]
            s = [vols[f"{planner}_{mo}"]["std_m3"] for mo in MORPHOLOGIES]
            ax.bar(x + (o - 0.5) * 0.38, m, 0.38, yerr=s, capsize=3, label=f"{planner} stance")
        ax.set_xticks(x, MORPHOLOGIES)
        ax.set_ylabel("workspace volume, m$^3$")
        ax.set_title(f"mean over {cfg.caves.count} caves, '{vname}' filters", fontsize=9)
        ax.legend(fontsize=8)
    fig.suptitle("Manipulation workspace (hold against gravity), naive vs optimal stance; cave seed "
                 f"{first_seed} shown in 3-D", fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def pose_cone_margin(cfg, caves, confidence: float) -> float:
    """A cone margin, rad, from the task's pose uncertainty: the largest per-pair margin of
    ``rbmc.plan.stance.margins.pose_margins`` (study_task's position / orientation noise, at this
    confidence) over every (boom, site) pair of every cave. A boom at least that far inside its cone
    at the nominal pose stays inside at all of a trial's sampled poses with probability >=
    confidence, whatever the stance. ValueError when it is not below the cone half-angle."""
    from rbmc.plan.stance.margins import pose_margins
    from rbmc.scenario import build_robot

    robot = build_robot(cfg, "cable")
    task = study_task(cfg, robot)
    delta = max(float(pose_margins(robot, cave, task, confidence).max()) for cave in caves)
    if not delta < robot.cone_half_angle:
        raise ValueError(f"--pose-confidence {confidence}: the pose margin {delta:.3f} rad is not below the cone "
                         f"half-angle {robot.cone_half_angle:.3f} rad")
    return delta


def _one_variant(cfg, name: str):
    """``cfg`` with only the workspace variant ``name`` (which must check cones)."""
    found = [v for v in cfg.workspace.variants if v.name == name]
    if not found or not found[0].cone:
        cone = [v.name for v in cfg.workspace.variants if v.cone]
        raise SystemExit(f"--variant {name!r}: not a cone-checked variant of the config (those: {cone})")
    return cfg.model_copy(update={"workspace": cfg.workspace.model_copy(update={"variants": found})})


def robust_main(args) -> int:
    """The --robust study (module docstring)."""
    from rbmc.mc.robust import plan_robust
    from rbmc.scenario import build_caves

    t0 = time.perf_counter()
    from rbmc._validate import number

    number("--pose-confidence", args.pose_confidence, lo=0.0, hi=1.0, lo_open=True, hi_open=True)
    common = [f"caves.count={args.caves}"] if args.caves is not None else []
    base = _one_variant(load_study(args.config, common), args.variant)
    delta = pose_cone_margin(base, build_caves(base), args.pose_confidence)
    p = base.planning
    top_k = p.top_k if args.top_k is None else args.top_k
    max_trials = p.robust_max_trials if args.max_trials is None else args.max_trials
    sets = common + ["planning.planners=['optimal', 'robust']", f"planning.pose_confidence={args.pose_confidence!r}",
                     "evaluation.cone_check=true", f"planning.top_k={top_k}", f"planning.robust_max_trials={max_trials}",
                     f"planning.robust_first_trials={min(p.robust_first_trials, max_trials)}"] + args.overrides
    margin = _one_variant(load_study(args.config, sets), args.variant)
    print(f"per-pair cone margins up to {delta:.4f} rad ({np.degrees(delta):.2f} deg) at pose confidence "
          f"{args.pose_confidence}")
    plain = run_study(base)
    t1 = time.perf_counter()
    marg = run_study(margin, robust_planner=plan_robust)
    wall = time.perf_counter() - t0
    rows = _robust_rows(plain, marg, base.robot.morphologies)
    out = {"config": args.config, "variant": args.variant, "margin_overrides": args.overrides,
           "cone_margin_rad": margin.planning.cone_margin,
           "variant_filters": margin.workspace.variants[0].model_dump(mode="json"),
           "largest_pair_cone_margin_rad": delta, "pose_confidence": args.pose_confidence,
           "planning": {"top_k": top_k, "robust_max_trials": max_trials,
                        "robust_first_trials": margin.planning.robust_first_trials,
                        "robust_confidence": margin.planning.robust_confidence},
           "evaluation": {"cone_check": True, "strength": margin.evaluation.strength},
           "task_uncertainty": {"wrench_std": margin.tasks.wrench_std, "position_std_m": margin.tasks.position_std,
                                "orientation_std_deg": margin.tasks.orientation_std_deg},
           "per_cave": rows, "summary": _robust_summary(rows, base.robot.morphologies),
           "plans": {"as_configured": plain["plans"], "with_margin": marg["plans"]},
           "provenance": provenance(),
           "machine": {"platform": platform.platform(), "python": platform.python_version(), "jax": jax.__version__,
                       "device": str(jax.devices()[0]), "wall_s": wall, "plain_study_s": t1 - t0,
                       "margin_study_s": time.perf_counter() - t1}}
    for morph, s in out["summary"].items():
        print(f"{morph}: naive {s['naive_m3']:.0f}  optimal {s['optimal_m3']:.0f}  optimal+margin "
              f"{s['optimal_margin_m3']:.0f}  robust+margin {s['robust_margin_m3']:.0f} m^3 (mean over "
              f"{s['caves']} caves); robust+margin >= naive in {s['robust_at_least_naive']} of {s['caves']}")
    print(f"wall {wall:.1f} s")
    os.makedirs(os.path.dirname(os.path.abspath(args.results)), exist_ok=True)
    with open(args.results, "w") as f:
        json.dump(out, f, indent=1)
    return 0


def _robust_rows(plain: dict, marg: dict, morphologies) -> list[dict]:
    """Per (cave, morphology): the volumes of the four stances and the robust selection record."""
    vol = lambda res, planner, seed, morph: next(  # noqa: E731
        (r["volume_m3"] for r in res["records"] if (r["planner"], r["cave_seed"], r["morphology"]) == (planner, seed, morph)),
        None)
    rows = []
    for seed in dict.fromkeys(r["cave_seed"] for r in plain["plans"]):
        sel = next(pl for pl in marg["plans"] if pl["cave_seed"] == seed and pl["planner"] == "robust")
        for morph in morphologies:
            rows.append({"cave_seed": seed, "morphology": morph, "naive_m3": vol(plain, "naive", seed, morph),
                         "optimal_m3": vol(plain, "optimal", seed, morph),
                         "optimal_margin_m3": vol(marg, "optimal", seed, morph),
                         "robust_margin_m3": vol(marg, "robust", seed, morph),
                         "robust_assignment": sel["assignment"], "robust_selection": sel.get("robust")})
    return rows


def _robust_summary(rows: list[dict], morphologies) -> dict:
    """Per morphology: mean volumes (a stance-less plan counts 0 m^3), robust/naive ratio of the
    means, and in how many caves robust+margin >= naive."""
    out = {}
    for morph in morphologies:
        rs = [r for r in rows if r["morphology"] == morph]
        mean = lambda k: float(np.mean([r[k] or 0.0 for r in rs]))  # noqa: E731
        s = {k: mean(k) for k in ("naive_m3", "optimal_m3", "optimal_margin_m3", "robust_margin_m3")}
        s["robust_over_naive"] = s["robust_margin_m3"] / s["naive_m3"] if s["naive_m3"] else None
        s["robust_at_least_naive"] = sum((r["robust_margin_m3"] or 0.0) >= (r["naive_m3"] or 0.0) for r in rs)
        s["caves"] = len(rs)
        out[morph] = s
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default="configs/paper/fig6.toml")
    ap.add_argument("--out", default="results/paper")
    ap.add_argument("--robust", action="store_true", help="the cone-checked robust + cone margin study instead")
    ap.add_argument("--results", default="results/paper/fig6-robust.json", help="--robust: its JSON file")
    ap.add_argument("--variant", default="cones", help="--robust: the cone-checked workspace variant")
    ap.add_argument("--caves", type=int, default=None, help="--robust: caves.count (default: the config's)")
    ap.add_argument("--top-k", type=int, default=None, help="--robust: planning.top_k (default: the config's)")
    ap.add_argument("--max-trials", type=int, default=None,
                    help="--robust: planning.robust_max_trials (default: the config's)")
    ap.add_argument("--pose-confidence", type=float, default=0.95,
                    help="--robust: confidence of the pose bound behind the cone margin, in (0, 1)")
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                    help="--robust: more config overrides of the margin study (e.g. planning.cone_margin=0.35, rad)")
    args = ap.parse_args(argv)
    if args.robust:
        return robust_main(args)
    cfg = load_study(args.config)
    t0 = time.perf_counter()
    result = run_study(cfg)
    wall = time.perf_counter() - t0
    print(format_table(result))
    os.makedirs(args.out, exist_ok=True)
    plot(result, cfg, os.path.join(args.out, "fig6.png"))
    out = {k: v for k, v in result.items() if k != "grids"}
    out["provenance"] = provenance()
    out["config"] = args.config
    out["variants"] = {v.name: {"cone": v.cone, "cave": v.cave, "max_reach": v.max_reach} for v in cfg.workspace.variants}
    out["grid"] = cfg.workspace.grid.model_dump()
    out["paper_reference_points_1m_grid"] = {"naive_cable": 184, "naive_boom": 793, "optimal_cable": 907, "optimal_boom": 1378,
                                             "note": "original data/*.npy (not reproducible from the original repo)"}
    out["machine"] = {"note": "shared 2-core machine (other jobs running); stance MILPs time-limited",
                      "platform": platform.platform(), "python": platform.python_version(), "jax": jax.__version__,
                      "device": str(jax.devices()[0]), "wall_s": wall}
    with open(os.path.join(args.out, "fig6.json"), "w") as f:
        json.dump(out, f, indent=1)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
