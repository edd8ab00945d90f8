"""Successive halving on synthetic Bernoulli arms with known success probabilities."""

import math

import numpy as np
import pytest
from scipy import stats

from rbmc.errors import InputError
from rbmc.plan.stance.halving import schedule, spearman, successive_halving
from rbmc.stats import wilson, z_two_sided


def bernoulli_arms(p, max_trials, seed, common=False):
    """A paired score callback: trial t of arm c succeeds when U[t, c] < p[c] (common: one U[t]
    for every arm, i.e. common random numbers), and a log of every call."""
    rng = np.random.default_rng(seed)
    p = np.asarray(p)
    U = rng.random((max_trials, 1 if common else p.size))
    calls = []

    def score(cands, trials):
        calls.append((cands.copy(), trials.copy()))
        u = U[trials, 0][None, :] if common else U[trials][:, cands].T  # (1 or m, t)
        return np.broadcast_to(u, (cands.size, trials.size)) < p[cands][:, None]
    return score, calls


P = [0.62, 0.80, 0.70, 0.74, 0.50, 0.77]  # best arm: 1 (0.03 ahead of the runner-up)


@pytest.mark.parametrize("common", [False, True])
def test_picks_the_best_arm_at_the_stated_confidence(common):
    confidence, reps = 0.9, 200
    fails, resolved = 0, 0
    for seed in range(reps):
        score, _ = bernoulli_arms(P, 16384, seed, common)
        res = successive_halving(score, len(P), max_trials=16384, confidence=confidence, first=32)
        fails += res.chosen != 1
        resolved += res.resolved
    # failures ~ at most Binomial(reps, 1 - confidence): allow its 0.999 quantile
    bound = stats.binom.ppf(0.999, reps, 1 - confidence)
    assert fails <= bound, (fails, bound)
    assert resolved > reps // 2  # most runs end with one arm left, not at the budget


def test_uncorrected_intervals_would_fail_the_guarantee():
    """The same test can fail: a crude rule (pick the best of 32 trials) misses the best arm far
    more often than 10 %."""
    fails = 0
    for seed in range(200):
        score, _ = bernoulli_arms(P, 32, seed)
        res = successive_halving(score, len(P), max_trials=32, confidence=0.9, first=32)
        assert not res.resolved or res.chosen == 1
        fails += res.chosen != 1
    assert fails > 40


def test_trials_are_paired_and_counted():
    score, calls = bernoulli_arms(P, 2000, 7)
    metric = np.array([1.0, 6.0, 3.0, 4.0, 0.5, 5.0])  # ranks like P: rho = 1 if every estimate ranks alike
    res = successive_halving(score, len(P), max_trials=2000, confidence=0.95, first=50, growth=2.0, metric=metric)
    sched = schedule(50, 2.0, 2000)
    assert sched == [50, 100, 200, 400, 800, 1600, 2000]
    done = 0
    for (cands, trials), alive_before in zip(calls, [np.arange(len(P))] + list(res.survivors)):
        # every surviving arm is scored on the same, next trial indices
        np.testing.assert_array_equal(cands, alive_before)
        np.testing.assert_array_equal(trials, np.arange(done, done + trials.size))
        done += trials.size
    # trials per arm: the schedule's count of its last round; successes recounted independently
    assert res.total_trials == int(res.trials.sum()) == sum(c.size * t.size for c, t in calls)
    for c in range(len(P)):
        n_c = int(res.trials[c])
        assert n_c in sched
        rng = np.random.default_rng(7)
        U = rng.random((2000, len(P)))
        assert res.successes[c] == int(np.sum(U[:n_c, c] < P[c]))
    assert res.estimate == res.successes[res.chosen] / res.trials[res.chosen]
    assert res.ci == wilson(int(res.successes[res.chosen]), int(res.trials[res.chosen]), z_two_sided(0.95))
    rate = res.successes / res.trials
    assert res.spearman == pytest.approx(stats.spearmanr(metric, rate).statistic, abs=1e-12)
    # Bonferroni over rounds and arms
    assert res.z == pytest.approx(stats.norm.ppf(1 - 0.05 / (2 * len(sched) * len(P))), rel=1e-9)


def test_drops_follow_the_wilson_rule():
    score, calls = bernoulli_arms(P, 1024, 3)
    res = successive_halving(score, len(P), max_trials=1024, confidence=0.95, first=16)
    alive = np.arange(len(P))
    # recompute every round's drops from scratch, from the recorded calls' trial ranges
    rng = np.random.default_rng(3)
    U = rng.random((1024, len(P)))
    for (cands, trials), after in zip(calls, res.survivors):
        n_r = trials[-1] + 1
        ci = {c: wilson(int(np.sum(U[:n_r, c] < P[c])), int(n_r), res.z) for c in alive}
        lead = max(lo for lo, _ in ci.values())
        alive = np.array([c for c in alive if ci[c][1] >= lead])
        np.testing.assert_array_equal(after, alive)


