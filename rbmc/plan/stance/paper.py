"""The paper's stance MILP, eq. (3)-(9), transcribed literally (``formulation="paper"``).

Variables: a binary A_ij per allowed (boom, site) pair (forbidden pairs are pruned beforehand,
which is eq. 7), one tension matrix T^{pk} per (pose p, basis direction k), and one scale
kappa_pk >= 0 per (p, k) (eq. 6; the paper's s_k = kappa_k sigma_k, the lambda rescaling is in the
directions E_k):

    maximise   min_{p,k} kappa_pk                                                  (3)
    subject to sum_j A_ij = 1 (each boom to exactly one site, as the original code)  (4)
               sum_i A_ij <= 1 (each site at most one boom)                         (5)
               0 <= T^{pk}_ij <= t_max q_ij A_ij                                     (8)
               sum_ij T^{pk}_ij [d_ij; r_i x d_ij]_p = w_p + kappa_pk E_k            (9)

The problem is built once per shape (n_booms, n_sites, n_pairs, n_poses, n_basis) with
``cp.Parameter``s and vectorised expressions, and re-used for every instance of that shape.
"""

from __future__ import annotations

from functools import lru_cache

import cvxpy as cp
import numpy as np

from rbmc.plan.stance.problem import StanceProblem


class _Built:
    def __init__(self, n_booms: int, n_sites: int, n_pairs: int, n_poses: int, n_basis: int):
        P, K, n = n_poses, n_basis, n_pairs
        self.boom_inc = cp.Parameter((n_booms, n), name="boom_incidence")
        self.site_inc = cp.Parameter((n_sites, n), name="site_incidence")
        self.upper = cp.Parameter(n, nonneg=True, name="upper")
        self.g = [cp.Parameter((6, n), name=f"G{p}") for p in range(P)]
        self.w = [cp.Parameter(6, name=f"w{p}") for p in range(P)]
        self.e_t = cp.Parameter((6, K), name="directions_T")
        self.x = cp.Variable(n, boolean=True, name="A")
        self.t = [cp.Variable((n, K), nonneg=True, name=f"T{p}") for p in range(P)]
        self.kappa = cp.Variable((P, K), nonneg=True, name="kappa")
        cap = cp.reshape(cp.multiply(self.upper, self.x), (n, 1), order="F")
        cons = [self.boom_inc @ self.x == 1, self.site_inc @ self.x <= 1]
        for p in range(P):
            cons.append(self.t[p] <= cap @ np.ones((1, K)))
            rhs = cp.reshape(self.w[p], (6, 1), order="F") @ np.ones((1, K)) + self.e_t @ cp.diag(self.kappa[p])
            cons.append(self.g[p] @ self.t[p] == rhs)
        self.problem = cp.Problem(cp.Maximize(cp.min(self.kappa)), cons)
        assert self.problem.is_dcp(dpp=True)

    def set(self, prob: StanceProblem) -> None:
        inc_b, inc_s = prob.incidence()
        self.boom_inc.value = inc_b
        self.site_inc.value = inc_s
        self.upper.value = prob.upper
        for p in range(prob.n_poses):
            self.g[p].value = prob.g[p]
            self.w[p].value = prob.wrenches[p]
        self.e_t.value = prob.directions.T


@lru_cache(maxsize=8)
def _built(n_booms, n_sites, n_pairs, n_poses, n_basis) -> _Built:
    return _Built(n_booms, n_sites, n_pairs, n_poses, n_basis)


def paper_problem(prob: StanceProblem) -> tuple[cp.Problem, cp.Variable]:
    """The eq. (3)-(9) MILP with this instance's parameter values; returns (problem, A variable)."""
    b = _built(prob.n_booms, prob.n_sites, prob.n_pairs, prob.n_poses, prob.directions.shape[0])
    b.set(prob)
    return b.problem, b.x
