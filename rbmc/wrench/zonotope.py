"""Exact H-description of the L-inf wrench space of eq. (1) and the closed-form tests on it.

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

Every function takes leading batch axes itself (see ``_cross5_all`` for why this kernel is not
written for one stance and vmapped). Wrenches are (force; torque), N and Nm mixed as in the paper.
"""

from __future__ import annotations

import itertools
from functools import lru_cache
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

@lru_cache(maxsize=None)
def subsets(n: int, k: int = 5) -> np.ndarray:
    """All k-subsets of range(n), shape (C(n, k), k) int32 (static index table)."""
    combos = list(itertools.combinations(range(n), k))
    return np.array(combos, dtype=np.int32).reshape(len(combos), k)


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


@lru_cache(maxsize=None)
def _minor_tables(n: int):
    """Index tables for all k x k minors (k = 2..5) of an (n, 6) matrix by Laplace expansion along
    the first row: minor(R, C) = sum_j (-1)^j M[R[0], C[j]] minor(R[1:], C without C[j]).

    Level 1 is the matrix itself (flattened, index r * 6 + c). Returns, per level k >= 2,
    (first_row (N_k,), cols (N_k, k), sub (N_k, k)) and the level-5 index of each (5-subset, dropped
    column j) so that the cross product is a_S[j] = (-1)^j minor5[idx[S, j]]."""
    prev = {((r,), (c,)): r * 6 + c for r in range(n) for c in range(6)}
    levels = []
    for k in range(2, 6):
        rows = list(itertools.combinations(range(n), k))
        cols = list(itertools.combinations(range(6), k))
        index, first, colidx, sub = {}, [], [], []
        for R in rows:
            for C in cols:
                index[(R, C)] = len(first)
                first.append(R[0])
                colidx.append(C)
                sub.append([prev[(R[1:], C[:j] + C[j + 1:])] for j in range(k)])
        levels.append((np.array(first, np.int32), np.array(colidx, np.int32), np.array(sub, np.int32)))
        prev = index
    five = [[prev[(S, tuple(c for c in range(6) if c != j))] for j in range(6)]
            for S in itertools.combinations(range(n), 5)]
    return levels, np.array(five, np.int32)


_ALTERNATING = (1.0, -1.0, 1.0, -1.0, 1.0, -1.0)


def _cross5_all(m):
    """Generalised cross products of every 5-subset of the rows of m (..., n, 6) -> (..., C(n, 5), 6),
    in the order of ``subsets(n)``.

    Built from all minors level by level (constant-index row gathers and multiply-adds only, no LU).
    The batch is moved to the trailing axis so each gather copies contiguous rows: measured on 2 CPU
    cores this is ~37x faster than the same code under ``jax.vmap`` (whose batched gathers are scalar
    loops), which is why this kernel takes leading batch axes itself instead of being vmapped."""
    n = m.shape[-2]
    batch = m.shape[:-2]
    levels, five = _minor_tables(n)
    flat = jnp.moveaxis(m.reshape((-1, n * 6)), 0, -1)  # (n * 6, B)
    minors = flat
    for first, cols, sub in levels:
        acc = 0.0
        for j in range(cols.shape[1]):
            acc = acc + _ALTERNATING[j] * flat[first * 6 + cols[:, j]] * minors[sub[:, j]]
        minors = acc
    out = minors[five.reshape(-1)].reshape(five.shape + minors.shape[1:])  # (C, 6, B)
    out = out * jnp.asarray(_ALTERNATING, m.dtype)[None, :, None]
    return jnp.moveaxis(out, -1, 0).reshape(batch + five.shape)


def _rank_rtol(dtype) -> float:
    return float(1e4 * jnp.finfo(dtype).eps)


def is_degenerate(generators, rtol: float | None = None):
    """True when the generators (..., 6, n) do not span R^6 (relative singular-value test), (...,)."""
    rtol = _rank_rtol(generators.dtype) if rtol is None else rtol
    n = generators.shape[-1]
    if n < 6:
        return jnp.ones(generators.shape[:-2], bool)
    s = jnp.linalg.svd(generators, compute_uv=False)
    return s[..., -1] <= rtol * jnp.maximum(s[..., 0], jnp.finfo(generators.dtype).tiny)