def test_budget_stops_and_single_candidate():
    score, calls = bernoulli_arms(P, 10_000, 1)
    res = successive_halving(score, len(P), max_trials=10_000, first=100, budget=len(P) * 100 + 50)
    assert len(calls) == 1 and res.total_trials == 600 and not res.resolved
    one, calls = bernoulli_arms([0.3], 500, 2)
    r1 = successive_halving(one, 1, max_trials=500, first=100)
    assert r1.chosen == 0 and r1.trials.tolist() == [100] and r1.resolved and math.isnan(r1.spearman)


def test_spearman_ties_against_scipy():
    rng = np.random.default_rng(0)
    for _ in range(20):
        a, b = rng.integers(0, 4, 9).astype(float), rng.random(9)
        ref = stats.spearmanr(a, b).statistic
        got = spearman(a, b)
        assert (math.isnan(ref) and math.isnan(got)) or got == pytest.approx(ref, abs=1e-12)


@pytest.mark.parametrize("kw, field", [({"n_candidates": 0}, "n_candidates"), ({"confidence": 1.0}, "confidence"),
                                       ({"first": 0}, "first"), ({"growth": 1.0}, "growth"),
                                       ({"budget": 10}, "budget"), ({"metric": [1.0, 2.0]}, "metric"),
                                       ({"max_trials": 0}, "max_trials")])
def test_options_are_validated(kw, field):
    score, _ = bernoulli_arms(P, 100, 0)
    args = dict(n_candidates=len(P), max_trials=100, first=10) | kw
    with pytest.raises(InputError, match=field):
        successive_halving(score, **args)


def test_bad_callback_output_is_named():
    with pytest.raises(InputError, match="score"):
        successive_halving(lambda c, t: np.zeros((c.size, t.size)), 3, max_trials=10, first=5)


P_CLOSE = [0.95, 0.949, 0.90, 0.946, 0.60, 0.948, 0.80, 0.93]  # best 0.95; four arms within 0.005 of it


@pytest.mark.parametrize("common", [False, True])
def test_tolerance_returns_an_eps_good_arm_at_the_stated_confidence(common):
    """Arms too close to separate within max_trials: with eps = 0.02 the search stops early,
    certified (resolved), and the chosen arm is within eps of the best in >= confidence of the
    runs; without a tolerance it runs the whole schedule unresolved."""
    confidence, eps, reps, max_trials = 0.9, 0.02, 100, 32768
    bad, spent_eps, spent_none = 0, [], []
    for seed in range(reps):
        score, _ = bernoulli_arms(P_CLOSE, max_trials, seed, common)
        res = successive_halving(score, len(P_CLOSE), max_trials=max_trials, confidence=confidence, first=64,
                                 tolerance=eps)
        assert res.resolved
        assert res.trials.max() < max_trials  # stopped before the schedule's end
        bad += P_CLOSE[res.chosen] < max(P_CLOSE) - eps
        spent_eps.append(res.total_trials)
        if seed < 10:
            score, _ = bernoulli_arms(P_CLOSE, max_trials, seed, common)
            ref = successive_halving(score, len(P_CLOSE), max_trials=max_trials, confidence=confidence, first=64)
            assert not ref.resolved and ref.trials.max() == max_trials
            spent_none.append(ref.total_trials)
    assert bad <= stats.binom.ppf(0.999, reps, 1 - confidence), bad
    assert np.mean(spent_eps) < 0.5 * np.mean(spent_none)


def test_tolerance_stop_rule_on_known_counts():
    """The stop rule by hand: two all-success arms stop as soon as the Wilson lower bound at
    the Bonferroni z is within eps of 1 (the other arm's upper bound), not before."""
    eps, first = 0.02, 64
    sched = schedule(first, 2.0, 4096)
    z = z_two_sided(1 - 0.05 / (len(sched) * 2))
    stop = next(n for n in sched if wilson(n, n, z)[0] >= wilson(n, n, z)[1] - eps)
    res = successive_halving(lambda c, t: np.ones((c.size, t.size), bool), 2, max_trials=4096, first=first,
                             tolerance=eps)
    assert res.resolved and res.chosen == 0 and int(res.trials[0]) == int(res.trials[1]) == stop
    assert stop == 512  # lo(n, n) = n / (n + z^2) with z ~ 2.9: 0.968 at 256, 0.984 at 512


def test_tolerance_is_validated():
    with pytest.raises(InputError, match="tolerance"):
        successive_halving(lambda c, t: np.ones((c.size, t.size), bool), 2, max_trials=64, tolerance=1.0)


class PairScore:
    """``bernoulli_arms`` as a pairs callback (the robust planner's protocol), logging each call."""

    def __init__(self, p, max_trials, seed):
        self.p = np.asarray(p)
        self.U = np.random.default_rng(seed).random((max_trials, self.p.size))
        self.calls, self.arms = [], []

    def __call__(self, cands, trials):  # the first round
        return self.pairs(np.repeat(cands, trials.size), np.tile(trials, cands.size)).reshape(cands.size, -1)

    def pairs(self, cand, trial):
        self.calls.append(cand.size)
        self.arms.append(np.unique(cand).size)
        return self.U[trial, cand] < self.p[cand]


