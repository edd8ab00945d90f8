"""Small dense SPD solves, unrolled for JAX: the Newton systems of the tension planner
(``rbmc.plan.tension.ipm``, K x K with K <= 13) and of the shoulder-assisted boom margin
(``rbmc.wrench.shoulder``, 4 x 4). Unrolled, a vmapped solve becomes fused elementwise kernels
(no LAPACK calls, no host round-trips)."""

from __future__ import annotations

import jax.numpy as jnp


def cholesky_solve(M, rhs, floor):
    """Solve M X = rhs for SPD M (k, k) and rhs (k, r) by an unrolled Cholesky factorisation.

    Pivots are floored at floor * max diag(M) (plus tiny) so that a singular M (degenerate
    vertex, free direction) gives a large, finite, regularised step rather than NaN.
    """
    k = M.shape[0]
    if k == 0:
        return rhs
    tiny = jnp.finfo(M.dtype).tiny
    pmin = floor * jnp.max(jnp.abs(jnp.diagonal(M))) + tiny
    L = [[None] * k for _ in range(k)]
    for j in range(k):
        d = M[j, j] - sum((L[j][q] * L[j][q] for q in range(j)), jnp.zeros((), M.dtype))
        ljj = jnp.sqrt(jnp.maximum(d, pmin))
        L[j][j] = ljj
        inv = 1.0 / ljj
        for i in range(j + 1, k):
            L[i][j] = (M[i, j] - sum((L[i][q] * L[j][q] for q in range(j)), jnp.zeros((), M.dtype))) * inv
    y = [None] * k
    for i in range(k):
        y[i] = (rhs[i] - sum((L[i][q] * y[q] for q in range(i)), jnp.zeros_like(rhs[0]))) / L[i][i]
    x = [None] * k
    for i in reversed(range(k)):
        x[i] = (y[i] - sum((L[q][i] * x[q] for q in range(i + 1, k)), jnp.zeros_like(rhs[0]))) / L[i][i]
    return jnp.stack(x)
