"""The paper's baseline stance planner (Section III-A, the original NaivePlanner):

    maximise   sum_ij A_ij (d_ij . n_i)          (booms point along their cone axes)
    subject to (4), (5), cone (pruned pairs),
               0 <= T_ij <= t_max q_ij A_ij,
               sum_ij T_ij [d_ij; r_i x d_ij] = w  (the nominal wrench at the first pose)

One tension set, so it only guarantees the nominal wrench. Built once per shape with Parameters.

This cvxpy statement is solved for solver "scip" and whenever the LP branch-and-bound fails
on a node; with "highs" the planner solves the same MILP by ``rbmc.plan.stance.naive_bnb``
(same optimum, ~5x faster: no cvxpy canonicalisation, no MIP root cuts or sub-MIP heuristics).
"""

from __future__ import annotations

from functools import lru_cache

import cvxpy as cp
import numpy as np

from rbmc.plan.stance.problem import StanceProblem


class _Built:
    def __init__(self, n_booms: int, n_sites: int, n_pairs: int):
        n = n_pairs
        self.boom_inc = cp.Parameter((n_booms, n), name="boom_incidence")
        self.site_inc = cp.Parameter((n_sites, n), name="site_incidence")
        self.upper = cp.Parameter(n, nonneg=True, name="upper")
        self.cos = cp.Parameter(n, name="cone_cos")
        self.g = cp.Parameter((6, n), name="G")
        self.w = cp.Parameter(6, name="w")
        self.x = cp.Variable(n, boolean=True, name="A")
        self.t = cp.Variable(n, nonneg=True, name="T")
        cons = [self.boom_inc @ self.x == 1, self.site_inc @ self.x <= 1,
                self.t <= cp.multiply(self.upper, self.x), self.g @ self.t == self.w]
        self.problem = cp.Problem(cp.Maximize(self.cos @ self.x), cons)
        assert self.problem.is_dcp(dpp=True)

    def set(self, prob: StanceProblem) -> None:
        inc_b, inc_s = prob.incidence()
        self.boom_inc.value, self.site_inc.value = inc_b, inc_s
        self.upper.value, self.cos.value = prob.upper, prob.cone_cos
        self.g.value, self.w.value = prob.g[0], prob.wrenches[0]


@lru_cache(maxsize=8)
def _built(n_booms, n_sites, n_pairs) -> _Built:
    return _Built(n_booms, n_sites, n_pairs)


def naive_problem(prob: StanceProblem) -> tuple[cp.Problem, cp.Variable]:
    """The naive MILP with this instance's values; returns (problem, A variable)."""
    b = _built(prob.n_booms, prob.n_sites, prob.n_pairs)
    b.set(prob)
    return b.problem, b.x
