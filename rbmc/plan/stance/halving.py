"""Successive halving for best-arm identification on paired Bernoulli trials (pure numpy).

Candidates (arms) are scored on trials 0, 1, 2, ... of one trial stream, in rounds of growing
length: round r scores every surviving candidate on the trials [n_{r-1}, n_r) with
n_r = min(ceil(first * growth^r), max_trials), the SAME trial indices for every survivor (paired:
e.g. the same sampled tasks and strengths), through the callback

    score(candidate_indices (m,) int, trial_indices (t,) int) -> successes (m, t) bool.

After each round every survivor i has k_i successes in n_r trials and a Wilson interval
[lo_i, hi_i] (``rbmc.stats.wilson``) at the per-interval level 1 - alpha / (R n), where
alpha = 1 - confidence, n the number of candidates and R the number of rounds the schedule can
have. By the union (Bonferroni) bound over the R n intervals (each arm, each round), with
probability >= confidence every interval ever computed contains its arm's true success
probability. A survivor is dropped when hi_i < max_j lo_j (the leader: the survivor with the
highest lower bound). On that event the true best arm is never dropped (its hi >= p_best >=
p_leader >= lo_leader), so when one candidate remains it is the best one with probability >=
confidence.

With a ``tolerance`` eps > 0 the search also stops once the leader is eps-good: when
lo_leader >= hi_j - eps for every other survivor j. On the same event the leader is then within
eps of the best arm (p_leader >= lo_leader >= hi_best - eps >= p_best - eps, or it is the best),
so arms that are equal, or too close to tell apart in the trials the schedule allows, stop
costing trials once their intervals are narrow enough. The search stops when one candidate
remains, when the leader is eps-good ("resolved" is True in both cases), when the schedule
reaches ``max_trials``, or when the next round would exceed ``budget`` candidate-trials in all
("resolved" False); it returns the leader (the survivor with the highest lower bound, fewest index on ties: without a
``batch`` all survivors have the same trial count, so the one with the most successes), which is
certified only if "resolved".

With a ``batch`` (the robust planner's: one evaluation chunk) the rounds after the first are
LUCB-style (Kalyanakrishnan et al., 2012): instead of every survivor, the leader and then the
survivors that still block the stop (those with hi_j - eps > lo_leader), highest upper bound
first and fewest trials first among equals, each advance to their next schedule level, as many
as fit ``batch`` candidate-trials (the leader and its strongest challenger always). Arms then have
different trial counts; each interval is still one of the R n of the union bound (arm i at a
schedule level), so the guarantees above hold. Candidates that all succeed in nearly every trial
(common for the top of a stance list) then cost one chunk per round instead of every candidate
at every level: only the leader must reach the trials its tolerance-good certificate needs.
A callback with a ``pairs(candidates (m,), trials (m,)) -> (m,) bool`` method is then called once
per round with every (candidate, trial) pair of the round.

With a ``prefer`` score per arm (higher is preferred, e.g. a stance's cone slack), the leader is
not the survivor with the highest lower bound but the most preferred survivor that can still be
certified (one that is not at ``max_trials`` while still blocked), and the stop certifies that
leader eps-good exactly as above. An arm that is not eps-good is dropped once the intervals
separate it from the best (its hi falls below the best lower bound), and the next preferred arm
leads. So among the arms that the schedule can certify eps-good, the result is the most preferred
one the drops leave; with probability >= confidence it is within eps of the best arm. When no
survivor can be certified, the highest lower bound is returned unresolved, as without ``prefer``.

The chosen arm's estimate k / n is biased upwards (it won a selection on these very trials):
evaluate it on a disjoint trial stream. Its ``ci`` is the plain Wilson interval at ``confidence``
(no selection correction).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from rbmc._validate import integer, number
from rbmc.errors import InputError
from rbmc.stats import wilson, z_two_sided


@dataclasses.dataclass(frozen=True)
class HalvingResult:
    """Outcome of ``successive_halving``.

    Attributes:
      chosen: index of the chosen candidate.
      estimate: its success rate k / n on the selection trials.
      ci: its Wilson interval at ``confidence`` (lo, hi).
      successes, trials: successes and trials spent per candidate (n_candidates,) int.
      survivors: candidates alive after each round, one index array per round.
      resolved: True when one candidate remained or the leader was certified ``tolerance``-good
        (the certified cases), False at the schedule's end or the budget.
      total_trials: candidate-trials spent in all (sum of ``trials``).
      spearman: Spearman rank correlation between ``metric`` and the success estimates
        successes / trials over all candidates (nan without a metric, with fewer than 2
        candidates, or when either ranking is constant).
      z: the per-interval normal quantile used for the drops (after the Bonferroni correction).
    """

    chosen: int
    estimate: float
    ci: tuple
    successes: np.ndarray
    trials: np.ndarray
    survivors: tuple
    resolved: bool
    total_trials: int
    spearman: float
    z: float


def schedule(first: int, growth: float, max_trials: int) -> list[int]:
    """Cumulative trial counts n_0 < n_1 < ... <= max_trials of the rounds (the last is max_trials)."""
    out, r = [], 0
    while not out or out[-1] < max_trials:
        n = min(int(math.ceil(first * growth ** r)), max_trials)
        if not out or n > out[-1]:
            out.append(n)
        r += 1
    return out


def _ranks(x: np.ndarray) -> np.ndarray:
    """Ranks 1..n with ties given their average rank."""
    order = np.argsort(x, kind="stable")
    ranks = np.empty(x.size)
    xs = x[order]
    i = 0
    while i < x.size:
        j = i
        while j + 1 < x.size and xs[j + 1] == xs[i]:
            j += 1
        ranks[order[i:j + 1]] = 0.5 * (i + j) + 1.0
        i = j + 1
    return ranks


def spearman(a, b) -> float:
    """Spearman rank correlation of two vectors (n,) (average ranks for ties); nan when n < 2 or a
    ranking is constant."""
    a, b = np.asarray(a, float).ravel(), np.asarray(b, float).ravel()
    if a.size != b.size:
        raise InputError(f"metric: {a.size} values for {b.size} candidates")
    if a.size < 2:
        return math.nan
    ra, rb = _ranks(a) - 0.5 * (a.size + 1), _ranks(b) - 0.5 * (b.size + 1)
    den = math.sqrt(float(ra @ ra) * float(rb @ rb))
    return float(ra @ rb) / den if den > 0 else math.nan


def _leader(alive: np.ndarray, k: np.ndarray, t: np.ndarray, z: float) -> int:
    """The survivor with the highest Wilson lower bound (the lowest index on ties)."""
    lo = [wilson(int(k[i]), int(t[i]), z)[0] for i in alive]
    return int(alive[int(np.argmax(lo))])


def _blockers(ci: np.ndarray, lead: int, tolerance: float) -> np.ndarray:
    """Positions (into ``ci``) of the survivors that keep ``lead`` from being certified."""
    others = np.delete(np.arange(ci.shape[0]), lead)
    return others[ci[others, 1] - tolerance > ci[lead, 0]] if tolerance > 0 else others


def _lead(alive, ci, t, top: int, tolerance: float, max_trials: int, prefer):
    """(leader position, its blockers) among the survivors: without ``prefer`` the highest lower
    bound (``top``); with it the most preferred survivor that is certified or can still advance
    (higher lower bound first among equal scores); (None, None) when none can."""
    if prefer is None:
        return top, _blockers(ci, top, tolerance)
    for pos in np.lexsort((-ci[:, 0], -prefer[alive])):
        blockers = _blockers(ci, int(pos), tolerance)
        if blockers.size == 0 or t[alive[pos]] < max_trials:
            return int(pos), blockers
    return None, None


def _fill(order: np.ndarray, t: np.ndarray, levels: list[int], batch: int) -> np.ndarray:
    """The first arms of ``order`` whose next-level trials fit ``batch`` pairs in all (the
    first two always, so that the leader and its strongest challenger advance)."""
    out, used = [], 0
    for j, i in enumerate(order):
        if t[i] >= levels[-1]:
            continue
        c = next(v for v in levels if v > t[i]) - int(t[i])
        if len(out) >= 2 and used + c > batch:
            continue
        out.append(i)
        used += c
    return np.array(out, np.int64)


def _score_round(score, arms: np.ndarray, start: np.ndarray, stop: np.ndarray, k: np.ndarray) -> None:
    """Score each arm on its trials [start, stop) and add its successes to k (in place): one call
    of ``score.pairs`` for the whole round when the callback has it, else one ``score`` call per
    distinct trial range (paired: every arm of a call gets the same trial indices)."""
    if hasattr(score, "pairs"):
        cand = np.concatenate([np.full(b - a, i, np.int64) for i, a, b in zip(arms, start, stop)])
        trial = np.concatenate([np.arange(a, b, dtype=np.int64) for a, b in zip(start, stop)])
        out = np.asarray(score.pairs(cand.copy(), trial.copy()))
        if out.shape != cand.shape or out.dtype != np.bool_:
            raise InputError(f"score.pairs: returned {out.dtype} {out.shape}, expected bool ({cand.size},)")
        np.add.at(k, cand, out.astype(np.int64))
        return
    for a, b in sorted({(int(a), int(b)) for a, b in zip(start, stop)}):
        sel = arms[(start == a) & (stop == b)]
        out = np.asarray(score(sel.copy(), np.arange(a, b, dtype=np.int64)))
        if out.shape != (sel.size, b - a) or out.dtype != np.bool_:
            raise InputError(f"score: returned {out.dtype} {out.shape}, expected bool "
                             f"({sel.size}, {b - a}) (one row per candidate, one column per trial)")
        k[sel] += out.sum(axis=1)


def successive_halving(score, n_candidates: int, *, max_trials: int, confidence: float = 0.95, first: int = 64,
                       growth: float = 2.0, budget: int | None = None, metric=None,
                       tolerance: float = 0.0, batch: int | None = None, prefer=None) -> HalvingResult:
    """Best-arm identification by successive halving (module docstring).

    Args:
      score: callback (candidate_indices (m,) int64, trial_indices (t,) int64) -> (m, t) bool.
      n_candidates: number of arms, >= 1.
      max_trials: longest trial stream per candidate, integer >= 1.
      confidence: probability that the best arm is never dropped, in (0, 1).
      first: trials of the first round, integer in [1, max_trials]; growth: factor between rounds'
        cumulative counts, in (1, 1e3].
      budget: most candidate-trials in all (None: no limit), integer >= n_candidates * first.
      metric: the planner's metric per candidate (n_candidates,), for the rank correlation.
      tolerance: eps of the eps-good stop, a success probability in [0, 1) (0: stop only when one
        candidate remains).
      batch: None (every survivor advances each round, all on the same trials) or the most
        candidate-trials per round after the first: the leader and the survivors that block the
        stop, highest upper bound first, advance one schedule level each (module docstring).
      prefer: None, or a finite score per candidate (n_candidates,), higher preferred: the leader
        is the most preferred survivor that can still be certified (module docstring).
    Returns:
      HalvingResult.
    """
    n = integer("n_candidates", n_candidates, lo=1)
    max_trials = integer("max_trials", max_trials, lo=1)
    confidence = number("confidence", confidence, lo=0.0, hi=1.0, lo_open=True, hi_open=True)
    first = integer("first", first, lo=1, hi=max_trials)
    growth = number("growth", growth, lo=1.0, hi=1e3, lo_open=True)
    tolerance = number("tolerance", tolerance, lo=0.0, hi=1.0, hi_open=True)
    if batch is not None:
        batch = integer("batch", batch, lo=1)
    if budget is not None:
        budget = integer("budget", budget, lo=n * first)
    if metric is not None:
        metric = np.asarray(metric, float).ravel()
        if metric.size != n:
            raise InputError(f"metric: {metric.size} values for {n} candidates")
    if prefer is not None:
        prefer = np.asarray(prefer, float).ravel()
        if prefer.size != n or not np.all(np.isfinite(prefer)):
            raise InputError(f"prefer: expected {n} finite values (one per candidate), got {prefer.size}")
    levels = schedule(first, growth, max_trials)
    z = z_two_sided(1.0 - (1.0 - confidence) / (len(levels) * n))
    k = np.zeros(n, np.int64)
    t = np.zeros(n, np.int64)
    alive = np.arange(n)
    survivors, spent, resolved, advance = [], 0, False, alive
    while True:
        if spent:  # after a round: drop, stop, or choose the next round's arms
            ci = np.array([wilson(int(k[i]), int(t[i]), z) for i in alive])
            top = int(np.argmax(ci[:, 0]))
            keep = ci[:, 1] >= ci[top, 0]
            alive, ci, top = alive[keep], ci[keep], int(np.sum(keep[:top]))
            survivors.append(alive.copy())
            lead, blockers = _lead(alive, ci, t, top, tolerance, max_trials, prefer)
            if lead is None:  # prefer: no survivor can be certified any more
                break
            if blockers.size == 0:  # one arm left, or the leader is tolerance-good
                resolved = True
                chosen = int(alive[lead])
                break
            if batch is None:
                advance = alive
            else:  # the leader, then the blockers with the highest upper bounds (fewest trials first)
                order = blockers[np.lexsort((alive[blockers], t[alive[blockers]], -ci[blockers, 1]))]
                advance = _fill(alive[np.concatenate([[lead], order])], t, levels, batch)
            advance = advance[t[advance] < max_trials]
            if advance.size == 0:
                break
        nxt = np.array([next(v for v in levels if v > t[i]) for i in advance], np.int64)
        cost = int(np.sum(nxt - t[advance]))
        if budget is not None and spent + cost > budget:
            break
        _score_round(score, advance, t[advance].copy(), nxt, k)
        t[advance] = nxt
        spent += cost
    if not resolved:
        chosen = _leader(alive, k, t, z)
    nc = int(t[chosen])
    est = k[chosen] / nc if nc else math.nan
    rate = np.where(t > 0, k / np.maximum(t, 1), np.nan)
    rho = spearman(metric, rate) if metric is not None and np.all(t > 0) else math.nan
    return HalvingResult(chosen, float(est), wilson(int(k[chosen]), nc, z_two_sided(confidence)), k, t,
                         tuple(survivors), resolved, int(spent), rho, float(z))
