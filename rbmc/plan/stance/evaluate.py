"""Stance metric of many assignments at once.

``batch_metric`` is a numpy twin of ``rbmc.wrench.stance_metric`` (same facets, same ray
shooting, same tolerance) batched over assignments, for the search code (heuristic and exact
branch-and-bound), which evaluates thousands of candidate stances and must not pay JAX compile
times per shape. ``reported_metric`` is what every ``StancePlan`` carries: the library's own
``rbmc.wrench.stance_metric`` in float64, so all planners are scored by one implementation.
"""

from __future__ import annotations

import itertools
from functools import lru_cache

import numpy as np

from rbmc.plan.stance.problem import StanceProblem

_SIGNS = np.array([(-1.0) ** j for j in range(6)])
_MINORS = np.array([[c for c in range(6) if c != j] for j in range(6)])
_EPS = np.finfo(np.float64).eps


@lru_cache(maxsize=None)
def _subsets(n: int) -> np.ndarray:
    return np.array(list(itertools.combinations(range(n), 5)), dtype=np.int64).reshape(-1, 5)


# Two fixed unit vectors that complete 5 generators to a 6x6 system; of the two solutions the
# better conditioned one (the smaller) is kept, so a v nearly inside the subset's span is harmless.
_V = np.linalg.qr(np.random.default_rng(12345).normal(size=(6, 2)))[0].T  # (2, 6)


def facet_normals(gen: np.ndarray):
    """Unit candidate facet normals of zonotopes with generators ``gen`` (..., 6, n).

    The normal of a 5-subset S is the vector orthogonal to its 5 generators (the generalised cross
    product up to scale), found as the solution of [g_S^T; v] a = e_6. Any direction gives a valid
    inequality of the zonotope (its support is computed from the same a), so an inaccurate normal
    of a near-degenerate subset can only loosen, never cut, the description.

    Returns (normals (..., C(n, 5), 6), valid (..., C(n, 5)) bool, rank_deficient (...,) bool)."""
    n = gen.shape[-1]
    if n < 5:
        raise ValueError(f"facet_normals: {n} generators cannot span R^6")
    rows = np.swapaxes(gen, -1, -2)[..., _subsets(n), :]  # (..., m, 5, 6)
    mat = np.empty(rows.shape[:-2] + (6, 6))
    mat[..., :5, :] = rows
    rhs = np.zeros(rows.shape[:-2] + (6, 1))
    rhs[..., 5, 0] = 1.0
    best, best_norm = None, None
    for v in _V:
        mat[..., 5, :] = v
        with np.errstate(all="ignore"):
            try:
                a = np.linalg.solve(mat, rhs)[..., 0]
            except np.linalg.LinAlgError:  # an exactly singular system somewhere: use cofactors
                a = _cofactors(rows)
        norm = np.linalg.norm(a, axis=-1)
        norm = np.where(np.isfinite(norm), norm, np.inf)
        if best is None:
            best, best_norm = a, norm
        else:
            take = norm < best_norm
            best[take] = a[take]
            best_norm = np.where(take, norm, best_norm)
    valid = np.isfinite(best_norm) & (best_norm > 0)
    a = np.where(valid[..., None], best, 0.0) / np.where(valid, best_norm, 1.0)[..., None]
    s = np.linalg.svd(gen, compute_uv=False)
    rank_def = s[..., -1] <= 1e4 * _EPS * np.maximum(s[..., 0], np.finfo(np.float64).tiny)
    if n < 6:
        rank_def = np.ones(gen.shape[:-2], bool)
    return a, valid, rank_def


def _cofactors(rows):
    """Generalised cross product of 5 vectors in R^6 by signed 5x5 minors: (..., 5, 6) -> (..., 6)."""
    minors = np.moveaxis(rows[..., _MINORS], -2, -3)  # (..., 6, 5, 5)
    return _SIGNS * np.linalg.det(minors)


