"""Top-K stances of the exact search against brute-force enumeration of every assignment (scored
by rbmc.wrench.stance_metric in JAX, an implementation independent of the search's closed form)."""

import itertools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

jax.config.update("jax_enable_x64", True)

from rbmc.errors import InputError  # noqa: E402
from rbmc.models import Robot, hold_task, pick_and_place_task, sample_cave  # noqa: E402
from rbmc.plan.stance import plan_stance, site_qualities  # noqa: E402
from rbmc.plan.stance.problem import build_problem  # noqa: E402
from tests.helpers import batched_metric, small_case  # noqa: E402

RTOL = 1e-6  # the search's relative tolerance is MIP_REL_GAP / 2 = 5e-7
_B = 2048
_metric = batched_metric()

make = small_case


def enumerate_all(robot, cave, task, prob):
    """Every assignment of distinct allowed sites (n, n_booms) and its metric (n,) with the
    problem's tension bounds."""
    cands = [prob.site_of[prob.candidates(i)] for i in range(robot.n_booms)]
    A = np.array([a for a in itertools.product(*cands) if len(set(a)) == len(a)], np.int64)
    if A.size == 0:
        return np.zeros((0, robot.n_booms), np.int64), np.zeros(0)
    up_of = np.zeros((robot.n_booms, cave.n_sites))
    up_of[prob.boom_of, prob.site_of] = prob.upper
    U = up_of[np.arange(robot.n_booms)[None], A]
    n, pad = len(A), -len(A) % _B
    S = np.concatenate([cave.positions[A], np.repeat(cave.positions[A[:1]], pad, 0)])
    U = np.concatenate([U, np.repeat(U[:1], pad, 0)])
    args = [jnp.asarray(x) for x in (robot.attachments, task.positions, task.quats, task.wrenches, task.directions)]
    vals = np.concatenate([np.asarray(_metric(args[0], jnp.asarray(S[c:c + _B]), jnp.asarray(U[c:c + _B]), *args[1:]))
                           for c in range(0, len(S), _B)])[:n]
    return A, vals


def check_top(plan, A, vals, k, gap=None):
    """plan.candidates is the k best (within gap) of the enumeration, up to ties within RTOL."""
    assert plan.status == "optimal"
    ok = vals >= 0
    A, vals = A[ok], vals[ok]
    o = np.argsort(-vals, kind="stable")
    A, vals = A[o], vals[o]
    if gap is not None:
        keep = vals >= vals[0] - gap * abs(vals[0])
        A, vals = A[keep], vals[keep]
    n = min(k, len(vals))
    got = plan.candidates
    assert len(got) >= 1
    assert got[0]["assignment"] == plan.assignment.tolist() and got[0]["metric"] == plan.metric
    lookup = {tuple(a): v for a, v in zip(A.tolist(), vals)}
    keys = [tuple(c["assignment"]) for c in got]
    assert len(set(keys)) == len(keys)  # distinct
    m = np.array([c["metric"] for c in got])
    # the same metrics as the k best of the enumeration (ties may swap assignments of equal metric)
    if gap is None:
        assert len(got) == n
    else:  # at the gap's edge a stance within RTOL of the floor may be in or out
        assert abs(len(got) - n) <= np.sum(np.abs(vals - (vals[0] - gap * abs(vals[0]))) <= RTOL * abs(vals[0]))
    nn = min(len(got), n)
    np.testing.assert_allclose(m[:nn], vals[:nn], rtol=RTOL, atol=1e-12)
    assert np.all(np.diff(m) <= RTOL * abs(m[0]))  # best first
    for key, c in zip(keys, got):  # each candidate is scored correctly and is a real assignment
        np.testing.assert_allclose(c["metric"], lookup[key], rtol=1e-9, atol=1e-12)
    # nothing that beats the list's last entry by more than the tolerance is missing
    if len(got) == k:
        floor = m[-1] + RTOL * abs(m[0])
        assert {tuple(a) for a, v in zip(A.tolist(), vals) if v > floor} <= set(keys)


