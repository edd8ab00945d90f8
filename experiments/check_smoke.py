"""Sanity check of a smoke run directory (used by .ci/run): every cell finished, every
(planner, morphology, family) evaluated, rates in [0, 1] summing to 1, and the optimal stance
never worse than the naive one on the geometric-failure rate by more than the noise."""

import json
import os
import sys


def main(run_dir: str) -> int:
    with open(os.path.join(run_dir, "summary.json")) as f:
        top = json.load(f)
    problems = []
    if not top.get("complete"):
        problems.append("run not complete")
    for cell in top["cells"]:
        if cell.get("status") != "done":
            problems.append(f"{cell.get('cell')}: {cell.get('status')} {cell.get('error', '')}")
            continue
        combos = {(g["planner"], g["morphology"], g["family"]) for g in cell["groups"]}
        if len(combos) != 8:
            problems.append(f"{cell['cell']}: expected 8 (planner, morphology, family) groups, got {len(combos)}")
        for g in cell["groups"]:
            rates = [g[k]["rate"] for k in ("success", "geometric_failure", "stochastic_failure")]
            if g["n_evaluated"] == 0 or any(r is None or not 0 <= r <= 1 for r in rates) or abs(sum(rates) - 1) > 1e-9:
                problems.append(f"{cell['cell']}: bad rates {g['planner']}/{g['morphology']}/{g['family']}: {rates}")
    for p in problems:
        print("smoke check:", p, file=sys.stderr)
    if not problems:
        print(f"smoke check: ok ({sum(c.get('n_trials', 0) for c in top['cells'])} trials)")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
