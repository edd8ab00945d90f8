"""float32 on the accelerator vs the float64 CPU reference, on the same seeded trial batch.

Runs configs/paper/fig7.toml (plans cached in --cache-dir) once in float64 on the CPU backend and
once in float32 on the default device (the GPU), compares the per-trial outcome categories, and
checks that every disagreement lies in the tolerance band of a margin near zero: the wrench-space
margin (geometric disagreements) or the strength slack min(strength - tension) (stochastic ones).
The float32 run re-checks its near-boundary trials in float64 (``evaluation.refine_band``, default
1e-2; pass --set evaluation.refine_band=0 to measure float32 alone); their count is reported.
Writes results/bench/agreement-<device>.json.

    python experiments/gpu_agreement.py [--trials 2000] [--band 1e-2]
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile

import jax
import numpy as np

from rbmc.config import load_config
from rbmc.mc.devices import Placement
from rbmc.mc.evaluator import evaluate_cell
from rbmc.mc.programs import enable_compilation_cache
from rbmc.results.provenance import provenance

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default=os.path.join(ROOT, "configs", "paper", "fig7.toml"))
    ap.add_argument("--trials", type=int, default=2000)
    ap.add_argument("--band", type=float, default=1e-2, help="N / Nm: |margin| or |slack| below this is 'near zero'")
    ap.add_argument("--cache-dir", default=None)
    ap.add_argument("--set", dest="overrides", action="append", default=[])
    ap.add_argument("--out", default=None, help="JSON path (default: results/bench/agreement-<device>.json)")
    args = ap.parse_args()
    jax.config.update("jax_enable_x64", True)
    enable_compilation_cache()  # the entry point's choice (the library leaves it alone)
    cache = args.cache_dir or tempfile.mkdtemp(prefix="rbmc-agree-")
    base = args.overrides + ["evaluation.progress=false", f"tasks.trials={args.trials}"]
    cpu = jax.devices("cpu")[0]
    with jax.default_device(cpu):
        ref = evaluate_cell(load_config(args.config, base + ["evaluation.dtype=float64"]), cache_dir=cache,
                            placement=Placement.create(False, "cpu")).records
    fast = evaluate_cell(load_config(args.config, base + ["evaluation.dtype=float32"]), cache_dir=cache).records
    a, b = ref["outcome"], fast["outcome"]
    differ = a != b
    n = int(a.size)
    geo = differ & ((a == 1) | (b == 1))
    sto = differ & ~geo
    near_geo = np.abs(ref["margin"][geo]) <= args.band
    slack = np.where(np.isfinite(ref["strength_slack"]), ref["strength_slack"], fast["strength_slack"])
    near_sto = np.abs(slack[sto]) <= args.band
    report = {
        "provenance": provenance(), "n_trials": n, "identical_fraction": float(1 - differ.mean()), "n_disagree": int(differ.sum()),
        "geometric_disagreements": int(geo.sum()), "geometric_within_band": int(near_geo.sum()),
        "stochastic_disagreements": int(sto.sum()), "stochastic_within_band": int(near_sto.sum()),
        "band": args.band, "max_abs_margin_of_disagreements": float(np.max(np.abs(ref["margin"][geo]), initial=0.0)),
        "max_abs_slack_of_disagreements": float(np.max(np.abs(slack[sto]), initial=0.0)),
        "n_refined_float64": int(fast["refined"].sum()) if "refined" in fast else 0,
        "refine_band": load_config(args.config, base).evaluation.refine_band,
        "device": jax.devices()[0].device_kind, "reference": "float64 on CPU", "candidate": "float32 on default device",
    }
    print(json.dumps(report, indent=1))
    out = args.out or os.path.join(ROOT, "results", "bench", f"agreement-{jax.devices()[0].device_kind.replace(' ', '_')}.json")
    with open(out, "w") as f:
        json.dump(report, f, indent=1)


if __name__ == "__main__":
    main()
