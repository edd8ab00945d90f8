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

from rbmc.plan.stance.evaluate import direction_axis, search_geometry
from rbmc.plan.stance.problem import StanceProblem
from rbmc.wrench.rays import exit_facets
from rbmc.wrench.zonotope import default_tol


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
    f, rank_def = search_geometry(gen)  # (P, m, 6)
    with np.errstate(invalid="ignore", divide="ignore"):
        r = exit_facets(direction_axis(f), prob.wrenches[:, None], prob.directions, default_tol(f, xp=np)[:, None], xp=np)  # (P, K)
    a = np.concatenate([f.normals, -f.normals], axis=1)  # the 2m oriented facets, as ``exit_facets``
    pidx = np.arange(a.shape[0])[:, None]
    exit_n = np.where(r.exit_finite[..., None], a[pidx, r.exit], 0.0)
    entry_n = np.where((~r.feasible)[..., None], a[pidx, r.entry], 0.0)
    return StanceFacets(r.extent, exit_n, entry_n, r.feasible, bool(np.any(rank_def)))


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
