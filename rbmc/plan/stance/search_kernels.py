"""Compiled inner loops of the exact stance search (``bnb.py``), with numba.

The search bounds every (partial assignment, candidate site) tuple by a min over cuts of sums of
per-pair coefficients. In numpy each step was a pass over an (items, candidates, cuts) block and a
temporary per pass; here each is one loop that reads the coefficients once, stops bounding a
tuple at the first cut that prunes it, and writes one value per tuple (or per item). The loops over items run in
parallel (``prange``); every output slot belongs to one item or survivor, so the result does not
depend on the thread count or schedule.

Each function computes exactly what the numpy expression in its docstring computes, with the same
floating-point operations in the same order (tests/plan/test_search_kernels.py compares them bit
for bit), so the search's nodes, cuts and optimum are those of the numpy formulation.

Measured (2-core CPU, one process alone): the five seeded 50-site hold caves are proven optimal
in 11.5-24.7 s, local search included, against 28-63 s with the numpy passes, 2-3x less, with the
same node counts (results/bench/stance-relaxation.json against stance-relaxation-before.json).

This module is imported by ``bnb.branch_and_bound`` when a search starts, not with the package:
numba's import and cache load (a fraction of a second) are paid only by a process that searches,
and a GPU host that only evaluates needs no numba. The first call after an install compiles the
loops (~5 s on the 2-core machine) into numba's on-disk cache (``cache=True``).
"""

from __future__ import annotations

import numba
import numpy as np
from numba import prange

_JIT = dict(parallel=True, cache=True, boundscheck=False)


@numba.njit(cache=True, boundscheck=False, inline="always")
def _running_min(bt, C, i, s, lo, hi, v, target):
    """min(v, min over q in [lo, hi) of bt[i, q] + C[s, q]), stopping once it is <= target."""
    for q in range(lo, hi):
        x = bt[i, q] + C[s, q]
        if x < v:
            v = x
        if v <= target:
            break
    return v


@numba.njit(**_JIT)
def level_bounds(bt, C, cs, used, target, k1, pin):
    """Bounds of placing each candidate on each item, where they beat ``target``.

    bt (N, H): the items' bounds on the H hot cuts before this level's boom is placed; C (c, H):
    the level's candidates' coefficients on them; cs (c,) int: the candidates' sites; used
    (N, n_sites) bool: the items' used sites; k1: cuts tried first; pin: then try the item's
    tightest cut among the rest. Returns out (N, c):

        v = (bt[:, None, :] + C[None, :, :]).min(-1);  out = where(used[:, cs] | (v <= target), -inf, v)

    A tuple stops being bounded at the first cut that brings it to target or below (cuts in the
    order 0..k1-1, the pin, k1..H-1): only pruned tuples stop early, so every kept value is the
    full minimum.
    """
    N, H = bt.shape
    c = C.shape[0]
    out = np.empty((N, c))
    for i in prange(N):
        pc = -1
        if pin and H > k1:
            pc = k1
            pv = bt[i, k1]
            for q in range(k1 + 1, H):
                if bt[i, q] < pv:
                    pv = bt[i, q]
                    pc = q
        for s in range(c):
            if used[i, cs[s]]:
                out[i, s] = -np.inf
                continue
            v = _running_min(bt, C, i, s, 0, min(k1, H), np.inf, target)
            if v > target and pc >= 0:
                v = _running_min(bt, C, i, s, pc, pc + 1, v, target)
            if v > target:
                v = _running_min(bt, C, i, s, k1, H, v, target)
            out[i, s] = v if v > target else -np.inf
    return out


@numba.njit(**_JIT)
def advance(bt, C, ti, si, cs, used, s1, v1, v2, D):
    """The survivors' bounds on the hot cuts before the next level's boom is placed:

        bt[ti] + C[si] - where(used[ti][:, s1], v2, v1) - D[cs[si]]                   (K, H)

    bt (N, H), C (c, H) as in ``level_bounds``; ti, si (K,) int: surviving item and candidate;
    cs (c,) int sites; used (N, n_sites) bool (before the placement); s1 (H,) int, v1, v2 (H,):
    the next level's best site per cut, its best and second-best coefficient; D (n_sites, H): the
    later levels' loss when a site is taken (``bnb.fold_levels``)."""
    K = ti.size
    H = bt.shape[1]
    out = np.empty((K, H))
    for k in prange(K):
        i = ti[k]
        s = si[k]
        e = cs[s]
        for q in range(H):
            out[k, q] = bt[i, q] + C[s, q] - (v2[q] if used[i, s1[q]] else v1[q]) - D[e, q]
    return out


@numba.njit(**_JIT)
def gather_sum(const, M, ids):
    """const (m,) + M[ids[:, 0]] + M[ids[:, 1]] + ... -> (N, m), summed left to right; ids (N, d),
    d >= 1."""
    N, d = ids.shape
    m = const.size
    out = np.empty((N, m))
    for i in prange(N):
        r = ids[i, 0]
        for q in range(m):
            out[i, q] = const[q] + M[r, q]
        for j in range(1, d):
            r = ids[i, j]
            for q in range(m):
                out[i, q] += M[r, q]
    return out


@numba.njit(**_JIT)
def min_of_sums(base, root, M, ids, j0):
    """Each item's min and first argmin over the cuts of its summed coefficients:

        vals = base[root] + M[ids[:, j0]] + M[ids[:, j0 + 1]] + ...  (summed left to right)
        return vals.min(-1), vals.argmin(-1)

    base (R, m), root (N,) int, M (n_pairs, m), ids (N, d) int, m >= 1 (the search's pool and warm
    set always hold the task's own directions); returns (N,) float, (N,) int64. No (N, m) array
    is kept."""
    N, d = ids.shape
    m = base.shape[1]
    b = np.empty(N)
    am = np.empty(N, np.int64)
    for i in prange(N):
        row = base[root[i]].copy()
        for j in range(j0, d):
            r = ids[i, j]
            for q in range(m):
                row[q] += M[r, q]
        k = 0
        v = row[0]
        for q in range(1, m):
            if row[q] < v:
                v = row[q]
                k = q
        b[i] = v
        am[i] = k
    return b, am
