"""Incumbent search: multi-start steepest-ascent local search over assignments, scored by the
closed-form stance metric (``evaluate.batch_metric``), all neighbours of a stance in one batch.

Moves: reassign one boom to a free allowed site; swap the sites of two booms (when both new pairs
are allowed). Starts: the assignment maximising the summed cone cosines (the naive objective,
solved as a linear assignment), then seeded random assignments. Infeasible stances are scored by
their distance to feasibility so the search can climb out of them.
"""

from __future__ import annotations

import dataclasses
import itertools
import time

import numpy as np
from scipy.optimize import linear_sum_assignment

from rbmc.plan.stance.deadline import Deadline, unlimited
from rbmc.plan.stance.evaluate import batch_metric
from rbmc.plan.stance.problem import StanceProblem

_FORBIDDEN = 1e9


@dataclasses.dataclass(frozen=True)
class SearchResult:
    """pairs: best pair index per boom (n_booms,) or None; metric: its metric (-inf: none feasible);
    evaluations: stances scored; solve_time_s: wall time; local_optima: distinct local optima
    (pair-index tuples with metric) found, best first; timed_out: the deadline stopped it."""

    pairs: np.ndarray | None
    metric: float
    evaluations: int
    solve_time_s: float
    local_optima: tuple = ()
    timed_out: bool = False


def _assign(prob: StanceProblem, cost: np.ndarray) -> np.ndarray | None:
    """Linear assignment of booms to sites minimising ``cost`` (n_booms, n_sites) over allowed
    pairs; pair index per boom, or None if no full assignment exists."""
    full = np.full((prob.n_booms, prob.n_sites), _FORBIDDEN)
    full[prob.pairs[:, 0], prob.pairs[:, 1]] = cost[prob.pairs[:, 0], prob.pairs[:, 1]]
    rows, cols = linear_sum_assignment(full)
    if rows.size < prob.n_booms or np.any(full[rows, cols] >= _FORBIDDEN):
        return None
    return prob.pair_index()[rows, cols]


def _neighbours(prob: StanceProblem, cur: np.ndarray, pidx: np.ndarray) -> np.ndarray:
    """All reassign and swap neighbours of ``cur`` (pair index per boom) -> (n_neigh, n_booms)."""
    nb = prob.n_booms
    sites = prob.site_of[cur]
    used = np.zeros(prob.n_sites, bool)
    used[sites] = True
    out = []
    free_pairs = ~used[prob.site_of]
    for e in np.flatnonzero(free_pairs):
        nxt = cur.copy()
        nxt[prob.boom_of[e]] = e
        out.append(nxt)
    for i, k in itertools.combinations(range(nb), 2):
        a, b = pidx[i, sites[k]], pidx[k, sites[i]]
        if a >= 0 and b >= 0:
            nxt = cur.copy()
            nxt[i], nxt[k] = a, b
            out.append(nxt)
    return np.array(out, dtype=np.int64).reshape(-1, nb)


def _better(a: np.ndarray, b: np.ndarray, rtol: float = 1e-12) -> bool:
    """Is sorted score vector a lexicographically better than b (beyond round-off)?"""
    for x, y in zip(a, b):
        tol = rtol * max(1.0, abs(y))
        if x > y + tol:
            return True
        if x < y - tol:
            return False
    return False


def _best_row(scores: np.ndarray) -> int:
    """Index of the lexicographically largest row of sorted score vectors (B, L)."""
    order = np.lexsort(scores.T[::-1])  # ascending by column 0, then 1, ...
    return int(order[-1])


def local_search(prob: StanceProblem, start: np.ndarray, *, max_steps: int = 200, deadline: Deadline | None = None):
    """Lexicographic steepest ascent from ``start``; returns (pairs, metric, evaluations). The
    deadline is consulted before every step (phase "heuristic"); an expired one ends the climb
    at the current stance."""
    deadline = deadline or unlimited()
    pidx = prob.pair_index()
    cur = np.asarray(start, np.int64)
    cur_score = batch_metric(prob, cur[None], score=True)[0][0]
    evals = 1
    for _ in range(max_steps):
        if deadline.expired("heuristic"):
            break
        neigh = _neighbours(prob, cur, pidx)
        if neigh.shape[0] == 0:
            break
        scores, _ = batch_metric(prob, neigh, score=True)
        evals += neigh.shape[0]
        best = _best_row(scores)
        if not _better(scores[best], cur_score):
            break
        cur, cur_score = neigh[best], scores[best]
    return cur, float(cur_score[0]), evals


def search(prob: StanceProblem, *, n_starts: int = 6, seed: int = 0, time_budget: float | None = None,
           deadline: Deadline | None = None) -> SearchResult:
    """Multi-start local search (the first start is the cone-cosine assignment). ``deadline``
    (or ``time_budget`` seconds) is consulted before every start and every local-search step; when
    it has expired the search returns the best stance so far (the first start is always scored)."""
    t0 = time.perf_counter()
    if deadline is None:
        deadline = unlimited() if time_budget is None else Deadline(time_budget)
    rng = np.random.default_rng(seed)
    best, best_score, evals = None, -np.inf, 0
    optima = {}
    for s in range(n_starts):
        if s > 0 and deadline.expired("heuristic"):
            break
        cost = np.zeros((prob.n_booms, prob.n_sites))
        cost[prob.pairs[:, 0], prob.pairs[:, 1]] = -prob.cone_cos
        if s > 0:
            cost = rng.uniform(size=cost.shape)
        start = _assign(prob, cost)
        if start is None:  # no assignment at all: the instance is infeasible
            break
        cur, score, n = local_search(prob, start, deadline=deadline)
        evals += n
        optima[tuple(int(x) for x in cur)] = score
        if score > best_score:
            best, best_score = cur, score
    metric = best_score if best_score > -1e5 else -np.inf
    ranked = tuple(sorted(optima.items(), key=lambda kv: -kv[1]))
    return SearchResult(best, float(metric), evals, time.perf_counter() - t0, ranked,
                        timed_out=deadline.stopped_in is not None)
