"""The paper's Fig. 7 from configs/paper/fig7.toml: run it (plans cached in the run directory),
then draw stacked bars (success / geometric / stochastic) per (planner, morphology, family) and
write results/paper/fig7.json.

    python experiments/fig7.py [--config configs/paper/fig7.toml] [--output runs/fig7] [--set k=v ...]
"""

from __future__ import annotations

import argparse
import json
import os

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from rbmc.config import load_config  # noqa: E402
from rbmc.mc.run import run  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default=os.path.join(ROOT, "configs", "paper", "fig7.toml"))
    ap.add_argument("--output", default=None)
    ap.add_argument("--set", dest="overrides", action="append", default=[])
    ap.add_argument("--tag", default="", help="suffix of the figure/JSON names (e.g. _cones)")
    args = ap.parse_args()
    cfg = load_config(args.config, args.overrides)
    top = run(cfg, args.output or cfg.output, progress=False)
    (cell,) = top["cells"]
    rows = []
    for g in cell["groups"]:
        rows.append({k: g[k] for k in ("planner", "morphology", "family")} | {
            "n": g["n_evaluated"],
            "success": g["success"], "geometric_failure": g["geometric_failure"],
            "stochastic_failure": g["stochastic_failure"],
            "predicted_stochastic_given_geometric_ok": g["stochastic_given_geometric_ok"]["predicted_rate"],
        })
    out_dir = os.path.join(ROOT, "results", "paper")
    os.makedirs(out_dir, exist_ok=True)
    with open(os.path.join(out_dir, f"fig7{args.tag}.json"), "w") as f:
        json.dump({"config": cfg.model_dump(mode="json"), "groups": rows, "stances": cell["stances"]}, f, indent=1)
    plot(rows, os.path.join(out_dir, f"fig7{args.tag}.png"), cfg)


def plot(rows, path, cfg) -> None:
    fams = ["single_pose", "pick_and_place"]
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.2), sharey=True)
    colors = {"success": "#4c9a5b", "geometric_failure": "#d1495b", "stochastic_failure": "#edae49"}
    for ax, fam in zip(axes, fams):
        sub = [r for r in rows if r["family"] == fam]
        labels = [f"{r['planner']}\n{r['morphology']}" for r in sub]
        bottom = [0.0] * len(sub)
        for key, col in colors.items():
            vals = [100 * (r[key]["rate"] or 0) for r in sub]
            ax.bar(labels, vals, bottom=bottom, color=col, label=key.replace("_", " "))
            for i, (r, v) in enumerate(zip(sub, vals)):
                lo, hi = r[key]["ci95"]
                if v > 4:
                    ax.text(i, bottom[i] + v / 2, f"{v:.0f}", ha="center", va="center", fontsize=8)
            bottom = [b + v for b, v in zip(bottom, vals)]
        ax.set_title(fam.replace("_", "-"))
        ax.set_ylim(0, 100)
    axes[0].set_ylabel("% of trials")
    axes[1].legend(loc="lower right", fontsize=8)
    fig.suptitle(f"Task performance, {cfg.caves.count} caves x {cfg.tasks.trials} tasks (rbmc reproduction of Fig. 7)")
    fig.tight_layout()
    fig.savefig(path, dpi=130)


if __name__ == "__main__":
    main()
