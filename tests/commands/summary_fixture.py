"""A real summary (rbmc.results.summarise on records with known outcome counts) for the table tests."""

import numpy as np

from rbmc.vocab import LABELS, StaticOutcome
from rbmc.results import summarise

# (planner, morphology, family) -> (trials, evaluated, successes, geometric failures); the rest of
# the evaluated trials fail stochastically. Sizes as in the default run (10 caves x 1000 trials).
COUNTS = {
    ("naive", "cable", "single_pose"): (10000, 10000, 2597, 2321),
    ("naive", "boom", "single_pose"): (10000, 10000, 6020, 355),
    ("optimal", "cable", "single_pose"): (10000, 10000, 9983, 0),
    ("optimal", "boom", "single_pose"): (10000, 10000, 9990, 1),
    ("naive", "cable", "pick_and_place"): (10000, 9000, 1200, 6500),
    ("naive", "boom", "pick_and_place"): (10000, 9000, 3000, 4100),
    ("optimal", "cable", "pick_and_place"): (10000, 10000, 10000, 0),
    ("optimal", "boom", "pick_and_place"): (10000, 10000, 8740, 1003),
}


def records() -> dict[str, np.ndarray]:
    rng = np.random.default_rng(0)
    cols = {k: [] for k in ("outcome", "planner", "morphology", "family", "margin", "p_success", "tension_status",
                            "cone_violation")}
    for (pl, mo, fa), (n, ev, ok, geo) in COUNTS.items():
        out = np.full(n, StaticOutcome.STOCHASTIC_FAILURE, np.int8)
        out[:ok] = StaticOutcome.SUCCESS
        out[ok:ok + geo] = StaticOutcome.GEOMETRIC_FAILURE
        out[ev:] = StaticOutcome.NOT_EVALUATED
        cols["outcome"].append(out)
        for k, v in (("planner", pl), ("morphology", mo), ("family", fa)):
            cols[k].append(np.full(n, LABELS[k].index(v), np.int32))
        cols["margin"].append(rng.normal(-12.5 if pl == "naive" else 1234.5, 3.0, n))
        cols["p_success"].append(rng.uniform(0.2, 1.0, n))
        cols["tension_status"].append(np.zeros(n, np.int8))
        cols["cone_violation"].append(np.zeros(n, bool))
    return {k: np.concatenate(v) for k, v in cols.items()}


def top_summary() -> dict:
    cell = {"format": 3, "hash": "0" * 16, "cell": "cell-0000", "point": {"tasks.wrench_std": 0.5},
            "status": "done", "dtype": "float64", "n_trials": 80000, "groups": summarise(records(), LABELS),
            "stances": {"naive:feasible": 20, "naive:infeasible": 2, "optimal:optimal": 19, "optimal:time_limit": 1}}
    broken = {"cell": "cell-0001", "point": {"tasks.wrench_std": 1.0}, "status": "error",
              "error": "MemoryError: injected"}
    return {"format": 3, "name": "default", "n_cells": 2, "sweep": {}, "cells": [cell, broken], "complete": False}