@pytest.mark.parametrize("p", [P_CLOSE, P])
def test_batched_rounds_keep_the_guarantee_and_spend_less(p):
    """LUCB-style rounds (batch): the chosen arm is eps-good in >= confidence of the runs, every
    round after the first scores at most ``batch`` pairs (plus the leader's and its challenger's
    level when they alone exceed it), counts add up, and the trials spent are fewer than with
    every survivor advancing."""
    confidence, eps, reps, max_trials, batch = 0.9, 0.02, 100, 32768, 4096
    bad, spent, spent_all = 0, [], []
    for seed in range(reps):
        sc = PairScore(p, max_trials, seed)
        res = successive_halving(sc, len(p), max_trials=max_trials, confidence=confidence, first=64,
                                 tolerance=eps, batch=batch)
        bad += p[res.chosen] < max(p) - eps
        assert res.total_trials == int(res.trials.sum()) == sum(sc.calls)
        # over the batch only when the leader and its challenger alone exceed it
        assert all(c <= batch or a == 2 for c, a in zip(sc.calls[1:], sc.arms[1:]))
        for c in range(len(p)):  # successes recounted from the arm's own first trials
            assert res.successes[c] == int(np.sum(sc.U[:res.trials[c], c] < p[c]))
        spent.append(res.total_trials)
        if seed < 10:
            score, _ = bernoulli_arms(p, max_trials, seed)
            spent_all.append(successive_halving(score, len(p), max_trials=max_trials, confidence=confidence,
                                                first=64, tolerance=eps).total_trials)
    assert bad <= stats.binom.ppf(0.999, reps, 1 - confidence), bad
    assert np.mean(spent[:10]) < np.mean(spent_all)


def test_batched_rounds_on_equal_certain_arms_need_only_the_leader_certified():
    """64 arms that always succeed (the top of a stance list): the leader alone must reach the
    trials of its certificate (lo >= 1 - eps at 1024 trials with z ~ 3.9); the others stop early."""
    ones = type("Ones", (), {"__call__": lambda self, c, t: np.ones((c.size, t.size), bool),
                             "pairs": lambda self, c, t: np.ones(c.size, bool)})()
    res = successive_halving(ones, 64, max_trials=4096, first=64, tolerance=0.02, batch=4096)
    assert res.resolved and res.chosen == 0 and res.trials[0] == 1024
    assert res.total_trials <= 5 * 4096 < 64 * 1024


# prefer: arm 0 is the most preferred but 0.10 below the best; arms 1 and 2 are eps-good
# (0.99, 0.985 with eps = 0.02) and arm 2 is preferred over arm 1; arm 3 is 0.04 short.
P_PREFER = [0.89, 0.99, 0.985, 0.95]
PREFER = [3.0, 0.0, 2.0, 1.0]


@pytest.mark.parametrize("batch", [None, 512])
def test_prefer_returns_the_most_preferred_eps_good_arm(batch):
    """With a preference, the result is within eps of the best arm at the stated confidence, and
    it is the most preferred eps-good arm (2) in most runs; without one it is mostly arm 1 or 2,
    chosen by the lower bound alone."""
    confidence, eps, reps = 0.9, 0.02, 100
    not_good, preferred, plain_preferred = 0, 0, 0
    for seed in range(reps):
        score, _ = bernoulli_arms(P_PREFER, 8192, seed)
        res = successive_halving(score, 4, max_trials=8192, confidence=confidence, first=64, tolerance=eps,
                                 batch=batch, prefer=PREFER)
        assert res.resolved
        not_good += P_PREFER[res.chosen] < max(P_PREFER) - eps
        preferred += res.chosen == 2
        score, _ = bernoulli_arms(P_PREFER, 8192, seed)
        plain = successive_halving(score, 4, max_trials=8192, confidence=confidence, first=64, tolerance=eps,
                                   batch=batch)
        plain_preferred += plain.chosen == 2
    assert not_good <= stats.binom.ppf(0.999, reps, 1 - confidence)
    assert preferred >= 0.9 * reps, preferred
    assert plain_preferred < preferred  # the preference, not the intervals, picked arm 2


def test_prefer_without_a_certifiable_arm_returns_the_highest_lower_bound_unresolved():
    """Two arms 0.03 apart with eps = 0.02 and too few trials to separate them: the preferred
    (worse) arm cannot be certified, nor dropped; the result is the lower-bound leader, unresolved."""
    score, _ = bernoulli_arms([0.90, 0.93], 256, 0)
    res = successive_halving(score, 2, max_trials=256, confidence=0.9, first=64, tolerance=0.02, prefer=[1.0, 0.0])
    assert not res.resolved
    lo = [wilson(int(res.successes[i]), int(res.trials[i]), res.z)[0] for i in range(2)]
    assert res.chosen == int(np.argmax(lo))


def test_prefer_is_validated():
    score, _ = bernoulli_arms(P, 64, 0)
    with pytest.raises(InputError, match="prefer"):
        successive_halving(score, len(P), max_trials=64, prefer=[1.0, 2.0])
    with pytest.raises(InputError, match="prefer"):
        successive_halving(score, len(P), max_trials=64, prefer=[math.nan] * len(P))