# (hold, cable, 10, 1) has 5 stances of metric >= 0: fewer than K = 20; the others more than 20
CASES = [("hold", "cable", 9, 0), ("hold", "cable", 10, 1), ("hold", "boom", 10, 4), ("pick", "cable", 9, 3),
         ("pick", "boom", 10, 2)]


@pytest.mark.parametrize("kind, morph, n_sites, seed", CASES)
def test_top_k_matches_enumeration(kind, morph, n_sites, seed):
    robot, cave, task = make(kind, morph, n_sites, seed)
    prob = build_problem(robot, cave, task, site_qualities(robot, cave, task))
    A, vals = enumerate_all(robot, cave, task, prob)
    assert np.sum(vals >= 0) >= 5
    base = plan_stance(robot, cave, task)
    assert base.candidates == () and "candidates" not in base.to_dict()
    np.testing.assert_allclose(base.metric, vals.max(), rtol=RTOL)
    for k in (5, 20):
        plan = plan_stance(robot, cave, task, top_k=k)
        np.testing.assert_allclose(plan.metric, base.metric, rtol=RTOL)
        check_top(plan, A, vals, k)
    # a gap whose floor lies halfway between the 4th and 5th distinct metrics (none at the edge)
    u = np.unique(vals[vals >= 0])[::-1]
    j = min(3, u.size - 2)
    gap = (u[0] - 0.5 * (u[j] + u[j + 1])) / u[0]
    plan = plan_stance(robot, cave, task, top_k=10_000, top_gap=gap)
    check_top(plan, A, vals, 10_000, gap=gap)
    assert len(plan.candidates) == np.sum(vals >= u[j]) > 1


def test_top_k_one_is_the_plain_plan():
    robot, cave, task = make("hold", "cable", 10, 0)
    a = plan_stance(robot, cave, task)
    b = plan_stance(robot, cave, task, top_k=1, top_gap=None)
    assert a.assignment.tolist() == b.assignment.tolist() and a.metric == b.metric and a.bound == b.bound
    assert a.gap == b.gap and a.details["nodes"] == b.details["nodes"]


def test_top_k_cached_round_trip(tmp_path):
    robot, cave, task = make("hold", "cable", 9, 0)
    p = plan_stance(robot, cave, task, top_k=5, cache_dir=tmp_path)
    q = plan_stance(robot, cave, task, top_k=5, cache_dir=tmp_path)
    assert q.cached and q.candidates == p.candidates
    r = plan_stance(robot, cave, task, cache_dir=tmp_path)  # another key: planned afresh, no list
    assert not r.cached and r.candidates == ()


@pytest.mark.parametrize("kw, field", [({"top_k": 0}, "top_k"), ({"top_k": 2.5}, "top_k"),
                                       ({"top_k": 10 ** 6}, "top_k"), ({"top_gap": -0.1}, "top_gap"),
                                       ({"top_gap": math.nan}, "top_gap"),
                                       ({"top_k": 3, "method": "naive"}, "top_k"),
                                       ({"top_k": 3, "formulation": "paper"}, "top_k"),
                                       ({"top_gap": 0.1, "method": "heuristic"}, "top_gap")])
def test_top_k_options_are_validated(kw, field):
    robot, cave, task = make("hold", "cable", 9, 0)
    with pytest.raises(InputError, match=field):
        plan_stance(robot, cave, task, **kw)


def test_cached_candidates_are_validated(tmp_path):
    from rbmc.plan.stance import api, cache

    robot, cave, task = make("hold", "cable", 9, 0)
    p = plan_stance(robot, cave, task, top_k=3, cache_dir=tmp_path)
    key = api._plan_key(robot, cave, task, "optimal", "fast", "unit", 0.95, "highs", 300.0, 0, 6, (3, None),
                        api.Margins())
    d = p.to_dict()
    bad = d["candidates"][1]["assignment"]
    d["candidates"][1]["assignment"] = [bad[0]] * len(bad)  # one site for every boom
    cache.store(tmp_path, key, d)
    q = plan_stance(robot, cave, task, top_k=3, cache_dir=tmp_path)
    assert not q.cached and "top-K candidate" in q.details["cache_rejected"]
    assert q.candidates == p.candidates
