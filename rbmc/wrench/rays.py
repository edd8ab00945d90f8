"""Ray shooting through a zonotope's facet description: extents, the paper's stance metric, and
the exit facets the exact stance search turns into cuts. ``xp``: ``jax.numpy`` or ``numpy``.

Along the ray w + s e, facet j (lo_j <= a_j . x <= hi_j) allows s in an interval whose ends are
(hi_j + slack - c_j) / b_j and (lo_j - slack - c_j) / b_j (c = a . w, b = a . e; b_j = 0: all s
or none); the ray's feasible s are the intersection of these intervals over the valid facets.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp

from rbmc.wrench.zonotope import Facets, default_tol
from rbmc.precision import full_precision

__all__ = ["ray_extent", "polytope_metric", "ExitFacets", "exit_facets"]


def _intervals(f: Facets, c, b, xp):
    """The function slack -> per-facet ends (up, dn) of the s-interval allowed by each facet
    widened by ``slack``, (..., m): s <= up and s >= dn (+-inf for facets parallel to the ray)."""
    nonzero = b != 0
    safe_b = xp.where(nonzero, b, 1.0)

    def ends(slack):
        up = xp.where(b > 0, (f.hi + slack - c) / safe_b, (f.lo - slack - c) / safe_b)
        dn = xp.where(b > 0, (f.lo - slack - c) / safe_b, (f.hi + slack - c) / safe_b)
        inside_slab = (c <= f.hi + slack) & (c >= f.lo - slack)
        up = xp.where(nonzero, up, xp.where(inside_slab, xp.inf, -xp.inf))
        dn = xp.where(nonzero, dn, xp.where(inside_slab, -xp.inf, xp.inf))
        return up, dn

    return ends


def _reduce(f: Facets, up, dn, xp):
    return (xp.min(xp.where(f.valid, up, xp.inf), axis=-1),
            xp.max(xp.where(f.valid, dn, -xp.inf), axis=-1))


@full_precision
def ray_extent(f: Facets, w, direction, tol=None, *, widen_exit: bool = False, xp=jnp):
    """max{s >= 0 : w + s * direction in Z}, or -inf if no s >= 0 works; w, direction (..., 6) -> (...).

    Feasibility is decided with the tolerance ``tol`` (default ``default_tol``), so a wrench on the
    boundary counts as reachable; the extent is the exact exit point, or with ``widen_exit`` the
    exit of the tolerance-widened facets (what the stance search scores; larger by ~tol / |b|).
    Leading axes of f, w and direction broadcast (the search adds a direction axis to f and w)."""
    tol = default_tol(f, xp=xp) if tol is None else tol
    c = xp.einsum("...mk,...k->...m", f.normals, w)
    b = xp.einsum("...mk,...k->...m", f.normals, direction)
    tol = xp.asarray(tol)[..., None]
    ends = _intervals(f, c, b, xp)
    s_hi_tol, s_lo_tol = _reduce(f, *ends(tol), xp)
    s_hi = s_hi_tol if widen_exit else _reduce(f, *ends(0.0), xp)[0]
    feasible = xp.maximum(s_lo_tol, 0.0) <= s_hi_tol
    return xp.where(feasible, xp.maximum(s_hi, 0.0), -xp.inf)


@full_precision
def polytope_metric(f: Facets, w, directions, tol=None, *, xp=jnp):
    """The paper's stance metric at one pose: min_k max{kappa >= 0 : w + kappa E_k in Z}, (...).

    ``directions`` (n_basis, 6) are E_k = sigma_k B_k (see ``Task.directions``); -inf if the task
    wrench cannot be reached along some direction (the stance MILP would be infeasible)."""
    ext = [ray_extent(f, w, directions[k], tol, xp=xp) for k in range(directions.shape[0])]
    return xp.min(xp.stack(ext, axis=-1), axis=-1)


class ExitFacets(NamedTuple):
    """Where the ray w + s e leaves (and, if w is outside, enters) the tolerance-widened zonotope.

    extent: the widened extent, as ``ray_extent(..., widen_exit=True)`` (-inf if infeasible), (...).
    exit, entry: index into the 2m oriented facets [normals; -normals] of the facet bounding s
    from above / below, (...) int; exit_finite: some oriented facet bounds the ray from above, (...);
    feasible: some s >= 0 is allowed, (...)."""

    extent: jnp.ndarray
    exit: jnp.ndarray
    entry: jnp.ndarray
    exit_finite: jnp.ndarray
    feasible: jnp.ndarray


@full_precision
def exit_facets(f: Facets, w, direction, tol=None, *, xp=jnp) -> ExitFacets:
    """The facets that determine ``ray_extent(f, w, direction, tol, widen_exit=True)``; shapes as
    there. Each facet is split in its two orientations (a . x <= hi and -a . x <= -lo), so that the
    one bounding the ray from above has a . e > 0 (the exit) and from below a . e < 0 (the entry);
    ties go to the first oriented facet (the + orientations come first)."""
    tol = default_tol(f, xp=xp) if tol is None else tol
    c = xp.einsum("...mk,...k->...m", f.normals, w)
    b = xp.einsum("...mk,...k->...m", f.normals, direction)
    up, dn = _intervals(f, c, b, xp)(xp.asarray(tol)[..., None])
    s_hi, s_lo = _reduce(f, up, dn, xp)
    pos, neg = f.valid & (b > 0), f.valid & (b < 0)
    ups = xp.concatenate([xp.where(pos, up, xp.inf), xp.where(neg, up, xp.inf)], axis=-1)
    dns = xp.concatenate([xp.where(neg, dn, -xp.inf), xp.where(pos, dn, -xp.inf)], axis=-1)
    feasible = xp.maximum(s_lo, 0.0) <= s_hi
    return ExitFacets(xp.where(feasible, xp.maximum(s_hi, 0.0), -xp.inf), xp.argmin(ups, axis=-1),
                      xp.argmax(dns, axis=-1), xp.min(ups, axis=-1) < xp.inf, feasible)
