"""Stance metric of many assignments at once.

``batch_metric`` evaluates ``rbmc.wrench.stance_metric``'s geometry (the same ``rbmc.wrench``
functions, run with ``xp=numpy``) batched over assignments, for the search code (heuristic and
exact branch-and-bound), which evaluates thousands of candidate stances and must not pay JAX
compile times per shape. ``reported_metric`` is what every ``StancePlan`` carries: the library's
own ``rbmc.wrench.stance_metric`` (JAX) in float64, so all planners are scored by one
implementation.
"""

from __future__ import annotations

import numpy as np

from rbmc.plan.stance.problem import StanceProblem
from rbmc.wrench.rays import ray_extent
from rbmc.wrench.zonotope import default_tol, facets, is_degenerate, signed_distance


def search_geometry(gen: np.ndarray):
    """Facets (numpy, float64) and rank flags of the zonotopes with generators ``gen`` (..., 6, n):
    (``rbmc.wrench.Facets`` batched over (...), rank_deficient (...,) bool)."""
    gen = np.asarray(gen, np.float64)
    if gen.shape[-1] < 5:
        raise ValueError(f"search_geometry: {gen.shape[-1]} generators cannot span R^6")
    with np.errstate(invalid="ignore", divide="ignore"):
        return facets(gen, xp=np), is_degenerate(gen, xp=np)


def direction_axis(f):
    """Facets (..., m, ...) with an axis inserted before the facets, to broadcast over directions."""
    return type(f)(f.normals[..., None, :, :], f.lo[..., None, :], f.hi[..., None, :], f.valid[..., None, :],
                   f.scale[..., None])


def ray_metric(f, w, directions, *, with_distance: bool = False, per_direction: bool = False):
    """min_k of the tolerance-widened extents max{s >= 0 : w + s E_k in Z} per zonotope
    (``rbmc.wrench.ray_extent(..., widen_exit=True)``, numpy).

    f: Facets batched over (...); w (..., 6); directions (K, 6) -> (...,). With ``with_distance``
    also return the facet-signed distance of w to the boundary plus the tolerance (...,) (negative
    outside), which the search uses to climb out of infeasible stances. With ``per_direction`` the
    extents are returned per direction (..., K) instead of their minimum."""
    tol = default_tol(f, xp=np)
    with np.errstate(invalid="ignore", divide="ignore"):
        ext = ray_extent(direction_axis(f), w[..., None, :], directions, tol[..., None], widen_exit=True, xp=np)  # (..., K)
    if not per_direction:
        ext = np.min(ext, axis=-1)
    if not with_distance:
        return ext
    return ext, signed_distance(f, w, xp=np) + tol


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
        f, rank_def = search_geometry(gen)
        ext, dist = ray_metric(f, prob.wrenches[None], prob.directions, with_distance=True,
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


def reported_metrics(robot, cave, task, assignments, uppers) -> np.ndarray:
    """``reported_metric`` of many assignments in one batched call (k,): the same
    ``rbmc.wrench.stance_metric`` in float64, over a leading stance axis (one JAX dispatch per
    operation for all k, not k; e.g. a top-K plan's candidates). Values agree with
    ``reported_metric``'s to rounding (a batched reduction may sum in another order).

    assignments: site per boom (k, n_booms) int; uppers: tension bounds, N (k, n_booms)."""
    import jax
    import jax.numpy as jnp

    from rbmc.wrench import stance_metric, unit_wrenches

    assignments = np.asarray(assignments, np.int64).reshape(-1, robot.n_booms)
    out = np.empty(assignments.shape[0])
    if not out.size:
        return out
    with jax.enable_x64(True):
        sites = jnp.asarray(cave.positions[assignments], jnp.float64)  # (k, n, 3)
        upper = jnp.asarray(np.asarray(uppers, float).reshape(assignments.shape), jnp.float64)
        att = jnp.asarray(robot.attachments, jnp.float64)
        pose = (jnp.asarray(task.positions, jnp.float64), jnp.asarray(task.quats, jnp.float64))
        rest = (jnp.asarray(task.wrenches, jnp.float64), jnp.asarray(task.directions, jnp.float64))
        if robot.n_booms < 6:
            complete = np.ones(out.size, bool)
        else:  # as reported_metric: the complete construction for stances degenerate at some pose
            g, _, _ = unit_wrenches(att, sites[:, None], *pose)  # (k, P, 6, n)
            complete = np.asarray(is_degenerate(g * upper[:, None, None, :])).any(axis=-1)
        for flag in (False, True):
            idx = np.flatnonzero(complete == flag)
            if idx.size:
                out[idx] = np.asarray(stance_metric(att, sites[idx], upper[idx], *pose, *rest, complete=flag))
    return out
