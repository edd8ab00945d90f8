"""Failure rates with Wilson intervals, aggregated per (planner, morphology, task family)."""

from __future__ import annotations

import numpy as np

from rbmc.stats import Z95 as Z95, wilson as wilson  # moved to the base module rbmc.stats; re-exported here
from rbmc.vocab import NOT_SIMULATED, PHYSICS_OUTCOMES, RATED_OUTCOMES, StaticOutcome, TensionStatus


def rates(outcome: np.ndarray) -> dict:
    """Counts, rates and Wilson intervals of an outcome array (NOT_EVALUATED excluded from n)."""
    evaluated = outcome != StaticOutcome.NOT_EVALUATED
    n = int(evaluated.sum())
    out = {"n_trials": int(outcome.size), "n_evaluated": n}
    for name in RATED_OUTCOMES:
        k = int((outcome == StaticOutcome[name.upper()]).sum())
        out[name] = {"count": k, "rate": (k / n) if n else None, "ci95": list(wilson(k, n))}
    return out


def group_summary(rec: dict[str, np.ndarray]) -> dict:
    """Summary of one (planner, morphology, family) slice of the records."""
    out = rates(rec["outcome"])
    geo_ok = (rec["outcome"] == StaticOutcome.SUCCESS) | (rec["outcome"] == StaticOutcome.STOCHASTIC_FAILURE)
    n_ok = int(geo_ok.sum())
    k_st = int((rec["outcome"] == StaticOutcome.STOCHASTIC_FAILURE).sum())
    out["stochastic_given_geometric_ok"] = {
        "count": k_st, "n": n_ok, "rate": (k_st / n_ok) if n_ok else None, "ci95": list(wilson(k_st, n_ok)),
        "predicted_rate": _sig(1.0 - rec["p_success"][geo_ok].mean()) if n_ok else None,
    }
    ev = rec["outcome"] != StaticOutcome.NOT_EVALUATED
    # Honesty counters: trials whose tension solve stopped on its iteration budget (MAX_ITERATIONS:
    # feasible but not proven optimal; UNDECIDED: feasibility undecided, counted as geometric
    # failure; DEGENERATE: rank-deficient attached geometry, solved over a subspace only).
    if "cone_violation" in rec:
        out["geometric_failure"]["cone_violations"] = int(
            (rec["cone_violation"] & (rec["outcome"] == StaticOutcome.GEOMETRIC_FAILURE)).sum())
    out["tension_not_converged"] = int((rec["tension_status"] == TensionStatus.MAX_ITERATIONS).sum())
    out["tension_undecided"] = int((rec["tension_status"] == TensionStatus.UNDECIDED).sum())
    out["tension_degenerate"] = int((rec["tension_status"] == TensionStatus.DEGENERATE).sum())
    if "refined" in rec:  # float32 runs: trials near a decision boundary, re-checked in float64
        out["refined_float64"] = int(rec["refined"].sum())
    out["margin"] = _stats(rec["margin"][ev])
    out["p_success"] = _stats(rec["p_success"][geo_ok])
    if "physics_outcome" in rec:
        out["physics"] = physics_summary(rec)
    return out


def physics_summary(rec: dict[str, np.ndarray]) -> dict:
    """Dynamic outcomes of the simulated trials of one slice (all statically successful)."""
    code = rec["physics_outcome"]
    sim = code != NOT_SIMULATED
    n = int(sim.sum())
    out = {"n_simulated": n}
    for k, name in enumerate(PHYSICS_OUTCOMES):
        c = int((code == k).sum())
        out[name] = {"count": c, "rate": c / n if n else None, "ci95": list(wilson(c, n))}
    det = rec["physics_n_detached"][sim]
    out["mean_detachments"] = float(det.mean()) if n else None
    pe = rec["physics_peak_position_error"][sim]
    out["median_peak_position_error_m"] = float(np.median(pe)) if n else None
    return out


SIGNIFICANT = 10  # digits of the continuous statistics in summary.json


def _sig(x: float) -> float:
    """x to SIGNIFICANT digits: XLA's rounding depends on the batch shape (chunk size, device
    count) at the 1e-15 level, and summary.json must not: the same config gives the same bytes."""
    return float(f"{x:.{SIGNIFICANT}g}")


def _stats(x: np.ndarray) -> dict:
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return {"n": 0, "mean": None, "p05": None, "median": None, "p95": None}
    q = np.quantile(x, [0.05, 0.5, 0.95])
    return {"n": int(x.size), "mean": _sig(x.mean()), "p05": _sig(q[0]), "median": _sig(q[1]), "p95": _sig(q[2])}


def summarise(rec: dict[str, np.ndarray], labels: dict[str, list[str]]) -> list[dict]:
    """One entry per (planner, morphology, family) present in the records, in a stable order."""
    out = []
    keys = ("planner", "morphology", "family")
    codes = np.stack([rec[k] for k in keys], axis=1)
    for combo in sorted({tuple(int(c) for c in row) for row in codes}):
        mask = np.all(codes == np.array(combo), axis=1)
        entry = {k: labels[k][c] for k, c in zip(keys, combo)}
        entry.update(group_summary({k: v[mask] for k, v in rec.items()}))
        out.append(entry)
    return out
