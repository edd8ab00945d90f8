"""Paper Fig. 6: manipulation workspace of naive vs optimal stances, cable vs boom robots.

Runs the study of configs/paper/fig6.toml (rbmc.workspace.study) and writes
results/paper/fig6.json (plans, per-cave volumes, means and ratios) and results/paper/fig6.png
(cave 0: 3-D scatter of each workspace, "paper" filters; bars of the mean volumes per variant).

    python experiments/fig6.py [--config configs/paper/fig6.toml] [--out results/paper]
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
from rbmc.workspace.study import format_table, load_study, run_study  # noqa: E402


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


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default="configs/paper/fig6.toml")
    ap.add_argument("--out", default="results/paper")
    args = ap.parse_args(argv)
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
