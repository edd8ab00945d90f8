"""Small dense SPD solves, unrolled for JAX: the Newton systems of the tension planner
(``rbmc.plan.tension.ipm``, K x K with K <= 13) and of the shoulder-assisted boom margin
(``rbmc.wrench.shoulder``, 4 x 4). Unrolled, a vmapped solve becomes fused elementwise kernels
(no LAPACK calls, no host round-trips).

Two forms of the same arithmetic: ``cholesky_solve`` takes arrays; ``cholesky_factor`` and
``cholesky_apply`` take the matrix as nested Python lists of arrays (entry [i][j], only i >= j
read) and the right-hand side as a list, every entry an array of the batch shape, so that a
batched solve is elementwise on the batch and one factorisation serves several right-hand sides.
"""

from __future__ import annotations

import functools

import jax.numpy as jnp


def cholesky_factor(M, floor):
    """Lower Cholesky factor (nested lists, L[i][j] for j <= i) of the SPD matrix given by the
    nested lists M (k x k; M[i][j] read for j <= i only, each an array of the batch shape).

    Pivots are floored at floor * max |diag(M)| (plus tiny) so that a singular M (degenerate
    vertex, free direction) gives a large, finite, regularised step rather than NaN.
    """
    k = len(M)
    if k == 0:
        return []
    dtype = jnp.result_type(M[0][0])
    tiny = jnp.finfo(dtype).tiny
    pmin = floor * functools.reduce(jnp.maximum, [jnp.abs(M[j][j]) for j in range(k)]) + tiny
    L = [[None] * k for _ in range(k)]
    zero = jnp.zeros((), dtype)
    for j in range(k):
        d = M[j][j] - sum((L[j][q] * L[j][q] for q in range(j)), zero)
        ljj = jnp.sqrt(jnp.maximum(d, pmin))
        L[j][j] = ljj
        inv = 1.0 / ljj
        for i in range(j + 1, k):
            L[i][j] = (M[i][j] - sum((L[i][q] * L[j][q] for q in range(j)), zero)) * inv
    return L


def cholesky_apply(L, rhs):
    """Solve L L^T x = rhs for the factor of `cholesky_factor`; rhs and x are lists of k arrays
    (each of the batch shape, or of the batch shape plus trailing right-hand-side axes)."""
    k = len(L)
    y = [None] * k
    for i in range(k):
        y[i] = (rhs[i] - sum((L[i][q] * y[q] for q in range(i)), jnp.zeros_like(rhs[0]))) / L[i][i]
    x = [None] * k
    for i in reversed(range(k)):
        x[i] = (y[i] - sum((L[q][i] * x[q] for q in range(i + 1, k)), jnp.zeros_like(rhs[0]))) / L[i][i]
    return x


def cholesky_solve(M, rhs, floor):
    """Solve M X = rhs for SPD M (k, k) and rhs (k, r) by an unrolled Cholesky factorisation
    (`cholesky_factor`, pivot floor as there)."""
    k = M.shape[0]
    if k == 0:
        return rhs
    L = cholesky_factor([[M[i, j] for j in range(k)] for i in range(k)], floor)
    return jnp.stack(cholesky_apply(L, [rhs[i] for i in range(k)]))
