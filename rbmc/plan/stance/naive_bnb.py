"""The naive MILP (``rbmc.plan.stance.naive``) solved exactly by a small LP branch-and-bound on
HiGHS, without cvxpy and without HiGHS's MIP machinery (whose root cuts, restarts and sub-MIP
heuristics took ~0.7 s per 20-site instance for 20-60 nodes).

The LP relaxation (x in [0, 1]) is built once per instance with highspy; a node only changes the
bounds of x, so HiGHS re-solves it warm from the previous basis (~0.6 ms). Best-first search on the
LP bound; branch on the fractional x whose pair carries the most tension in the LP solution
(lowest pair index on ties; fewer nodes than the most fractional x: 2654 vs 4482 LPs over the 20
Fig. 7 stances), the x = 1 child first. An
integral LP solution is a stance that carries the nominal wrench; its objective is the exact sum of
the chosen cone cosines. A node is pruned when its bound is not above the incumbent by more than
``PRUNE_TOL`` (absolute), so the result is the optimum up to that tolerance and deterministic.
"""

from __future__ import annotations

import dataclasses
import heapq
import math

import highspy
import numpy as np

from rbmc.plan.stance.deadline import Deadline
from rbmc.plan.stance.problem import StanceProblem

#: x within this of 0 or 1 counts as integral.
INT_TOL = 1e-7
#: A node whose LP bound exceeds the incumbent by no more than this is pruned.
PRUNE_TOL = 1e-9


class LpTrouble(RuntimeError):
    """HiGHS ended a node LP with a status other than optimal or infeasible."""


@dataclasses.dataclass(frozen=True)
class NaiveOutcome:
    """status: optimal | time_limit | infeasible; pairs: chosen pair indices (n_booms,) or None;
    objective: sum of their cone cosines (nan if none); bound: best remaining LP bound (the
    objective when proven); nodes: LPs solved."""

    status: str
    pairs: np.ndarray | None
    objective: float
    bound: float
    nodes: int


def _relaxation(prob: StanceProblem) -> highspy.HighsLp:
    """LP relaxation, columns [x (n_pairs), t (n_pairs)], rows [boom == 1 (n_booms), site <= 1
    (n_sites), t - upper x <= 0 (n_pairs), G t == w (6)]; maximise cone_cos . x."""
    n, nb, ns = prob.n_pairs, prob.n_booms, prob.n_sites
    ar = np.arange(n)
    # column-wise: x_p has rows boom(p), nb + site(p), nb + ns + p; t_p has nb + ns + p and the 6 wrench rows
    g = prob.g[0]  # (6, n)
    x_idx = np.stack([prob.boom_of, nb + prob.site_of, nb + ns + ar], axis=1)
    x_val = np.stack([np.ones(n), np.ones(n), -prob.upper], axis=1)
    t_idx = np.concatenate([(nb + ns + ar)[:, None], np.broadcast_to(nb + ns + n + np.arange(6), (n, 6))], axis=1)
    t_val = np.concatenate([np.ones((n, 1)), g.T], axis=1)
    index = np.concatenate([x_idx.ravel(), t_idx.ravel()]).astype(np.int32)
    value = np.concatenate([x_val.ravel(), t_val.ravel()])
    start = np.concatenate([np.arange(n) * 3, 3 * n + np.arange(n + 1) * 7]).astype(np.int32)
    w = prob.wrenches[0]
    lp = highspy.HighsLp()
    lp.num_col_, lp.num_row_ = 2 * n, nb + ns + n + 6
    lp.sense_ = highspy.ObjSense.kMaximize
    lp.col_cost_ = np.concatenate([prob.cone_cos, np.zeros(n)])
    lp.col_lower_ = np.zeros(2 * n)
    lp.col_upper_ = np.concatenate([np.ones(n), np.full(n, math.inf)])
    lp.row_lower_ = np.concatenate([np.ones(nb), np.full(ns + n, -math.inf), w])
    lp.row_upper_ = np.concatenate([np.ones(nb), np.ones(ns), np.zeros(n), w])
    m = lp.a_matrix_
    m.format_ = highspy.MatrixFormat.kColwise
    m.num_col_, m.num_row_ = 2 * n, nb + ns + n + 6
    m.start_, m.index_, m.value_ = start, index, value
    return lp


def solve(prob: StanceProblem, deadline: Deadline, phase: str = "naive", exclude=()) -> NaiveOutcome:
    """Maximise sum cone_cos over stances that carry the nominal wrench (see module docstring).
    Consults ``deadline`` before every node LP; on expiry returns the incumbent as "time_limit".
    ``exclude``: stances (pair-index arrays, one pair per boom) to leave out, each by the row
    sum of their x <= n_booms - 1 (to find the runner-up, e.g. for tie checks).
    Raises LpTrouble if HiGHS fails on a node (the caller falls back to the MILP)."""
    n = prob.n_pairs
    h = highspy.Highs()
    h.setOptionValue("output_flag", False)
    h.passModel(_relaxation(prob))
    for pairs in exclude:
        pairs = np.asarray(pairs, np.int32)
        h.addRow(-math.inf, prob.n_booms - 1, pairs.size, pairs, np.ones(pairs.size))
    cols = np.arange(n, dtype=np.int32)
    optimal, infeasible = highspy.HighsModelStatus.kOptimal, highspy.HighsModelStatus.kInfeasible
    best, best_pairs, nodes, count = -math.inf, None, 0, 0
    heap = [(-math.inf, 0, np.zeros(n), np.ones(n))]  # (-parent bound, order, x lower, x upper)
    while heap:
        neg_bound, _, lo, hi = heap[0]
        if -neg_bound <= best + PRUNE_TOL:
            heapq.heappop(heap)
            continue
        if deadline.expired(phase):
            return NaiveOutcome("time_limit", best_pairs, best if best_pairs is not None else math.nan,
                                max(-neg_bound, best), nodes)
        heapq.heappop(heap)
        h.changeColsBounds(n, cols, lo, hi)
        h.run()
        nodes += 1
        st = h.getModelStatus()
        if st == infeasible:
            continue
        if st != optimal:
            raise LpTrouble(f"HiGHS node LP ended {h.modelStatusToString(st)}")
        obj = h.getInfo().objective_function_value
        if obj <= best + PRUNE_TOL:
            continue
        sol = np.asarray(h.getSolution().col_value)
        x, tension = sol[:n], sol[n:]
        frac = np.abs(x - np.round(x))
        if frac.max() < INT_TOL:
            chosen = np.flatnonzero(x > 0.5)
            value = float(np.sum(prob.cone_cos[chosen]))
            if value > best:
                best, best_pairs = value, chosen
            continue
        j = int(np.argmax(np.where(frac >= INT_TOL, tension + 1e-9, -1.0)))  # the fractional pair pulling hardest
        one_lo, zero_hi = lo.copy(), hi.copy()
        one_lo[j], zero_hi[j] = 1.0, 0.0
        for child_lo, child_hi in ((one_lo, hi), (lo, zero_hi)):
            count += 1
            heapq.heappush(heap, (-obj, count, child_lo, child_hi))
    if best_pairs is None:
        return NaiveOutcome("infeasible", None, math.nan, math.nan, nodes)
    return NaiveOutcome("optimal", best_pairs, best, best, nodes)
