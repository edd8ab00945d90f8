"""Exact branch-and-bound over boom assignments with closed-form facet-cut bounds.

Cuts (``cuts.py``): the metric kappa(x) is the largest s with w_p + s T inside the wrench zonotope
Z_p(x) at every pose p, T = conv{E_k} the task polytope. So for every direction a with
h_T(a) = max_k a . E_k > 0,

    kappa(x) <= r_q + sum_i C_q[s_i],  C_qe = u_e max(0, a . g_pe) / h_T(a),  r_q = -a . w_p / h_T(a),

separable over booms, and exact at a stance whose exit facet a is. (Dividing by h_T(a) instead of
a . E_k of the one direction the facet was found for is valid and never weaker.)

Search. A node fixes some booms. It branches on the next two free booms jointly (the last block
of ``block`` booms is enumerated jointly instead). Candidate tuples are bounded by

    min over cuts q of  fixed_q + sum_{tuple booms} C_q[e] + sum_{other free booms b} max_{free j} C_q[b j],

which is exact in the tuple's booms (the min over cuts is taken after their sites are chosen) and
relaxed in the others. Tuples are built one boom at a time and filtered against a small "hot"
subset of the pool (the cuts that most often decided a prune; any subset gives a valid, weaker
bound), then the survivors against the whole pool. Leaves that survive are scored exactly in
closed form (an LP for rank-deficient stances), best bound first; a leaf scoring below its bound
adds its exit facets to the pool, so the bounds tighten where the search is. The search stops
only when no tuple can beat the incumbent by more than ``eps`` (relative).
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

from rbmc.plan.stance.cuts import exact_metric, stance_facets
from rbmc.plan.stance.problem import StanceProblem
from rbmc.plan.stance.solve import MIP_REL_GAP

_INF = math.inf


class Pool:
    """Cut pool, stored per pair: CT (n_pairs, Q) coefficients, r (Q,) constants."""

    def __init__(self, prob: StanceProblem):
        self.prob = prob
        self.CT = np.zeros((prob.n_pairs, 0))
        self.r = np.zeros(0)
        self._keys = set()
        self._pc, self._pr = [], []

    def add(self, p: int, normal: np.ndarray) -> bool:
        prob = self.prob
        nrm = float(np.linalg.norm(normal))
        if not nrm > 0:
            return False
        a = normal / nrm
        beta = float(np.max(prob.directions @ a))  # h_T(a)
        if beta <= 1e-9:
            return False
        key = (p, tuple(np.round(a, 9)))
        if key in self._keys:
            return False
        self._keys.add(key)
        # Outward margins: the bound must stay valid under round-off.
        c = prob.upper * np.maximum(a @ prob.g[p], 0.0) / beta
        aw = float(a @ prob.wrenches[p]) / beta
        self._pc.append(c * (1 + 1e-12) + 1e-12)
        self._pr.append(-aw + 1e-9 * (1.0 + abs(aw)))
        return True

    def add_stance(self, f, ceiling: float = _INF) -> int:
        """Exit facets of a scored stance (``cuts.StanceFacets``) whose extent is below ``ceiling``."""
        n = 0
        P, K = f.extent.shape
        for p in range(P):
            for k in range(K):
                if np.any(f.exit[p, k]) and (f.extent[p, k] < ceiling or not f.feasible[p, k]):
                    n += self.add(p, f.exit[p, k])
        return n

    @property
    def pending(self) -> int:
        return len(self._pc)

    def flush(self) -> None:
        if self._pc:
            self.CT = np.concatenate([self.CT, np.stack(self._pc, axis=1)], axis=1)
            self.r = np.r_[self.r, self._pr]
            self._pc, self._pr = [], []

    @property
    def size(self) -> int:
        return self.r.size + len(self._pc)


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
    tuples: int = 0


def branch_and_bound(prob: StanceProblem, incumbents, *, time_limit: float, eps: float = MIP_REL_GAP / 2,
                     block: int = 4, hot_size: int = 48, hot_refresh: int = 64, look: int = 0) -> BnbResult:
    """Exact search (module docstring). ``incumbents``: (pairs, metric) from the local search.

    block: booms enumerated jointly at the bottom of the tree; hot_size, hot_refresh: size of the
    cut subset used for the first filter and how many nodes between its re-selections; look: extra
    booms enumerated (hot-filtered) below a branching pair to bound it by its best extension (off
    by default: fewer nodes, more work per node, slower overall on the benchmark caves)."""
    t0 = time.perf_counter()
    nb, ns = prob.n_booms, prob.n_sites
    boom_of, site_of = prob.boom_of, prob.site_of
    pool = Pool(prob)
    for p in range(prob.n_poses):  # trivial cuts a = E_k keep every bound finite
        for k in range(prob.directions.shape[0]):
            pool.add(p, prob.directions[k].copy())
    best, lb, found_by = None, -_INF, "heuristic"
    for pairs, metric in incumbents:
        pairs = np.asarray(pairs, np.int64)
        pool.add_stance(stance_facets(prob, pairs))
        if metric > lb:
            best, lb = pairs, float(metric)
    pool.flush()
    # Branch on the booms with the fewest allowed sites first.
    order = [int(b) for b in np.argsort(np.bincount(boom_of, minlength=nb), kind="stable")]
    cand_all = [np.flatnonzero(boom_of == i) for i in range(nb)]
    st = {"nodes": 0, "leaves": 0, "tuples": 0, "timed_out": False, "open": -_INF, "since": hot_refresh}
    hot = {"H": np.arange(0), "CT": np.zeros((prob.n_pairs, 0)), "hits": np.zeros(0)}

    def target():
        return lb + eps * max(abs(lb), 1e-9) if math.isfinite(lb) else -1e-9

    def refresh_hot():
        q = pool.r.size
        hits = np.r_[hot["hits"], np.zeros(q - hot["hits"].size)]
        if q <= hot_size:
            H = np.arange(q)
        else:
            H = np.sort(np.argsort(-hits, kind="stable")[:hot_size])
        hot["hits"] = hits * 0.5
        hot["H"], hot["CT"] = H, pool.CT[:, H]
        st["since"] = 0

    def count_hits(vals_full, pruned):
        """Credit the cuts that decided full-pool prunes (argmin over the pool)."""
        if not np.any(pruned):
            return
        am = np.argmin(vals_full[pruned], axis=-1)
        h = hot["hits"]
        if h.size < pool.r.size:
            h = np.r_[h, np.zeros(pool.r.size - h.size)]
        hot["hits"] = h + np.bincount(am, minlength=h.size)

    def score_leaf(pairs, ceiling):
        nonlocal best, lb, found_by
        st["leaves"] += 1
        f = stance_facets(prob, pairs)
        metric = float(np.min(f.extent))
        if f.degenerate:
            metric = exact_metric(prob, pairs)
        if metric > lb:
            best, lb, found_by = pairs, metric, "search"
        pool.add_stance(f, ceiling=ceiling)

    def refix(fixed, chosen):
        """Extend a node's fixed vector to cuts added since it was made."""
        q0 = fixed.size
        if q0 == pool.r.size:
            return fixed
        extra = pool.r[q0:] + (pool.CT[chosen, q0:].sum(0) if chosen else 0.0)
        return np.r_[fixed, extra]

    def tuples_of(fixed, cands, g):
        """Tuples over the first g candidate lists that survive the hot and the full filter:
        (pair ids (T, g), bounds (T,)), bounds in decreasing order."""
        H, CH = hot["H"], hot["CT"]
        relax_h = [CH[c].max(axis=0) for c in cands]  # (|H|,) per boom
        tail_h = np.zeros((len(cands) + 1, H.size))
        for d in range(len(cands) - 1, -1, -1):
            tail_h[d] = tail_h[d + 1] + relax_h[d]
        ids = np.zeros((1, 0), np.int64)
        base = fixed[H][None, :]  # (T, |H|)
        for d in range(g):
            c = cands[d]
            ext = base[:, None, :] + CH[c][None, :, :]  # (T, S, |H|)
            v = np.min(ext + tail_h[d + 1], axis=-1)  # (T, S)
            if d:
                used = site_of[ids]  # (T, d)
                v[np.any(used[:, :, None] == site_of[c][None, None, :], axis=1)] = -_INF
            ti, si = np.nonzero(v > target())
            st["tuples"] += v.size
            if ti.size == 0:
                return np.zeros((0, g), np.int64), np.zeros(0)
            ids = np.concatenate([ids[ti], c[si][:, None]], axis=1)
            base = ext[ti, si]
        # full pool
        relax_f = sum((pool.CT[c].max(axis=0) for c in cands[g:]), np.zeros(pool.r.size))
        vals = fixed[None, :] + relax_f[None, :] + pool.CT[ids].sum(1)  # (T, Q)
        b = np.min(vals, axis=-1)
        keep = b > target()
        count_hits(vals, ~keep)
        ids, b = ids[keep], b[keep]
        o = np.argsort(-b, kind="stable")
        return ids[o], b[o]

    def node(fixed, chosen, free, free_site):
        st["nodes"] += 1
        if time.perf_counter() - t0 > time_limit:
            st["timed_out"] = True
            return
        pool.flush()
        fixed = refix(fixed, chosen)
        if st["since"] >= hot_refresh or hot["CT"].shape[1] == 0:
            refresh_hot()
        st["since"] += 1
        cands = [c[free_site[site_of[c]]] for c in (cand_all[b] for b in free)]
        if any(c.size == 0 for c in cands):
            return
        g = len(free) if len(free) <= block else min(2, len(free))
        leaves = g == len(free)
        if leaves or look <= 0:
            ids, bnds = tuples_of(fixed, cands, g)
        else:
            # Look ahead: filter deeper tuples, a child's bound is the best of its extensions.
            deep, db = tuples_of(fixed, cands, min(len(free), g + look))
            if deep.shape[0] == 0:
                return
            ids, inv = np.unique(deep[:, :g], axis=0, return_inverse=True)
            bnds = np.full(ids.shape[0], -_INF)
            np.maximum.at(bnds, inv.ravel(), db)
            o = np.argsort(-bnds, kind="stable")
            ids, bnds = ids[o], bnds[o]
        q_seen = pool.r.size
        for es, b in zip(ids.tolist(), bnds.tolist()):
            if b <= target():
                continue
            if leaves:
                if pool.r.size + pool.pending != q_seen:  # tighten with the cuts added since
                    pool.flush()
                    fixed = refix(fixed, chosen)
                    b = min(b, float(np.min(fixed[q_seen:] + pool.CT[es, q_seen:].sum(0))))
                    if b <= target():
                        continue
                score_leaf(np.array(sorted(chosen + es, key=lambda q: boom_of[q]), np.int64), b)
                continue
            for e in es:
                free_site[site_of[e]] = False
            pool.flush()
            fixed = refix(fixed, chosen)
            node(fixed + pool.CT[es].sum(0), chosen + es, free[g:], free_site)
            for e in es:
                free_site[site_of[e]] = True
            if st["timed_out"]:
                st["open"] = max(st["open"], float(b))
                return

    node(pool.r.copy(), [], order, np.ones(ns, bool))
    if st["timed_out"]:
        ub, status = max(st["open"], lb), "time_limit"
    else:
        ub = target()
        status = "optimal" if math.isfinite(lb) else "infeasible"
    gap = (ub - lb) / max(abs(lb), 1e-12) if math.isfinite(lb) and math.isfinite(ub) else math.inf
    return BnbResult(best, lb, status, ub, max(gap, 0.0), st["nodes"], st["leaves"], pool.size, found_by,
                     time.perf_counter() - t0, st["tuples"])
