"""A faster facet description of the L-inf wrench space, for workspace grids.

``rbmc.wrench.facets`` takes each of the 6 C(n, 5) cofactors with ``jnp.linalg.det``; on a
9261-point grid that is 3.1e6 small LUs (about 2 s on 2 CPU cores). Here one SVD per pose does
the job. Write G = U S V^T (6 x n, full rank 6) and let N = V[:, 6:] (n x (n-6)) span the null
space of G. The facet normal a_S of a 5-subset S is the wrench with a^T g_i = 0 for i in S; its
"tension-space image" x = G^T a lies in the row space of G (x orthogonal to N) and vanishes on
S, so on the n-5 complementary indices c it is the generalised cross product of the rows
N[c] ((n-5) x (n-6)): for 8 booms a plain 3-D cross product of two 3-vectors. Then

    a_S = U S^-1 V1^T x,   a_S . g_i = x_i,   hi = sum max(0, x_i),   lo = sum min(0, x_i),

so membership needs no determinant at all. The output is the ``rbmc.wrench.Facets`` record
(same rows, in ``subsets(n)`` order, unit normals; a normal's sign may differ from
``rbmc.wrench.facets``, which swaps lo and hi and changes no test), so ``contains``,
``signed_distance``, ``ray_extent`` and ``polytope_metric`` apply unchanged.

Generators that do not span R^6 (rank test on the singular values) are flagged by
``fast_facets``'s second output; their rows are then not a complete description (the caller
decides; the workspace counts such poses as infeasible and reports them).
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from rbmc.wrench import Facets, subsets


def _complements(n: int) -> np.ndarray:
    """Complement of each 5-subset of range(n), (C(n, 5), n - 5) int32, ``subsets(n)`` order."""
    sub = subsets(n)
    return np.array([[i for i in range(n) if i not in set(s)] for s in sub], dtype=np.int32).reshape(len(sub), n - 5)


def _gen_cross(rows):
    """Generalised cross product of the k columns of rows (m, k + 1, k): (m, k + 1), orthogonal
    to every column."""
    k = rows.shape[-1]
    if k == 0:
        return jnp.ones(rows.shape[:-1], rows.dtype)
    if k == 1:
        return jnp.stack([rows[:, 1, 0], -rows[:, 0, 0]], axis=-1)
    if k == 2:
        return jnp.cross(rows[:, :, 0], rows[:, :, 1])
    keep = np.array([[r for r in range(k + 1) if r != j] for j in range(k + 1)])
    signs = jnp.asarray([(-1.0) ** j for j in range(k + 1)], rows.dtype)
    return signs * jnp.linalg.det(rows[:, keep, :])


def fast_facets(generators, rtol: float | None = None):
    """Facet description of Z = generators @ [0, 1]^n, for n >= 6 generators.

    Args:
      generators: (6, n) columns g_i, N / Nm (n_booms >= 6).
      rtol: relative singular-value threshold of the rank test (default 1e4 eps, as
        ``rbmc.wrench.is_degenerate``).
    Returns:
      (facets, degenerate): Facets with C(n, 5) rows; degenerate () bool, True when the
      generators do not span R^6 (then the rows are incomplete).
    """
    n = generators.shape[-1]
    if n < 6:
        raise ValueError(f"fast_facets: n_booms = {n}; need >= 6 generators to span R^6")
    dtype = generators.dtype
    eps = jnp.finfo(dtype).eps
    rtol = 1e4 * float(eps) if rtol is None else rtol
    u, s, vt = jnp.linalg.svd(generators, full_matrices=True)  # u (6,6), s (6,), vt (n,n)
    degenerate = s[-1] <= rtol * jnp.maximum(s[0], jnp.finfo(dtype).tiny)
    null = vt[6:].T  # (n, n-6)
    comp = _complements(n)  # (m, n-5)
    xc = _gen_cross(null[comp])  # (m, n-5)
    m = comp.shape[0]
    x = jnp.zeros((m, n), dtype).at[np.arange(m)[:, None], comp].set(xc)  # a_S . g_i, (m, n)
    s_safe = jnp.where(degenerate, 1.0, s)
    a = (x @ vt[:6].T / s_safe) @ u.T  # (m, 6)
    norm = jnp.linalg.norm(a, axis=-1)
    valid = (jnp.linalg.norm(xc, axis=-1) > 1e3 * eps) & (norm > jnp.finfo(dtype).tiny)
    inv = 1.0 / jnp.where(valid, norm, 1.0)
    a = a * inv[:, None]
    x = x * inv[:, None]
    hi = jnp.sum(jnp.maximum(x, 0.0), axis=-1)
    lo = jnp.sum(jnp.minimum(x, 0.0), axis=-1)
    scale = jnp.sum(jnp.linalg.norm(generators, axis=0))
    return Facets(a, lo, hi, valid, scale), degenerate
