"""Facet cuts of the stance metric, shared by the exact search (``bnb.py``).

For any direction a in R^6 and any stance x (x_e = 1 for the chosen (boom, site) pairs), the
wrench space Z_p(x) at pose p satisfies a . z <= h_x(a) = sum_e x_e u_e max(0, a . g_pe) (its
support function), which is *linear in x* and separable over booms. So for every task direction
E_k with a . E_k > 0,

    kappa (a . E_k) <= sum_e x_e u_e max(0, a . g_pe) - a . w_p

holds for every stance whose metric is >= kappa. The exit facet of the ray w_p + s E_k through
Z_p(x*) makes this cut exact at x*. ``stance_facets`` returns those exit facets.
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

from rbmc.plan.stance.evaluate import _EPS, facet_normals
from rbmc.plan.stance.problem import StanceProblem


@dataclasses.dataclass(frozen=True)
class StanceFacets:
    """Exit facets of one stance: extent (n_poses, K), exit normal (n_poses, K, 6) oriented so that
    normal . E_k > 0 (zero rows where the extent is infinite), entry normal (n_poses, K, 6) (for
    the feasibility cut; zero where not needed), feasible (n_poses, K) bool, degenerate bool."""

    extent: np.ndarray
    exit: np.ndarray
    entry: np.ndarray
    feasible: np.ndarray
    degenerate: bool


def stance_facets(prob: StanceProblem, pairs: np.ndarray) -> StanceFacets:
    """Per-(pose, direction) extents of the stance ``pairs`` and the facets that determine them."""
    idx = np.asarray(pairs, np.int64)
    gen = prob.g[:, :, idx] * prob.upper[idx]  # (P, 6, n)
    a, valid, rank_def = facet_normals(gen)  # (P, m, 6)
    a = np.concatenate([a, -a], axis=1)  # both orientations: every constraint is then a . z <= h(a)
    valid = np.concatenate([valid, valid], axis=1)
    h = np.sum(np.maximum(a @ gen, 0.0), axis=-1)  # (P, 2m)
    scale = np.sum(np.linalg.norm(gen, axis=-2), axis=-1)  # (P,)
    tol = 64.0 * _EPS * np.maximum(scale, 1.0)
    c = np.einsum("pmk,pk->pm", a, prob.wrenches)
    slack = h + tol[:, None] - c  # (P, 2m), >= 0 where w is inside the half-space
    b = a @ prob.directions.T  # (P, 2m, K)
    with np.errstate(divide="ignore", invalid="ignore"):
        up = np.where((b > 0) & valid[..., None], slack[..., None] / b, np.inf)  # exits
        lo = np.where((b < 0) & valid[..., None], slack[..., None] / b, -np.inf)  # entries (<= 0 if inside)
    par = (b == 0) & valid[..., None] & (slack[..., None] < 0)  # parallel facet already violated
    i_up = np.argmin(up, axis=1)  # (P, K)
    i_lo = np.argmax(lo, axis=1)
    s_hi = np.take_along_axis(up, i_up[:, None, :], 1)[:, 0]
    # a . (w + s E) <= h with b = a . E < 0 means s >= slack / b: the ray enters there.
    s_lo = np.maximum(np.take_along_axis(lo, i_lo[:, None, :], 1)[:, 0], 0.0)
    feasible = (s_lo <= s_hi) & ~np.any(par, axis=1)
    extent = np.where(feasible, s_hi, -np.inf)
    P, K = s_hi.shape
    pidx = np.arange(P)[:, None]
    exit_n = np.where(np.isfinite(s_hi)[..., None], a[pidx, i_up], 0.0)
    entry_n = np.where((~feasible)[..., None], a[pidx, i_lo], 0.0)
    return StanceFacets(extent, exit_n, entry_n, feasible, bool(np.any(rank_def)))


def exact_metric(prob: StanceProblem, pairs: np.ndarray) -> float:
    """The stance metric by one LP per (pose, direction) (HiGHS via scipy): for the rare stances
    whose generators do not span R^6, where the 5-subset facets are incomplete."""
    from scipy.optimize import linprog

    idx = np.asarray(pairs, np.int64)
    best = math.inf
    for p in range(prob.n_poses):
        gen = prob.g[p][:, idx] * prob.upper[idx]
        for e in prob.directions:
            n = gen.shape[1]
            res = linprog(np.r_[np.zeros(n), -1.0], A_eq=np.concatenate([gen, -e[:, None]], 1), b_eq=prob.wrenches[p],
                          bounds=[(0, 1)] * n + [(0, None)], method="highs")
            if res.status != 0:
                return -math.inf
            best = min(best, -res.fun)
    return best
