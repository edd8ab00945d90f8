"""The zonotope membership test of the Monte-Carlo kernels in one pass per 5-subset (JAX only).

``facets`` + ``signed_distance`` (``rbmc.wrench.zonotope``) build every level of minors of every
row set, then all C(n, 5) normals, supports and slacks as (batch, facets, ...) arrays: on a GPU
that is memory-bound (the normals alone are batch x 56 x 6 values, the minors ~3000 per trial).
``check`` computes the same quantities facet by facet in a ``fori_loop`` over the subsets: the
five rows of subset S are gathered, their generalised cross product a_S is expanded with the
same Laplace recursion in the same order as ``rbmc.wrench.minors.cross5_all`` (the minors are
bitwise the same), normalised, and the slack min(hi - a.w, a.w - lo) is folded into a running
minimum. Nothing larger than (batch,) per facet is materialised; the trailing batch axis keeps
every row contiguous.

Exactness. Only the order of a few short sums differs from the reference (the norm of a_S, the
eight support dot products, hi, lo, a.w), so each facet's slack agrees with the reference's to a
few ulps of (scale + |w|). A trial's decision (``inside``: margin >= -tol, the reference's
``default_tol``) can differ from the reference's only where some facet's slack lies within its
error band of -tol, or a facet's |a_S| lies near the validity threshold. Those trials are
flagged with a band far wider than the rounding (``BAND_EPS`` machine epsilons of
(scale + |w|) / |a_S|; the 1 / |a_S| covers minors rounded differently, e.g. by FMA contraction
on a GPU) and recomputed by the reference ``facets`` + ``signed_distance`` + ``contains``, in
compacted pieces of fixed size. So ``inside`` equals ``contains(facets(g), w)`` on every trial,
and ``margin`` equals ``signed_distance(facets(g), w)`` bitwise on the recomputed trials and to a
few ulps of (scale + |w|) on the others (tests/wrench/test_check.py). One caveat, the reference's
own: XLA's rounding of ``facets`` varies with the batch shape at the 1e-16 relative level, so a
trial within that of the tolerance edge may be decided either way by the reference itself,
depending on the chunk it is evaluated in; here such trials are decided by the reference on a
batch of ``piece`` rows.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from rbmc.wrench.minors import subsets
from rbmc.wrench.zonotope import TOL_EPS, VALID_EPS, contains, facets, signed_distance
from rbmc.precision import full_precision

__all__ = ["Check", "check", "fused_distance", "BAND_EPS"]

#: Half-width of the re-check band around the decision threshold, in machine epsilons of
#: (scale + |w|): BAND_EPS + MINOR_EPS / |a_S| for facet S (the measured disagreement with the
#: reference is below 1 eps; MINOR_EPS / |a_S| covers minors rounded differently by a backend).
BAND_EPS = 256.0
MINOR_EPS = 16.0

_ALTERNATING = (1.0, -1.0, 1.0, -1.0, 1.0, -1.0)


class Check(NamedTuple):
    """Membership of w in Z = generators @ [0, 1]^n, batched over leading axes (...).

    margin: signed distance (``rbmc.wrench.signed_distance`` of ``facets``), N / Nm;
    inside: bool, equal to ``contains(facets(generators), w)``;
    recomputed: bool, the trial was flagged near a decision and decided by the reference path.
    """

    margin: jax.Array
    inside: jax.Array
    recomputed: jax.Array


def _cross(rows):
    """Generalised cross product of five rows (rows[r][c]: (B,) arrays) -> six (B,) arrays: the
    minors of rows 4, 3..4, .., 0..4 by expansion along their first row, with the same products
    and sums in the same order as ``cross5_all`` (so the values are bitwise its own). Written on
    (B,) rows, not with index gathers: XLA fuses the whole expansion into one loop (gathers made
    it ~3x slower on the CPU)."""
    memo = {}

    def minor(i, cols):
        if i == 4:
            return rows[4][cols[0]]
        if (i, cols) not in memo:
            acc = 0.0
            for j in range(len(cols)):
                acc = acc + _ALTERNATING[j] * rows[i][cols[j]] * minor(i + 1, cols[:j] + cols[j + 1:])
            memo[(i, cols)] = acc
        return memo[(i, cols)]

    return [_ALTERNATING[j] * minor(0, tuple(c for c in range(6) if c != j)) for j in range(6)]


def _dot6(a, b):
    """sum_k a[k] b[k] over the leading axis of length 6, in order, (...)."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3] + a[4] * b[4] + a[5] * b[5]


