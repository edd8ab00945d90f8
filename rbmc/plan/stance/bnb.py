"""Exact depth-first branch-and-bound over boom assignments with closed-form bounds.

Bounds come from a pool of facet cuts (see ``cuts.py``): for a cut q = (pose p, direction k,
normal a) every stance x satisfies kappa(x) <= (sum_i C_q[i, s_i] - d_q) / beta_q with
C_q[i, j] = u_ij max(0, a . g_pij), d_q = a . w_p, beta_q = a . E_k > 0, separable over booms.
For a partial assignment, every free boom takes the largest C_q over its still-free sites, which
bounds every completion. Leaves are scored exactly in closed form; a leaf whose score is below its
bound contributes its exit facets to the pool, so the bounds tighten as the search runs.
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

from rbmc.plan.stance.cuts import exact_metric, stance_facets
from rbmc.plan.stance.problem import StanceProblem
from rbmc.plan.stance.solve import MIP_REL_GAP


class Pool:
    """Cut pool as dense arrays: C (Q, n_booms, n_sites) (-inf on forbidden pairs), d, beta (Q,)."""

    def __init__(self, prob: StanceProblem):
        self.prob = prob
        self.C = np.zeros((0, prob.n_booms, prob.n_sites))
        self.d = np.zeros(0)
        self.beta = np.zeros(0)
        self.dir = np.zeros(0, np.int64)  # p * n_basis + k of each cut
        self._keys = set()
        self._pending = []

    def add(self, p: int, k: int, normal: np.ndarray) -> bool:
        beta = float(normal @ self.prob.directions[k])
        if beta <= 1e-12:
            return False
        key = (p, k, tuple(np.round(normal, 9)))
        if key in self._keys:
            return False
        self._keys.add(key)
        prob = self.prob
        c = np.full((prob.n_booms, prob.n_sites), -np.inf)
        # Outward margins: the bound must stay valid under round-off.
        c[prob.boom_of, prob.site_of] = prob.upper * np.maximum(normal @ prob.g[p], 0.0) * (1 + 1e-12) + 1e-12
        self._pending.append((c, float(normal @ prob.wrenches[p]) - 1e-9, beta, p * len(prob.directions) + k))
        return True

    def add_stance(self, f, ceiling: float = math.inf) -> int:
        n = 0
        P, K = f.extent.shape
        for p in range(P):
            for k in range(K):
                if np.any(f.exit[p, k]) and (f.extent[p, k] < ceiling or not f.feasible[p, k]):
                    n += self.add(p, k, f.exit[p, k])
        return n

    def flush(self):
        if self._pending:
            self.C = np.concatenate([self.C, np.stack([t[0] for t in self._pending])])
            self.d = np.r_[self.d, [t[1] for t in self._pending]]
            self.beta = np.r_[self.beta, [t[2] for t in self._pending]]
            self.dir = np.r_[self.dir, [t[3] for t in self._pending]].astype(np.int64)
            self._pending = []

    @property
    def size(self) -> int:
        return self.C.shape[0] + len(self._pending)


@dataclasses.dataclass(frozen=True)
class BnbResult:
    pairs: np.ndarray | None
    metric: float
    status: str
    bound: float
    gap: float
    nodes: int
    leaves: int
    cuts: int
    found_by: str
    time_s: float


def branch_and_bound(prob: StanceProblem, incumbents, *, time_limit: float, eps: float = MIP_REL_GAP / 2,
                     pool_refresh: int = 64, order_rule: str = "fewest") -> BnbResult:
    """Exact search (module docstring). ``incumbents``: (pairs, metric) from the local search."""
    t0 = time.perf_counter()
    nb, ns = prob.n_booms, prob.n_sites
    pidx = prob.pair_index()
    allowed = pidx >= 0
    pool = Pool(prob)
    best, lb, found_by = None, -math.inf, "heuristic"
    for pairs, metric in incumbents:
        pairs = np.asarray(pairs, np.int64)
        pool.add_stance(stance_facets(prob, pairs))
        if metric > lb:
            best, lb = pairs, float(metric)
    pool.flush()
    # Branch on the booms with the fewest allowed sites first.
    order = np.argsort(allowed.sum(1) * (1 if order_rule == "fewest" else -1), kind="stable")
    nodes = leaves = 0
    timed_out = False
    # Best bound among pruned-by-time subtrees: for an honest gap when the limit hits.
    open_bound = -math.inf

    def target():
        # Prune what cannot beat the incumbent; with none yet, what cannot be feasible at all
        # (a feasible stance has metric >= 0, so a negative bound proves infeasibility).
        return lb + eps * max(abs(lb), 1e-9) if math.isfinite(lb) else -1e-9

    def child_bounds(C, d, beta, fixed, i, sites, free, used):
        """Bounds of each child site for cuts (C (Q, nb, ns), d, beta, fixed (Q,)) -> (Q, S)."""
        base = fixed[:, None] + C[:, i, sites]
        if free.size:
            avail = allowed[free] & ~used[None, :]
            Cf = np.where(avail[None], C[:, free, :], -np.inf)  # (Q, F, ns)
            top2 = np.partition(Cf, ns - 2, axis=-1)[..., -2:]
            first, second = top2[..., 1], top2[..., 0]
            arg = np.argmax(Cf, axis=-1)
            hit = arg[:, :, None] == sites[None, None, :]
            loss = np.where(hit, (first - second)[:, :, None], 0.0).sum(1)
            base = base + first.sum(-1)[:, None] - loss
        return (base - d[:, None]) / beta[:, None]

    def bound_children(depth, fixed, used):
        """Bounds of assigning boom order[depth] to each free allowed site -> (sites, bounds):
        per cut, every free boom takes its best still-free site; the bound is the tightest cut."""
        i = order[depth]
        sites = np.flatnonzero(allowed[i] & ~used)
        if sites.size == 0 or pool.C.shape[0] == 0:
            return sites, np.full(sites.size, np.inf)
        free = order[depth + 1:]
        per = child_bounds(pool.C, pool.d, pool.beta, fixed, i, sites, free, used)  # (Q, S)
        b = np.min(per, axis=0)
        return sites, b

    def dfs(depth, fixed, used, chosen):
        nonlocal best, lb, found_by, nodes, leaves, timed_out, open_bound
        nodes += 1
        if fixed.shape[0] != pool.C.shape[0]:
            fixed = _refix(pool, order, depth, chosen)
        if timed_out or time.perf_counter() - t0 > time_limit:
            timed_out = True
            return math.inf
        sites, bnds = bound_children(depth, fixed, used)
        i = order[depth]
        for s in np.argsort(-bnds):
            if bnds[s] <= target():
                break
            j = sites[s]
            e = pidx[i, j]
            if depth == nb - 1:
                leaves += 1
                pairs = np.array(sorted(chosen + [e], key=lambda q: prob.boom_of[q]), np.int64)
                f = stance_facets(prob, pairs)
                metric = float(np.min(f.extent))
                if f.degenerate:
                    metric = exact_metric(prob, pairs)
                if metric > lb:
                    best, lb, found_by = pairs, metric, "search"
                if pool.add_stance(f, ceiling=bnds[s]):
                    if len(pool._pending) >= pool_refresh or not math.isfinite(lb):
                        pool.flush()
                continue
            used[j] = True
            pool.flush()
            if fixed.shape[0] != pool.C.shape[0]:
                fixed = _refix(pool, order, depth, chosen)
            dfs(depth + 1, fixed + pool.C[:, i, j], used, chosen + [e])
            used[j] = False
            if timed_out:
                open_bound = max(open_bound, float(bnds[s]))
                return math.inf
        return 0.0

    pool.flush()
    dfs(0, np.zeros(pool.C.shape[0]), np.zeros(ns, bool), [])
    if timed_out:
        ub = max(open_bound, lb)
        status = "time_limit"
    else:
        ub = target()
        status = "optimal" if math.isfinite(lb) else "infeasible"
    gap = (ub - lb) / max(abs(lb), 1e-12) if math.isfinite(lb) and math.isfinite(ub) else math.inf
    return BnbResult(best, lb, status, ub, max(gap, 0.0), nodes, leaves, pool.size, found_by, time.perf_counter() - t0)


def _refix(pool: Pool, order, depth, chosen_pairs):
    """Fixed part of every cut for the chosen pairs (after the pool grew)."""
    prob = pool.prob
    tot = np.zeros(pool.C.shape[0])
    for e in chosen_pairs:
        tot += pool.C[:, prob.boom_of[e], prob.site_of[e]]
    return tot

