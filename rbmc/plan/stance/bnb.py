"""Exact branch-and-bound over boom assignments with closed-form facet-cut bounds.

Cuts (``cuts.py``): the metric kappa(x) is the largest s with w_p + s T inside the wrench zonotope
Z_p(x) at every pose p, T = conv{E_k} the task polytope. So for every direction a with
h_T(a) = max_k a . E_k > 0,

    kappa(x) <= r_q + sum_i C_q[s_i],  C_qe = u_e max(0, a . g_pe) / h_T(a),  r_q = -a . w_p / h_T(a),

separable over booms, and exact at a stance whose exit facet a is. (Dividing by h_T(a) instead of
a . E_k of the one direction the facet was found for is valid and never weaker.)

Search. Booms are assigned in a fixed order: loosest relaxation first (largest mean slack
max_j C_q[b j] - C_q[b e] of a boom b over its candidates e and the starting cuts q; on the
benchmark caves 2-3x fewer items than fewest-sites-first). A partial assignment ("item") of the
first d booms is bounded by

    min over cuts q of  r_q + sum_{assigned} C_q[e] + sum_{later levels l} R_ql,

R_ql the best C_q of boom l over its candidates, or the second best when the best one's site is
taken (>= the best over the free sites). Exact in the assigned booms, relaxed in the rest; any
subset of the pool gives a valid, weaker bound. Items are kept in batches, sorted by bound, on a
depth-first stack; a batch is popped in chunks and extended level by level in compiled loops
(``search_kernels``, numba; the same arithmetic as numpy passes over the batch, 2-3x faster):
every (item, site) extension is filtered first against the ``h1`` hottest cuts (those that most
often decided a prune) plus the item's own tightest hot cut, then against the ``hot_size``
hottest, and at the depths ``warm_stops`` against the ``warm`` hottest (at the leaves against the
whole pool). Leaves that survive are scored exactly in closed form (an LP for rank-deficient
stances), best bound first; a leaf scoring below its bound adds its exit facets to the pool, so
the bounds tighten where the search is. The search stops only when no item can beat the
incumbent by more than ``eps`` (relative); on the time limit the bound reported is the best bound
of the items still on the stack.

LP phase (large one-pose instances only: more than ``lp_space`` assignments before site clashes; the
benchmark's 50-site caves have 1e10-1e11, the 30-site ones ~1e9, the 20-site ones ~1e7, so what
smaller instances return is untouched by it). First, LP dives (``lpbound.dive``) over the growing
pool, the best polished by the local search (a fixed evaluation budget), for incumbents: the local
search alone is ~25 % below the optimum at 50 sites, where the depth-first search may take long to
find better. Then the items on
the stack at ``lp_depths`` are bounded by the LP over the pool (``lpbound.CutLP``; those at or below
the target are dropped), and every item's bound caps its extensions' bounds, so that a time-limited
search reports the LP's bound of its open subtrees instead of the one-cut bound (~2x looser there).
By default only the root is: on the five 50-site hold caves the LP at depth 2 as well pruned no
item (the same nodes on every cave) and the searches took 13-32 s against 11-24 s
(results/bench/stance-relaxation.json, ``lp_depth2``); in one ad-hoc run it also left the bound
reported after 10 s (50 sites) or 30 s (100 sites) where the root LP puts it.

Top-K (``top_k`` > 1 or ``top_gap``): the search keeps the ``top_k`` best distinct assignments
found and prunes against the K-th best of them (or against best - top_gap |best| when that is
higher), not against the best, so on completion every assignment missing from the list has a
metric <= that threshold (1 + eps): the list is the K best (within gap), proven. The list is
complete for metrics > -1e-9 (stances that hold the nominal task); below that, entries are best
effort. ``top_k`` = 1 without a gap is the plain search, unchanged.
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

from rbmc.plan.stance.cuts import exact_metric, stance_facets
from rbmc.plan.stance.deadline import Deadline, TimeUp
from rbmc.plan.stance.heuristic import local_search
from rbmc.plan.stance.lpbound import CutLP, dive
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
    #: top-K list: (pairs (n_booms,) pair index per boom, metric) sorted by metric, best first
    #: (the best alone for top_k = 1); empty when nothing was found.
    top: tuple = ()
    #: the final cut pool (CT (n_pairs, Q) coefficients, r (Q,) constants; ``Pool``): every cut
    #: says kappa(x) <= r_q + CT[:, q] . x for every stance x (experiments/probe_stance_relaxation.py)
    pool: tuple = ()


def branch_and_bound(prob: StanceProblem, incumbents, *, time_limit: float | None = None,
                     deadline: Deadline | None = None, eps: float = MIP_REL_GAP / 2,
                     stops=(2, 4, 6), warm_stops=(6,), h1: int = 12, hot_size: int = 96, warm: int = 256,
                     hot_every: int = 16, chunk: int = 256, max_elems: int = 1 << 22, pin: bool = True,
                     top_k: int = 1, top_gap: float | None = None, lp_space: float = 1e10,
                     lp_depths=(0,), dives: int = 16, polish: int = 20_000) -> BnbResult:
    """Exact search (module docstring). ``incumbents``: (pairs, metric) from the local search.

    stops: depths at which items are pushed on the stack; warm_stops: those of them where they are
    also filtered against the warm set (elsewhere their bound is the hot set's; leaves always meet
    the whole pool);
    h1, hot_size, warm: sizes of the three cut subsets; pin: add each item's own tightest hot
    cut to its first filter; hot_every: chunks between their
    re-selections; chunk: items extended together (256: against 64, on the five seeded 30-site hold
    caves 1.4x faster with the same optima, and at 50 sites better hold incumbents and faster
    pick-and-place proofs; results/bench/stance-fast-alone.json against
    stance-fast-alone-before.json); max_elems: cap on one filter array.
    deadline (or time_limit s from now): consulted (phase "bnb") before every expansion, every
    level of an expansion and every filter block and leaf batch; on expiry the items in hand go
    back to the open set, so the reported bound stays valid.
    top_k (>= 1), top_gap (relative, >= 0, or None): the top-K list (module docstring); the
    bound and gap reported stay those of the best assignment.
    lp_space: the LP phase (module docstring) runs for a one-pose task when the number of
    assignments ignoring site clashes (the product of the booms' candidate counts) exceeds it
    (0: always, for any task; inf: never);
    lp_depths: the stack depths whose items it bounds by the LP; dives: LP dives for incumbents;
    polish: the local search's budget for them, in stance evaluations times poses."""
    from rbmc.plan.stance import search_kernels as kern  # numba: imported by a process that searches

    t0 = time.perf_counter()
    if deadline is None:
        deadline = Deadline(math.inf if time_limit is None else time_limit)
    nb, ns = prob.n_booms, prob.n_sites
    boom_of, site_of = prob.boom_of, prob.site_of
    if np.any(np.bincount(boom_of, minlength=nb) == 0):  # a boom with no allowed site
        return BnbResult(None, -_INF, "infeasible", -_INF, math.inf, 0, 0, 0, "search", time.perf_counter() - t0)
    pool = Pool(prob)
    for p in range(prob.n_poses):
        for k in range(prob.directions.shape[0]):
            pool.add(p, prob.directions[k].copy())
    best, lb, found_by = None, -_INF, "heuristic"
    plain = top_k == 1 and top_gap is None
    top: dict = {}  # the top-K list: key (pair per boom) -> (metric, pairs)
    thr = -_INF  # the pruning threshold: lb (plain), else the K-th best (or best - gap |best|)

    def admit(pairs, metric):
        """Put a scored assignment on the top-K list (if it beats the list's threshold)."""
        nonlocal thr
        key = tuple(int(v) for v in pairs)
        if key in top:
            return
        if plain:
            if metric > lb:
                top.clear()
                top[key] = (metric, pairs)
            thr = lb
            return
        if len(top) >= top_k and not metric > thr:
            return
        top[key] = (metric, pairs)
        ranked = sorted(top.items(), key=lambda kv: -kv[1][0])
        best_m = ranked[0][1][0]
        floor = best_m - top_gap * max(abs(best_m), 1e-12) if top_gap is not None and math.isfinite(best_m) else -_INF
        ranked = [kv for kv in ranked[:top_k] if kv[1][0] >= floor]
        top.clear()
        top.update(ranked)
        kth = ranked[-1][1][0] if len(ranked) >= top_k else -_INF
        thr = max(kth, floor)

    for pairs, metric in incumbents:
        pairs = np.asarray(pairs, np.int64)
        f = stance_facets(prob, pairs)
        pool.add_stance(f)
        metric = float(metric)
        if not plain:  # the list's threshold prunes: score the starts exactly, as the leaves
            metric = exact_metric(prob, pairs) if f.degenerate else float(np.min(f.extent))
        admit(pairs, metric)
        if metric > lb:
            best, lb = pairs, metric
    thr = lb if plain else thr
    pool.flush()
    # Assign first the booms whose relaxation is loosest: largest mean slack max_j C_q[b j] - C_q[b e]
    # over their candidates e and the starting cuts (fixing them tightens the bounds most).
    slack = [float(np.mean(pool.CT[boom_of == b].max(0) - pool.CT[boom_of == b])) for b in range(nb)]
    order = [int(b) for b in np.argsort(-np.array(slack), kind="stable")]
    cands = [np.flatnonzero(boom_of == b) for b in order]
    csite = [site_of[c] for c in cands]
    stops = sorted({s for s in stops if 0 < s < nb} | {nb})
    st = {"nodes": 0, "leaves": 0, "tuples": 0, "exp": 0, "lp": 0, "lp_pruned": 0}
    space = float(np.sum(np.log([c.size for c in cands])))
    # automatic for one-pose tasks only: at 50-site pick-and-place the dives and LPs cost the search
    # more tuples than their bound saves (measured); lp_space <= 0 forces it for any task
    one_pose = prob.n_poses == 1
    lp = CutLP(prob) if (one_pose and space > math.log(max(lp_space, 1.0))) or lp_space <= 0 else None
    hot = {"H": None, "hits": np.zeros(0), "q": -1}

    def target():
        return thr + eps * max(abs(thr), 1e-9) if math.isfinite(thr) else -1e-9

    def best_target():
        return lb + eps * max(abs(lb), 1e-9) if math.isfinite(lb) else -1e-9

    def top2(C):
        """Per level: best value over the level's candidates per cut, its site, and the second best
        (the relaxation of a later level given the sites already used: the best if its site is
        free, else the second best, which is >= the best over the free sites)."""
        out = []
        for c in cands:
            M = C[c]
            if c.size == 1:
                out.append((M[0], np.full(M.shape[1], site_of[c[0]]), np.full(M.shape[1], -1e30)))
                continue
            i2 = np.argpartition(-M, 1, axis=0)[:2]  # (2, m): the two largest, unordered
            cols = np.arange(M.shape[1])
            va, vb = M[i2[0], cols], M[i2[1], cols]
            first = va >= vb
            i1 = np.where(first, i2[0], i2[1])
            out.append((np.maximum(va, vb), site_of[c][i1], np.minimum(va, vb)))
        return out

    def used_tail(used, t2, l0):
        """Relaxation of levels l0.. for items with used sites ``used`` (N, n_sites) -> (N, m)."""
        t = np.zeros((used.shape[0], t2[0][0].size))
        for v1, s1, v2 in t2[l0:]:
            t += np.where(used[:, s1], v2, v1)
        return t

    def fold_levels(t2, C, r):
        """used_tail folded into the pair coefficients. For items of depth l, whose used sites are
        exactly their assigned ones, used_tail(used, t2, l) = V1_l - sum_j D_l[site_j] with
        V1_l = sum_{l' >= l} v1_l' and D_l[s] = sum_{l' >= l} (v1_l' - v2_l') [s1_l' == s], so the
        bound values r + sum_j C[ids_j] + used_tail(used, t2, l) = Vc_l + sum_j M_l[ids_j] with
        Vc_l = r + V1_l, M_l = C - D_l[site_of]: one gather-sum, no per-level site lookups.
        Returns the lists Vc, M, D over l = 0 .. n_booms."""
        m = C.shape[1]
        cols = np.arange(m)
        V1, D = [np.zeros(m)], [np.zeros((ns, m))]
        for v1, s1, v2 in reversed(t2):
            Dl = D[0].copy()
            np.add.at(Dl, (s1, cols), v1 - v2)
            V1.insert(0, V1[0] + v1)
            D.insert(0, Dl)
        return [r + v for v in V1], [np.ascontiguousarray(C - Dl[site_of]) for Dl in D], D

    def refresh_hot():
        pool.flush()
        q = pool.r.size
        hits = np.r_[hot["hits"], np.zeros(q - hot["hits"].size)]
        H = np.argsort(-hits, kind="stable")[:hot_size]
        hot["hits"] = hits * 0.5
        CH = pool.CT[:, H]
        hot["H"], hot["rH"], hot["CH"] = H, pool.r[H], np.ascontiguousarray(CH)
        # per level: the candidates' coefficients on the hot cuts
        hot["lev"] = [np.ascontiguousarray(CH[c]) for c in cands]
        hot["t2"] = top2(CH)
        hot["fold"] = fold_levels(hot["t2"], hot["CH"], hot["rH"])
        hot["q"] = q
        if warm:
            hot["W"] = np.argsort(-hits, kind="stable")[:warm]
            hot["CW"] = np.ascontiguousarray(pool.CT[:, hot["W"]])
            hot["warm_t2"] = top2(hot["CW"])
            Vc, M, _ = fold_levels(hot["warm_t2"], hot["CW"], pool.r[hot["W"]])
            hot["warm_M"] = {d: (Vc[d], M[d]) for d in warm_stops if d < nb}

    def use_warm(d):
        return warm and d < nb and pool.r.size + pool.pending > warm

    def full_filter(ids, d, used=None, part=None, pb=None):
        """Filter items ids (N, d) against the warm set (all of the pool at the leaves, or while
        the pool is no larger than the warm set). ``part`` (P, root, d0): the items extend the
        rows root (N,) of P, the warm-set sums of their first d0 booms (from ``expand``)."""
        pool.flush()
        am = None
        if use_warm(d):
            W = hot["W"]
            const, M = hot["warm_M"][d]
            if part is None:
                b, am = kern.min_of_sums(const[None, :], np.zeros(ids.shape[0], np.int64), M, ids, 0)
            else:
                P, root, d0 = part
                b, am = kern.min_of_sums(P, root, M, ids, d0)
        elif d == nb:
            W = None
            b, am = kern.min_of_sums(pool.r[None, :], np.zeros(ids.shape[0], np.int64), pool.CT, ids, 0)
        else:
            W = None
            vals = kern.gather_sum(pool.r, pool.CT, ids)
            if hot.get("full_t2") is None or hot["full_t2"][0][0].size != pool.r.size:
                hot["full_t2"] = top2(pool.CT)  # only while the pool is no larger than the warm set
            if used is None:
                used = np.zeros((ids.shape[0], ns), bool)
                used[np.arange(ids.shape[0])[:, None], site_of[ids]] = True
            vals += used_tail(used, hot["full_t2"], d)
            b = np.min(vals, axis=-1)
        cap = b if pb is None else np.minimum(b, pb)
        keep = cap > target()
        if np.any(~keep):
            am = np.argmin(vals[~keep], axis=-1) if am is None else am[~keep]
            if W is not None:
                am = W[am]
            h = hot["hits"]
            if h.size < pool.r.size:
                h = np.r_[h, np.zeros(pool.r.size - h.size)]
            hot["hits"] = h + np.bincount(am, minlength=h.size)
        ids, b, cap = ids[keep], b[keep], cap[keep]
        o = np.argsort(-b, kind="stable")  # the order by the items' own bounds, the bound capped
        return ids[o], cap[o]

    def expand(ids, d, d2, pb=None):
        """Extend partial assignments ids (N, d) over levels d..d2-1 with the hot filter (a small
        first subset of h1 cuts, then the rest on the survivors), then the full pool filter at d2.
        pb (N,) or None: the items' own bounds, which then cap their extensions' bounds."""
        H, lev, t2 = hot["H"], hot["lev"], hot["t2"]
        Vc, Mf, Dl = hot["fold"]
        N = ids.shape[0]
        k1 = min(h1, H.size)
        # bt: each item's bound on the hot cuts before its level-l boom is placed (levels < l
        # exact, levels > l relaxed); carried from level to level by its exact increment
        bt = kern.gather_sum(Vc[d + 1], Mf[d + 1], ids) if d else np.repeat(Vc[d + 1][None, :], N, axis=0)
        used = np.zeros((N, ns), bool)
        if d:
            used[np.arange(N)[:, None], site_of[ids]] = True
        part = None
        if d2 in warm_stops and use_warm(d2):  # the warm filter's sums over the first d booms, once
            pool.flush()
            const, M = hot["warm_M"][d2]
            part = [kern.gather_sum(const, M, ids) if d else np.repeat(const[None, :], N, axis=0), np.arange(N), d]
        for l in range(d, d2):
            deadline.check("bnb")
            c, cs = cands[l], csite[l]
            C = lev[l]
            tgt = target()
            step = max(1, max_elems // (c.size * k1))
            TI, SI, V = [], [], []
            for s0 in range(0, bt.shape[0], step):
                if s0:
                    deadline.check("bnb")
                v = kern.level_bounds(bt[s0:s0 + step], C, cs, used[s0:s0 + step], tgt, k1, pin)
                st["tuples"] += v.size
                ti, si = np.nonzero(v > tgt)
                if ti.size:
                    TI.append(ti + s0); SI.append(si); V.append(v[ti, si])
            if not TI:
                return np.zeros((0, d2), np.int64), np.zeros(0)
            ti, si, v = np.concatenate(TI), np.concatenate(SI), np.concatenate(V)
            if pb is not None:
                pb = pb[ti]
            if l + 1 < d2:
                # place site e = cs[si] at level l: add its coefficients, drop level l+1's
                # relaxation term (it is placed next) and the later levels' loss of site e
                v1, s1, v2 = t2[l + 1]
                bt = kern.advance(bt, C, ti, si, cs, used, s1, v1, v2, Dl[l + 2])
            used = used[ti]
            ids = np.concatenate([ids[ti], c[si][:, None]], axis=1)
            used[np.arange(ti.size), cs[si]] = True
            if part is not None:
                part[1] = part[1][ti]
        if d2 == nb or d2 in warm_stops:
            return full_filter(ids, d2, used, part, pb)
        o = np.argsort(-v, kind="stable")  # the hot set's bound (capped by the parents' when given)
        return ids[o], (v if pb is None else np.minimum(v, pb))[o]

    def score_leaf(ids, ceiling):
        nonlocal best, lb, found_by, thr
        st["leaves"] += 1
        pairs = np.empty(nb, np.int64)
        pairs[order] = ids
        f = stance_facets(prob, pairs)
        metric = float(np.min(f.extent))
        if f.degenerate:
            metric = exact_metric(prob, pairs)
        admit(pairs, metric)
        if metric > lb:
            best, lb, found_by = pairs, metric, "search"
            if plain:
                thr = lb
        pool.add_stance(f, ceiling=ceiling)

    def score(pairs):
        """Exact metric of a full assignment (pair per boom); its exit facets join the pool."""
        f = stance_facets(prob, pairs)
        metric = exact_metric(prob, pairs) if f.degenerate else float(np.min(f.extent))
        pool.add_stance(f)
        return metric

    def lp_dives():
        """Incumbents from ``dives`` LP dives (``lpbound.dive``): each dive's stance is scored (its
        exit facets join the pool, and the next dive's LP), then the best are polished by the local
        search, best first, while its evaluations times the poses stay within ``polish`` (a
        deterministic budget: ~16 climbs at 50 sites and one pose, ~4 at four poses)."""
        nonlocal best, lb, found_by, thr
        rng = np.random.default_rng(0)
        found = {}
        for i in range(dives):
            if deadline.expired("bnb"):
                return
            pool.flush()
            lp.sync(pool.CT, pool.r)
            start = dive(lp, rng if i else None)
            if start is None or tuple(start) in found:
                continue
            found[tuple(start)] = (score(start), start)
        st["dives"] = len(found)
        spent = 0
        for metric, start in sorted(found.values(), key=lambda ms: -ms[0]):
            if deadline.expired("bnb") or spent >= polish:
                break
            pairs, _, evals = local_search(prob, start, deadline=deadline)
            spent += evals * prob.n_poses
            if tuple(pairs) != tuple(start):
                metric = score(pairs)
            admit(pairs, metric)
            if metric > lb:
                best, lb, found_by = pairs, metric, "search"
                if plain:
                    thr = lb
        pool.flush()

    def lp_filter(ids, bnds):
        """LP bounds of items ids (N, d): items at or below the target go, the others keep the
        smaller of their bound and the LP's."""
        pool.flush()
        lp.sync(pool.CT, pool.r)
        bnds = bnds.copy()
        for i in range(ids.shape[0]):
            deadline.check("bnb")
            bnds[i] = min(bnds[i], lp.bound(ids[i]))
            st["lp"] += 1
        keep = bnds > target()
        st["lp_pruned"] += int(np.count_nonzero(~keep))
        return ids[keep], bnds[keep]

    if lp is not None:
        lp_dives()
    refresh_hot()
    stack = [(np.zeros((1, 0), np.int64), np.array([_INF]), 0)]
    timed_out = False
    while stack:
        if deadline.expired("bnb"):
            timed_out = True
            break
        ids, bnds, d = stack.pop()
        if ids.shape[0] > chunk:  # the rest stays on the stack as views (no copy of a long list per pop)
            stack.append((ids[chunk:], bnds[chunk:], d))
            ids, bnds = ids[:chunk], bnds[:chunk]
        keep = bnds > target()
        ids, bnds = ids[keep], bnds[keep]
        if ids.shape[0] == 0:
            continue
        if lp is not None and d in lp_depths:
            try:
                ids, bnds = lp_filter(ids, bnds)
            except TimeUp:
                stack.append((ids, bnds, d))
                timed_out = True
                break
            if ids.shape[0] == 0:
                continue
        st["exp"] += 1
        st["nodes"] += ids.shape[0]
        if st["exp"] % hot_every == 0 or pool.size - hot["q"] > 64:
            refresh_hot()
        d2 = next(s for s in stops if s > d)
        try:
            nids, nb_ = expand(ids, d, d2, bnds if lp is not None else None)
        except TimeUp:  # the items in hand stay open with their bounds
            stack.append((ids, bnds, d))
            timed_out = True
            break
        if d2 < nb:
            if nids.shape[0]:
                stack.append((nids, nb_, d2))
            continue
        q_seen = pool.r.size
        for i, (row, b) in enumerate(zip(nids, nb_.tolist())):
            if b <= target():
                break  # sorted decreasing
            if i % 8 == 0 and deadline.expired("bnb"):
                stack.append((nids[i:], nb_[i:], nb))  # unscored leaves stay open
                timed_out = True
                break
            if pool.size != q_seen:
                pool.flush()
                b = min(b, float(np.min(pool.r[q_seen:] + pool.CT[row, q_seen:].sum(0))))
                if b <= target():
                    continue
            score_leaf(row, b)
        if timed_out:
            break
    if timed_out:
        open_b = max([float(np.max(b)) for _, b, _ in stack if b.size] + [lb])
        ub, status = open_b, "time_limit"
    else:
        ub = best_target()  # = target() for the plain search
        status = "optimal" if math.isfinite(lb) else "infeasible"
    gap = (ub - lb) / max(abs(lb), 1e-12) if math.isfinite(lb) and math.isfinite(ub) else math.inf
    ranked = tuple((p, m) for m, p in sorted(top.values(), key=lambda mp: -mp[0]))
    pool.flush()
    return BnbResult(best, lb, status, ub, max(gap, 0.0), st["nodes"], st["leaves"], pool.size, found_by,
                     time.perf_counter() - t0, st["tuples"], ranked, (pool.CT, pool.r))
