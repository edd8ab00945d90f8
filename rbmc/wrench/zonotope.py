"""Exact H-description of the L-inf wrench space of eq. (1): facets, the rank test, the tolerance,
membership and signed distance; one implementation for JAX and numpy callers.

With generators g_i = u_i [d_i; r_i x d_i] (u_i = t_max q_i the tension bound of boom i), the wrench
space is the zonotope Z = {sum_i t_i g_i : 0 <= t_i <= 1}. Every facet normal of a full-dimensional
zonotope in R^6 is orthogonal to 5 of its generators, so the normals a_S of all 5-subsets S
(generalised cross products: signed 5x5 cofactors) give

    Z = {w : lo(a_S) <= a_S . w <= hi(a_S) for all S},
    hi(a) = sum_i max(0, a . g_i),   lo(a) = sum_i min(0, a . g_i).

Any direction a yields a *valid* inequality (hi is the support function), so near-degenerate
subsets never make a contained wrench look outside; the 5-subsets just make the description
complete. When the generators do not span R^6 (fewer than 6 booms attached, coplanar geometry)
Z has no interior and the 5-subsets miss the facets inside its span; ``facets(..., complete=True)``
then adds the orthonormal complement of the span (from an SVD) to the generator set, so that the
subsets of (r - 1) generators plus the (6 - r) complement vectors give the relative facets and the
complement vectors themselves the equalities. It costs C(n + 6, 5) instead of C(n, 5) subsets;
use ``is_degenerate`` to pick the few instances that need it.

One construction for every caller. Each function takes ``xp``, the array namespace: ``jax.numpy``
(default: the Monte-Carlo kernels, the workspace, the reported stance metric) or ``numpy`` (the
host-side stance search, which evaluates thousands of candidate stances of changing batch shape
and must not pay JAX compile times). Both run the same operations in the same order
(``tests/wrench/test_geometry_xp.py`` holds them equal to 1e-12).

Why Laplace minors and not an SVD: the cofactors come from all k x k minors built level by level
(``rbmc.wrench.minors``: constant-index gathers and multiply-adds, no LAPACK call). The
alternative (one SVD per pose; the normal of S from the null space of G restricted to the other
n - 5 generators; what the workspace used before) was measured by ``experiments/bench_geometry.py``
(results/bench/geometry-cpu.json; 8 generators, membership with signed distance). On the shared
2-core CPU (load ~10) the SVD was 1.5-2.7x faster (batches of 1024 and 16384, float32 and float64);
the minors were as accurate or more (max relative error of the distance against float64: float32
2e-6-1.2e-5 vs 1.3e-5-1.4e-5, float64 9e-15-1.8e-14 vs 2e-14-1e-13; the SVD divides by the singular
values, so its error grows as the stance nears degeneracy). The minors are kept, at that CPU cost
to the workspace grids, because (a) the Monte-Carlo evaluator's decisions and records are defined
by them and must not change, (b) they are the one construction that runs unchanged under numpy for
the stance search (~1.5x faster there than its former LU-based normals), and (c) they need no
per-instance LAPACK call on a GPU (the GPU measurement: results/bench/geometry-<device>.json).
Both constructions give the same facets.

Every function takes leading batch axes itself (see ``rbmc.wrench.minors.cross5_all`` for why this
kernel is not written for one stance and vmapped). Wrenches are (force; torque), N and Nm mixed as
in the paper.
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp

from rbmc.wrench.minors import cross5_all, subsets
from rbmc.precision import full_precision

__all__ = ["Facets", "facets", "is_degenerate", "rank_rtol", "default_tol", "signed_distance", "contains", "subsets"]

#: Membership tolerance in machine epsilons of the wrench-space size (``default_tol``).
TOL_EPS = 64.0
#: Relative singular-value threshold of the rank test in machine epsilons (``is_degenerate``).
RANK_EPS = 1e4
#: A facet normal is valid when |a_S| of the unit rows exceeds this many machine epsilons.
VALID_EPS = 1e3


class Facets(NamedTuple):
    """H-description of a zonotope: lo <= normals @ w <= hi on rows where ``valid``.

    normals: unit facet normals (n_facets, 6); lo, hi: (n_facets,); valid: bool (n_facets,).
    scale: sum of generator norms (a size for tolerances), ().
    """

    normals: jnp.ndarray
    lo: jnp.ndarray
    hi: jnp.ndarray
    valid: jnp.ndarray
    scale: jnp.ndarray


def rank_rtol(dtype) -> float:
    """Default relative singular-value threshold of the rank test: 1e4 machine epsilons of dtype."""
    return float(RANK_EPS * jnp.finfo(dtype).eps)


def is_degenerate(generators, rtol: float | None = None, *, xp=jnp):
    """True when the generators (..., 6, n) do not span R^6 (relative singular-value test), (...,)."""
    rtol = rank_rtol(generators.dtype) if rtol is None else rtol
    n = generators.shape[-1]
    if n < 6:
        return xp.ones(generators.shape[:-2], bool)
    s = xp.linalg.svd(generators, compute_uv=False)
    return s[..., -1] <= rtol * xp.maximum(s[..., 0], xp.finfo(generators.dtype).tiny)


@full_precision
def facets(generators, *, complete: bool = False, rtol: float | None = None, xp=jnp) -> Facets:
    """Facet description of Z = generators @ [0, 1]^n, batched over leading axes.

    Args:
      generators: (..., 6, n) columns g_i (N / Nm). Zero columns (detached booms) are allowed.
      complete: also handle generators that do not span R^6 (static; see module docstring).
      rtol: relative singular-value threshold of the rank test used when ``complete``.
      xp: array namespace, ``jax.numpy`` (default) or ``numpy``.
    Returns:
      Facets with m = C(n, 5) rows, or C(n + 6, 5) rows when ``complete``: normals (..., m, 6),
      lo, hi, valid (..., m), scale (...).
    """
    g = xp.swapaxes(generators, -1, -2)  # (..., n, 6)
    n = g.shape[-2]
    dtype = g.dtype
    scale = xp.sum(xp.linalg.norm(g, axis=-1), axis=-1)
    if complete:
        u, s, _ = xp.linalg.svd(generators, full_matrices=True)
        if s.shape[-1] < 6:  # fewer than 6 generators: the missing singular values are zero
            s = xp.concatenate([s, xp.zeros(s.shape[:-1] + (6 - s.shape[-1],), dtype)], axis=-1)
        rtol = rank_rtol(dtype) if rtol is None else rtol
        tiny = xp.finfo(dtype).tiny
        in_complement = s <= rtol * xp.maximum(s[..., :1], tiny)
        comp = xp.swapaxes(u * in_complement[..., None, :], -1, -2)  # rows: complement basis or zero
        ext = xp.concatenate([g, comp], axis=-2)
    else:
        if n < 5:
            raise ValueError(f"facets: {n} generators cannot span R^6; use complete=True")
        ext = g
    # The cross products are taken of the *unit* generators: a_S is positively homogeneous in
    # each row (a_S(c_1 g_1, ..) = c_1 .. c_5 a_S(g)), so the facet directions are the same, but
    # a product of five tension bounds (1e6 N each: 1e30, squared 1e60) no longer overflows float32
    # in the norm below, nor do 1e-6 N bounds underflow (a zero-length normal read as a facet
    # 0 <= 0 . w <= 0, or every facet invalid, called far-outside wrenches inside). Zero rows
    # (detached booms, unused complement slots) stay zero. Dividing by the largest entry first
    # keeps the row norm itself from overflowing (float32 squares overflow above 1.8e19).
    big = xp.max(xp.abs(ext), axis=-1, keepdims=True)
    unit = ext / xp.where(big > 0, big, 1.0)
    row_norm = xp.linalg.norm(unit, axis=-1, keepdims=True)
    unit = unit / xp.where(row_norm > 0, row_norm, 1.0)
    a = cross5_all(unit, xp)  # (..., m, 6), rows in the order of subsets(n) (or subsets(n + 6))
    norm = xp.linalg.norm(a, axis=-1)
    # |a_S| is the 5-volume spanned by five unit rows (<= 1; exactly 0 with a zero row): a facet
    # is valid when it is well above the rounding of the minors (the same relative test as
    # |a_S(g)| > 1e3 eps prod |g_i| on the unscaled rows).
    valid = norm > VALID_EPS * xp.finfo(dtype).eps
    a = a / xp.where(valid, norm, 1.0)[..., None]
    proj = xp.einsum("...mk,...nk->...mn", a, g)  # only real generators contribute to the support
    hi = xp.sum(xp.maximum(proj, 0.0), axis=-1)
    lo = xp.sum(xp.minimum(proj, 0.0), axis=-1)
    return Facets(a, lo, hi, valid, scale)


@full_precision
def signed_distance(f: Facets, w, *, xp=jnp):
    """Facet-signed distance of wrench w (..., 6) to the boundary of Z, (...).

    Inside Z this is the exact Euclidean distance to the boundary (the radius of the largest ball
    about w inside Z); outside it is minus the largest facet violation, a lower bound on the
    distance to Z. A zonotope without interior gives <= 0 everywhere."""
    c = xp.einsum("...mk,...k->...m", f.normals, w)
    slack = xp.minimum(f.hi - c, c - f.lo)
    return xp.min(xp.where(f.valid, slack, xp.inf), axis=-1)


def default_tol(f: Facets, *, xp=jnp):
    """Membership tolerance, N: ``TOL_EPS`` (64) machine epsilons of the wrench-space size, (...)."""
    return TOL_EPS * xp.finfo(f.normals.dtype).eps * xp.maximum(f.scale, 1.0)


@full_precision
def contains(f: Facets, w, tol=None, *, xp=jnp):
    """True iff w (..., 6) lies in Z, to ``tol`` (default ``default_tol``), (...)."""
    tol = default_tol(f, xp=xp) if tol is None else tol
    return signed_distance(f, w, xp=xp) >= -tol
