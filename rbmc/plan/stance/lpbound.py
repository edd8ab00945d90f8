"""LP bound of the stance search over its cut pool, and LP dives for incumbents (``bnb.py``).

Every cut q of the pool says kappa(x) <= r_q + C_q . x for every stance x (``bnb.Pool``). The
search's own bound takes the best that one cut allows, each free boom on its best site for that
cut; the LP

    maximise t  subject to  t <= r_q + C_q . x  (every cut q),
                            sum_{e of boom b} x_e = 1,  sum_{e at site s} x_e <= 1,  0 <= x <= 1,

with the booms of a partial assignment fixed (x_e = 1 for its pairs, 0 for the other pairs of its
booms and sites), makes the free booms serve all cuts at once. It is a relaxation of the search
problem over the same cuts, so its value bounds every completion; it is much tighter near the
root (a 50-site hold cave: 55 against the one-cut bound's 149; the paper MILP's own LP relaxation
is 54), but on the benchmark caves it stays above the optimum down to depth ~6 of 8, so it tightens
the reported bound far more than it prunes. The LP is built once per search with highspy; a node
only changes the bounds of x, so HiGHS re-solves it warm from the previous basis; new pool cuts are
appended as rows.

``dive``: fix booms one at a time on the pair with the largest LP value (re-solving after each), a
rounding of the LP that lands near good stances; the search polishes each dive's stance with the
local search (``heuristic.local_search``).
"""

from __future__ import annotations

import math

import highspy
import numpy as np

from rbmc.plan.stance.problem import StanceProblem


#: Relative widening of an LP bound, for HiGHS's tolerances (its optimum may sit a little below the
#: exact LP optimum).
LP_SLACK = 1e-6


class LpTrouble(RuntimeError):
    """HiGHS ended a node LP with a status other than optimal or infeasible."""


class CutLP:
    """The LP above for one problem; columns [x (n_pairs), t], rows [booms (n_booms), sites
    (n_sites), cuts (as synced)]."""

    def __init__(self, prob: StanceProblem):
        self.prob = prob
        n, nb, ns = prob.n_pairs, prob.n_booms, prob.n_sites
        self.n = n
        h = highspy.Highs()
        h.setOptionValue("output_flag", False)
        lp = highspy.HighsLp()
        lp.num_col_, lp.num_row_ = n + 1, nb + ns
        lp.sense_ = highspy.ObjSense.kMaximize
        lp.col_cost_ = np.r_[np.zeros(n), 1.0]
        lp.col_lower_ = np.r_[np.zeros(n), -math.inf]
        lp.col_upper_ = np.r_[np.ones(n), math.inf]
        lp.row_lower_ = np.r_[np.ones(nb), np.full(ns, -math.inf)]
        lp.row_upper_ = np.r_[np.ones(nb), np.ones(ns)]
        m = lp.a_matrix_
        m.format_ = highspy.MatrixFormat.kColwise
        m.num_col_, m.num_row_ = n + 1, nb + ns
        m.start_ = np.r_[np.arange(n + 1) * 2, 2 * n].astype(np.int32)
        m.index_ = np.stack([prob.boom_of, nb + prob.site_of], axis=1).ravel().astype(np.int32)
        m.value_ = np.ones(2 * n)
        h.passModel(lp)
        self.h = h
        self.cuts = 0  # pool cuts added as rows so far
        self.solves = 0
        self._cols = np.arange(n, dtype=np.int32)

    def sync(self, CT: np.ndarray, r: np.ndarray) -> None:
        """Append the pool's cuts q >= self.cuts as rows t - C_q . x <= r_q (CT (n_pairs, Q), r (Q,))."""
        q0, q1 = self.cuts, r.size
        if q1 <= q0:
            return
        block = -CT[:, q0:q1].T  # (new, n_pairs)
        starts, index, value = [], [], []
        nnz = 0
        for row in block:
            nzi = np.flatnonzero(row)
            starts.append(nnz)
            index.append(np.r_[nzi, self.n])
            value.append(np.r_[row[nzi], 1.0])
            nnz += nzi.size + 1
        self.h.addRows(q1 - q0, np.full(q1 - q0, -math.inf), r[q0:q1], nnz, np.array(starts, np.int32),
                       np.concatenate(index).astype(np.int32), np.concatenate(value))
        self.cuts = q1

    def bound(self, fixed: np.ndarray) -> float:
        """LP bound with the pairs ``fixed`` (d,) chosen (their booms and sites taken), or -inf
        when no completion exists; the LP solution stays in ``self.x`` (n_pairs,). Raises
        LpTrouble on any other HiGHS outcome."""
        prob = self.prob
        lo, hi = np.zeros(self.n), np.ones(self.n)
        if fixed.size:
            hi[np.isin(prob.boom_of, prob.boom_of[fixed]) | np.isin(prob.site_of, prob.site_of[fixed])] = 0.0
            lo[fixed] = hi[fixed] = 1.0
        self.h.changeColsBounds(self.n, self._cols, lo, hi)
        self.h.run()
        self.solves += 1
        st = self.h.getModelStatus()
        if st == highspy.HighsModelStatus.kInfeasible:
            self.x = None
            return -math.inf
        if st != highspy.HighsModelStatus.kOptimal:
            raise LpTrouble(f"HiGHS cut LP ended {self.h.modelStatusToString(st)}")
        value = float(self.h.getInfo().objective_function_value)
        self.x = np.asarray(self.h.getSolution().col_value)[:self.n]
        # HiGHS meets the rows to its feasibility tolerance (1e-7): widen the bound well past that.
        return value + LP_SLACK * (1.0 + abs(value))


def dive(lp: CutLP, rng: np.random.Generator | None = None, jitter: float = 0.3) -> np.ndarray | None:
    """One LP dive: fix booms one at a time on the free pair (its boom and site unused) of largest
    LP value, plus a uniform [0, jitter) perturbation when ``rng`` is given (to vary the dives),
    re-solving the LP after each. Returns the pair index per boom (n_booms,), or None when the LP
    runs out of completions."""
    prob = lp.prob
    fixed: list[int] = []
    for _ in range(prob.n_booms):
        if lp.bound(np.array(fixed, np.int64)) == -math.inf:
            return None
        free = ~(np.isin(prob.boom_of, prob.boom_of[fixed]) | np.isin(prob.site_of, prob.site_of[fixed]))
        cand = np.flatnonzero(free)
        if cand.size == 0:
            return None
        score = lp.x[cand] + (rng.uniform(0.0, jitter, cand.size) if rng is not None else 0.0)
        fixed.append(int(cand[np.argmax(score)]))
    pairs = np.empty(prob.n_booms, np.int64)
    pairs[prob.boom_of[fixed]] = fixed
    return pairs
