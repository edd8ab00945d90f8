"""Generalised cross products of all 5-subsets of n vectors in R^6, by Laplace expansion.

Written against an array namespace ``xp`` (``jax.numpy`` or ``numpy``) with the same operations
in the same order for both, so the Monte-Carlo kernels (JAX) and the host-side stance search
(numpy) share one construction (see ``rbmc.wrench.zonotope`` for why Laplace and not an SVD).
"""

from __future__ import annotations

import itertools
from functools import lru_cache

import jax.numpy as jnp
import numpy as np


@lru_cache(maxsize=None)
def subsets(n: int, k: int = 5) -> np.ndarray:
    """All k-subsets of range(n), shape (C(n, k), k) int32 (static index table)."""
    combos = list(itertools.combinations(range(n), k))
    return np.array(combos, dtype=np.int32).reshape(len(combos), k)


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


def cross5_all(m, xp=jnp):
    """Generalised cross products of every 5-subset of the rows of m (..., n, 6) -> (..., C(n, 5), 6),
    in the order of ``subsets(n)``; ``xp``: ``jax.numpy`` (default) or ``numpy``.

    Built from all minors level by level (constant-index row gathers and multiply-adds only, no LU).
    The batch is moved to the trailing axis so each gather copies contiguous rows: measured on 2 CPU
    cores this is ~37x faster than the same code under ``jax.vmap`` (whose batched gathers are scalar
    loops), which is why this kernel takes leading batch axes itself instead of being vmapped."""
    n = m.shape[-2]
    batch = m.shape[:-2]
    levels, five = _minor_tables(n)
    flat = xp.moveaxis(m.reshape((-1, n * 6)), 0, -1)  # (n * 6, B)
    if xp is np:
        flat = np.ascontiguousarray(flat)  # numpy's moveaxis is a view; row gathers want rows
    minors = flat
    for first, cols, sub in levels:
        acc = 0.0
        for j in range(cols.shape[1]):
            acc = acc + _ALTERNATING[j] * flat[first * 6 + cols[:, j]] * minors[sub[:, j]]
        minors = acc
    out = minors[five.reshape(-1)].reshape(five.shape + minors.shape[1:])  # (C, 6, B)
    out = out * xp.asarray(_ALTERNATING, m.dtype)[None, :, None]
    return xp.moveaxis(out, -1, 0).reshape(batch + five.shape)