def _prepare(generators, w):
    """Flattened inputs: generator rows g (B, n, 6), unit rows, w (B, 6), scale and tol (B,)."""
    n = generators.shape[-1]
    if generators.shape[-2] != 6 or n < 5:
        raise ValueError(f"check: generators must be (..., 6, n >= 5), got {generators.shape}")
    g = jnp.swapaxes(generators, -1, -2).reshape((-1, n, 6))
    w = jnp.broadcast_to(w, generators.shape[:-2] + (6,)).reshape((-1, 6)).astype(g.dtype)
    # The same scaling as ``facets``: unit rows, zero rows stay zero.
    big = jnp.max(jnp.abs(g), axis=-1, keepdims=True)
    unit = g / jnp.where(big > 0, big, 1.0)
    row_norm = jnp.linalg.norm(unit, axis=-1, keepdims=True)
    unit = unit / jnp.where(row_norm > 0, row_norm, 1.0)
    scale = jnp.sum(jnp.linalg.norm(g, axis=-1), axis=-1)
    tol = TOL_EPS * jnp.finfo(g.dtype).eps * jnp.maximum(scale, 1.0)
    return g, unit, w, scale, tol


def fused_distance(generators, w):
    """Signed distance of w (..., 6) to Z = generators (..., 6, n) @ [0, 1]^n without materialising
    the facets, and the trials whose decision may differ from the reference's.

    Returns (margin (...), near (...) bool): margin as ``signed_distance(facets(generators), w)``
    to a few ulps of (scale + |w|); near: no facet is violated beyond its band, and some valid
    facet's slack lies within its band (``BAND_EPS``, ``MINOR_EPS``) of -tol or some |a_S| within
    BAND_EPS eps of the validity threshold."""
    lead = generators.shape[:-2]
    g, unit, w, scale, tol = _prepare(generators, w)
    n, dtype = g.shape[-2], g.dtype
    eps = jnp.finfo(dtype).eps
    thr = VALID_EPS * eps
    ut = jnp.moveaxis(unit, 0, -1)  # (n, 6, B): every row of the batch contiguous
    gt = jnp.moveaxis(g, 0, -1)  # (n, 6, B)
    wt = jnp.moveaxis(w, 0, -1)  # (6, B)
    size = scale + jnp.linalg.norm(w, axis=-1)  # (B,)
    table = jnp.asarray(subsets(n))

    def facet(i, carry):
        best, near, out = carry
        rows = ut[table[i]]  # (5, 6, B)
        a = _cross([[rows[r, c] for c in range(6)] for r in range(5)])
        norm = jnp.sqrt(_dot6(a, a))
        valid = norm > thr
        a = [x / jnp.where(valid, norm, 1.0) for x in a]
        hi = lo = 0.0
        for k in range(n):
            p = _dot6(a, gt[k])  # a . g_k
            hi = hi + jnp.maximum(p, 0.0)
            lo = lo + jnp.minimum(p, 0.0)
        c = _dot6(a, wt)
        slack = jnp.minimum(hi - c, c - lo)
        band = eps * size * (BAND_EPS + MINOR_EPS / jnp.where(valid, norm, 1.0))
        edge = jnp.abs(norm - thr) <= BAND_EPS * eps  # validity may differ from the reference's
        near = near | (valid & (jnp.abs(slack + tol) <= band)) | ((norm > 0) & edge)
        out = out | (valid & ~edge & (slack < -tol - band))  # violated beyond any rounding: outside
        return jnp.minimum(best, jnp.where(valid, slack, jnp.inf)), near, out

    start = (jnp.full(scale.shape, jnp.inf, dtype), jnp.zeros(scale.shape, bool), jnp.zeros(scale.shape, bool))
    best, near, out = jax.lax.fori_loop(0, table.shape[0], facet, start)
    return best.reshape(lead), (near & ~out).reshape(lead)


@full_precision
def check(generators, w, *, piece: int | None = None) -> Check:
    """Exact membership of w (..., 6) in Z = generators (..., 6, n) @ [0, 1]^n (see module docstring).

    piece: trials recomputed by the reference path per step (static; default max(256, B / 128),
    at most B); a while loop takes as many steps as the flagged trials need (none, usually)."""
    lead = generators.shape[:-2]
    margin, near = fused_distance(generators, w)
    g, _, wf, _, tol = _prepare(generators, w)
    margin, near = margin.reshape(-1), near.reshape(-1)
    inside = margin >= -tol
    b = margin.shape[0]
    if b == 0:
        return Check(margin.reshape(lead), inside.reshape(lead), near.reshape(lead))
    piece = min(b, max(256, b // 128) if piece is None else int(piece))
    gens = jnp.swapaxes(g, -1, -2)  # (B, 6, n)

    def step(state):
        todo, margin, inside = state
        idx = jnp.nonzero(todo, size=piece, fill_value=b)[0]
        take = jnp.minimum(idx, b - 1)
        f = facets(gens[take])
        margin = margin.at[idx].set(signed_distance(f, wf[take]), mode="drop")
        inside = inside.at[idx].set(contains(f, wf[take]), mode="drop")
        return todo.at[idx].set(False, mode="drop"), margin, inside

    _, margin, inside = jax.lax.while_loop(lambda s: jnp.any(s[0]), step, (near, margin, inside))
    return Check(margin.reshape(lead), inside.reshape(lead), near.reshape(lead))