def facets(generators, *, complete: bool = False, rtol: float | None = None) -> Facets:
    """Facet description of Z = generators @ [0, 1]^n, batched over leading axes.

    Args:
      generators: (..., 6, n) columns g_i (N / Nm). Zero columns (detached booms) are allowed.
      complete: also handle generators that do not span R^6 (static; see module docstring).
      rtol: relative singular-value threshold of the rank test used when ``complete``.
    Returns:
      Facets with m = C(n, 5) rows, or C(n + 6, 5) rows when ``complete``: normals (..., m, 6),
      lo, hi, valid (..., m), scale (...).
    """
    g = jnp.swapaxes(generators, -1, -2)  # (..., n, 6)
    n = g.shape[-2]
    dtype = g.dtype
    scale = jnp.sum(jnp.linalg.norm(g, axis=-1), axis=-1)
    if complete:
        u, s, _ = jnp.linalg.svd(generators, full_matrices=True)
        s_full = jnp.zeros(generators.shape[:-2] + (6,), dtype).at[..., : s.shape[-1]].set(s)
        rtol = _rank_rtol(dtype) if rtol is None else rtol
        tiny = jnp.finfo(dtype).tiny
        in_complement = s_full <= rtol * jnp.maximum(s_full[..., :1], tiny)
        comp = jnp.swapaxes(u * in_complement[..., None, :], -1, -2)  # rows: complement basis or zero
        ext = jnp.concatenate([g, comp], axis=-2)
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
    big = jnp.max(jnp.abs(ext), axis=-1, keepdims=True)
    unit = ext / jnp.where(big > 0, big, 1.0)
    row_norm = jnp.linalg.norm(unit, axis=-1, keepdims=True)
    unit = unit / jnp.where(row_norm > 0, row_norm, 1.0)
    a = _cross5_all(unit)  # (..., m, 6), rows in the order of subsets(n) (or subsets(n + 6))
    norm = jnp.linalg.norm(a, axis=-1)
    # |a_S| is the 5-volume spanned by five unit rows (<= 1; exactly 0 with a zero row): a facet
    # is valid when it is well above the rounding of the minors (the same relative test as
    # |a_S(g)| > 1e3 eps prod |g_i| on the unscaled rows).
    valid = norm > 1e3 * jnp.finfo(dtype).eps
    a = a / jnp.where(valid, norm, 1.0)[..., None]
    proj = jnp.einsum("...mk,...nk->...mn", a, g)  # only real generators contribute to the support
    hi = jnp.sum(jnp.maximum(proj, 0.0), axis=-1)
    lo = jnp.sum(jnp.minimum(proj, 0.0), axis=-1)
    return Facets(a, lo, hi, valid, scale)


def signed_distance(f: Facets, w):
    """Facet-signed distance of wrench w (..., 6) to the boundary of Z, (...).

    Inside Z this is the exact Euclidean distance to the boundary (the radius of the largest ball
    about w inside Z); outside it is minus the largest facet violation, a lower bound on the
    distance to Z. A zonotope without interior gives <= 0 everywhere."""
    c = jnp.einsum("...mk,...k->...m", f.normals, w)
    slack = jnp.minimum(f.hi - c, c - f.lo)
    return jnp.min(jnp.where(f.valid, slack, jnp.inf), axis=-1)


def default_tol(f: Facets):
    """Membership tolerance, N: 64 machine epsilons of the wrench-space size."""
    return 64.0 * jnp.finfo(f.normals.dtype).eps * jnp.maximum(f.scale, 1.0)


def contains(f: Facets, w, tol=None):
    """True iff w (..., 6) lies in Z, to ``tol`` (default ``default_tol``), (...)."""
    tol = default_tol(f) if tol is None else tol
    return signed_distance(f, w) >= -tol


def ray_extent(f: Facets, w, direction, tol=None):
    """max{s >= 0 : w + s * direction in Z}, or -inf if no s >= 0 works; w, direction (..., 6) -> (...).

    Ray shooting through the facet description: each facet bounds s to an interval; the answer
    is the upper end of their intersection with [0, inf)."""
    tol = default_tol(f) if tol is None else tol
    c = jnp.einsum("...mk,...k->...m", f.normals, w)
    b = jnp.einsum("...mk,...k->...m", f.normals, direction)
    tol = jnp.asarray(tol)[..., None]
    nonzero = b != 0
    safe_b = jnp.where(nonzero, b, 1.0)

    def bounds(slack):  # interval of s allowed by each facet, with the facet widened by ``slack``
        up = jnp.where(b > 0, (f.hi + slack - c) / safe_b, (f.lo - slack - c) / safe_b)
        dn = jnp.where(b > 0, (f.lo - slack - c) / safe_b, (f.hi + slack - c) / safe_b)
        inside_slab = (c <= f.hi + slack) & (c >= f.lo - slack)
        up = jnp.where(nonzero, up, jnp.where(inside_slab, jnp.inf, -jnp.inf))
        dn = jnp.where(nonzero, dn, jnp.where(inside_slab, -jnp.inf, jnp.inf))
        return (jnp.min(jnp.where(f.valid, up, jnp.inf), axis=-1),
                jnp.max(jnp.where(f.valid, dn, -jnp.inf), axis=-1))

    # Feasibility is decided with the tolerance (so a wrench on the boundary counts as reachable);
    # the extent itself is the exact exit point.
    s_hi_tol, s_lo_tol = bounds(tol)
    s_hi, _ = bounds(0.0)
    feasible = jnp.maximum(s_lo_tol, 0.0) <= s_hi_tol
    return jnp.where(feasible, jnp.maximum(s_hi, 0.0), -jnp.inf)


def polytope_metric(f: Facets, w, directions, tol=None):
    """The paper's stance metric at one pose: min_k max{kappa >= 0 : w + kappa E_k in Z}, (...).

    ``directions`` (n_basis, 6) are E_k = sigma_k B_k (see ``Task.directions``); -inf if the task
    wrench cannot be reached along some direction (the stance MILP would be infeasible)."""
    ext = [ray_extent(f, w, directions[k], tol) for k in range(directions.shape[0])]
    return jnp.min(jnp.stack(ext, axis=-1), axis=-1)
