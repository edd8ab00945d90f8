"""Sanity check of a smoke run directory (used by .ci/run). Fails (exit 1, one line per problem) unless:

- the run is complete and every cell finished;
- every (planner, morphology, family) of the cell's config has a group, with
  n_trials = caves x tasks x trials and n_evaluated > 0;
- per group, counts and rates agree (count / n_evaluated = rate, counts sum to n_evaluated,
  rates in [0, 1] summing to 1, each rate inside its own 95 % interval, to 1e-12: Wilson's lower bound of 0 of n
  rounds to ~1e-18);
- the optimal stance is never worse than the naive one, for the same (morphology, family), on
  geometric failures in the wrench space (the wrench out of reach: geometric failures that are not
  cone violations), beyond noise: the check fails when the optimal rate's 95 % Wilson interval lies
  wholly above the naive one's. That is what the optimal planner maximises (the wrench-space margin
  at the nominal pose). Cone violations at sampled poses are not in its objective: they are
  printed per group, not checked (on configs/smoke.toml the optimal stances' 84 and 27 of 400 are
  all of their geometric failures, the naive ones have none).

    python experiments/check_smoke.py RUN_DIR
"""

import itertools
import json
import os
import sys

from rbmc.results.summary import wilson
from rbmc.vocab import RATED_OUTCOMES as OUTCOMES


def _group_problems(name: str, g: dict, n_expected: int) -> list[str]:
    where = f"{name}: {g['planner']}/{g['morphology']}/{g['family']}"
    n = g["n_evaluated"]
    if g["n_trials"] != n_expected:
        return [f"{where}: {g['n_trials']} trials, expected {n_expected}"]
    if n == 0:
        return [f"{where}: no trial evaluated"]
    out = []
    counts = [g[k]["count"] for k in OUTCOMES]
    rates = [g[k]["rate"] for k in OUTCOMES]
    if sum(counts) != n:
        out.append(f"{where}: counts {counts} do not sum to n_evaluated {n}")
    for k, c, r in zip(OUTCOMES, counts, rates):
        lo, hi = g[k]["ci95"]
        if r is None or not 0 <= r <= 1 or abs(r - c / n) > 1e-12 or not lo - 1e-12 <= r <= hi + 1e-12:
            out.append(f"{where}: bad {k} rate {r} (count {c} of {n}, ci95 {lo}-{hi})")
    if not out and abs(sum(rates) - 1) > 1e-9:
        out.append(f"{where}: rates {rates} do not sum to 1")
    return out


def _wrench_space_failures(g: dict) -> tuple[int, int]:
    geo = g["geometric_failure"]
    return geo["count"] - geo["cone_violations"], g["n_evaluated"]


def _optimal_vs_naive(name: str, groups: dict) -> tuple[list[str], list[str]]:
    problems, notes = [], []
    for (planner, morph, family), g in sorted(groups.items()):
        if planner != "optimal" or ("naive", morph, family) not in groups:
            continue
        k_opt, n_opt = _wrench_space_failures(g)
        k_nai, n_nai = _wrench_space_failures(groups["naive", morph, family])
        lo_opt, _ = wilson(k_opt, n_opt)
        _, hi_nai = wilson(k_nai, n_nai)
        if lo_opt > hi_nai:
            problems.append(f"{name}: {morph}/{family}: optimal worse than naive on wrench-space geometric failure: "
                            f"{k_opt}/{n_opt} (95 % CI from {lo_opt:.4f}) vs {k_nai}/{n_nai} (to {hi_nai:.4f})")
        notes.append(f"{name}: {morph}/{family}: wrench-space geometric failures optimal {k_opt}/{n_opt}, naive "
                     f"{k_nai}/{n_nai}; cone violations optimal {g['geometric_failure']['cone_violations']}, naive "
                     f"{groups['naive', morph, family]['geometric_failure']['cone_violations']}")
    return problems, notes


def check(run_dir: str) -> tuple[list[str], list[str]]:
    """(problems, notes) of a run directory."""
    with open(os.path.join(run_dir, "summary.json")) as f:
        top = json.load(f)
    problems, notes = [], []
    if not top.get("complete"):
        problems.append("run not complete")
    for cell in top["cells"]:
        name = cell.get("cell")
        if cell.get("status") != "done":
            problems.append(f"{name}: {cell.get('status')} {cell.get('error', '')}")
            continue
        with open(os.path.join(run_dir, "cells", name, "config.json")) as f:
            cfg = json.load(f)
        expected = set(itertools.product(cfg["planning"]["planners"], cfg["robot"]["morphologies"],
                                         cfg["tasks"]["families"]))
        groups = {(g["planner"], g["morphology"], g["family"]): g for g in cell["groups"]}
        if set(groups) != expected or len(groups) != len(cell["groups"]):
            problems.append(f"{name}: groups {sorted(groups)} (x{len(cell['groups'])}), expected {sorted(expected)}")
        n_expected = cfg["caves"]["count"] * cfg["tasks"]["count"] * cfg["tasks"]["trials"]
        for g in cell["groups"]:
            problems += _group_problems(name, g, n_expected)
        p, n = _optimal_vs_naive(name, groups)
        problems += p
        notes += n
    return problems, notes


def main(run_dir: str) -> int:
    problems, notes = check(run_dir)
    for n in notes:
        print("smoke check: note:", n)
    for p in problems:
        print("smoke check:", p, file=sys.stderr)
    if not problems:
        with open(os.path.join(run_dir, "summary.json")) as f:
            top = json.load(f)
        print(f"smoke check: ok ({sum(c.get('n_trials', 0) for c in top['cells'])} trials)")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1]))