def ray_metric(a, valid, gen, w, directions, *, with_distance: bool = False, per_direction: bool = False):
    """min_k max{s >= 0 : w + s E_k in Z} per zonotope, as ``rbmc.wrench.polytope_metric``.

    a (..., m, 6), valid (..., m), gen (..., 6, n), w (..., 6), directions (K, 6) -> (...,).
    With ``with_distance`` also return the facet-signed distance of w to the boundary (...,)
    (negative outside), which the search uses to climb out of infeasible stances. With
    ``per_direction`` the extents are returned per direction (..., K) instead of their minimum."""
    proj = a @ gen  # (..., m, n)
    hi = np.sum(np.maximum(proj, 0.0), axis=-1)
    lo = np.sum(np.minimum(proj, 0.0), axis=-1)
    scale = np.sum(np.linalg.norm(gen, axis=-2), axis=-1)
    tol = (64.0 * _EPS * np.maximum(scale, 1.0))[..., None]
    c = np.einsum("...mk,...k->...m", a, w)  # (..., m)
    upper = hi + tol - c  # >= 0 where w is below the facet
    lower = lo - tol - c  # <= 0 where w is above the opposite facet
    b = a @ directions.T  # (..., m, K)
    with np.errstate(divide="ignore", invalid="ignore"):
        pos = b > 0
        up = np.where(pos, upper[..., None], lower[..., None]) / b
        dn = np.where(pos, lower[..., None], upper[..., None]) / b
    zero = b == 0
    if np.any(zero):
        slab = ((upper >= 0) & (lower <= 0))[..., None]
        up = np.where(zero, np.where(slab, np.inf, -np.inf), up)
        dn = np.where(zero, np.where(slab, -np.inf, np.inf), dn)
    v = valid[..., None]
    s_hi = np.min(np.where(v, up, np.inf), axis=-2)  # (..., K)
    s_lo = np.maximum(np.max(np.where(v, dn, -np.inf), axis=-2), 0.0)
    ext = np.where(s_lo <= s_hi, s_hi, -np.inf)  # (..., K)
    if not per_direction:
        ext = np.min(ext, axis=-1)
    if not with_distance:
        return ext
    dist = np.min(np.where(valid, np.minimum(upper, -lower), np.inf), axis=-1)
    return ext, dist


def batch_metric(prob: StanceProblem, pair_idx: np.ndarray, *, chunk: int = 512, score: bool = False):
    """Stance metric of assignments given as pair indices (B, n_booms) -> (metric (B,), degenerate (B,)).

    ``degenerate`` marks stances whose generators do not span R^6 at some pose; their metric here
    is only an upper bound (use ``reported_metric`` for them). With ``score`` the first output is
    the search score instead, (B, n_poses * n_basis): the extents of every (pose, direction)
    sorted ascending (compare lexicographically: the metric first, then the next-worst
    direction, which lets the search cross the plateaus of a max-min objective); an infeasible
    (pose, direction) counts as -1e6 + the (negative) signed distance of that pose's wrench."""
    pair_idx = np.atleast_2d(np.asarray(pair_idx, dtype=np.int64))
    nk = prob.n_poses * prob.directions.shape[0]
    out = np.empty((pair_idx.shape[0], nk)) if score else np.empty(pair_idx.shape[0])
    deg = np.zeros(pair_idx.shape[0], bool)
    for s in range(0, pair_idx.shape[0], chunk):
        idx = pair_idx[s:s + chunk]
        gen = np.moveaxis(prob.g[:, :, idx] * prob.upper[idx], 2, 0)  # (b, P, 6, n_booms)
        a, valid, rank_def = facet_normals(gen)
        ext, dist = ray_metric(a, valid, gen, prob.wrenches[None], prob.directions, with_distance=True,
                               per_direction=True)  # (b, P, K), (b, P)
        if score:
            ext = np.where(np.isfinite(ext), ext, -1e6 + np.minimum(dist, 0.0)[..., None])
            out[s:s + chunk] = np.sort(ext.reshape(ext.shape[0], -1), axis=-1)
        else:
            out[s:s + chunk] = np.min(ext, axis=(-1, -2))
        deg[s:s + chunk] = np.any(rank_def, axis=-1)
    return out, deg


def reported_metric(robot, cave, task, assignment, upper) -> float:
    """The stance metric of one assignment by ``rbmc.wrench.stance_metric`` in float64.

    assignment: site per boom (n_booms,) int; upper: tension bound per boom, N (n_booms,)."""
    import jax
    import jax.numpy as jnp

    from rbmc.wrench import stance_metric
    from rbmc.wrench.zonotope import is_degenerate

    # The planner is host-side code: scope float64 to this call rather than flipping the global flag.
    with jax.enable_x64(True):
        sites = jnp.asarray(cave.positions[np.asarray(assignment)], jnp.float64)
        args = (jnp.asarray(robot.attachments, jnp.float64), sites, jnp.asarray(upper, jnp.float64),
                jnp.asarray(task.positions, jnp.float64), jnp.asarray(task.quats, jnp.float64),
                jnp.asarray(task.wrenches, jnp.float64), jnp.asarray(task.directions, jnp.float64))
        complete = robot.n_booms < 6
        if not complete:
            from rbmc.wrench import unit_wrenches

            for p in range(task.n_poses):
                g, _, _ = unit_wrenches(args[0], sites, args[3][p], args[4][p])
                if bool(is_degenerate(g * args[2][None, :])):
                    complete = True
                    break
        return float(stance_metric(*args, complete=complete))
