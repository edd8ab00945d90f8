"""The exact search's LP phase (``rbmc.plan.stance.lpbound``, ``bnb``'s ``lp_space``) against
brute-force enumeration of every assignment, scored by rbmc.wrench.stance_metric in JAX (an
implementation independent of the search's closed form and of the LP).

The phase only runs on large instances by default; here it is forced on small ones
(``lp_space=0``), where enumeration is cheap."""

import functools
import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

jax.config.update("jax_enable_x64", True)

from rbmc.plan.stance import bnb, fast, plan_stance, site_qualities  # noqa: E402
from rbmc.plan.stance.cuts import stance_facets  # noqa: E402
from rbmc.plan.stance.lpbound import CutLP, dive  # noqa: E402
from rbmc.plan.stance.problem import build_problem  # noqa: E402
from tests.helpers import batched_metric, small_case  # noqa: E402

RTOL = 1e-6  # the search's relative tolerance is MIP_REL_GAP / 2 = 5e-7
_B = 2048
_metric = batched_metric()


def enumerate_pairs(robot, cave, task, prob):
    """Every assignment of distinct allowed sites as pair indices (n, n_booms) and its metric (n,)."""
    cands = [prob.candidates(i) for i in range(robot.n_booms)]
    P = np.array([p for p in itertools.product(*cands) if len(set(prob.site_of[list(p)])) == len(p)], np.int64)
    S, U = cave.positions[prob.site_of[P]], prob.upper[P]
    n, pad = len(P), -len(P) % _B
    S = np.concatenate([S, np.repeat(S[:1], pad, 0)])
    U = np.concatenate([U, np.repeat(U[:1], pad, 0)])
    args = [jnp.asarray(x) for x in (robot.attachments, task.positions, task.quats, task.wrenches, task.directions)]
    vals = np.concatenate([np.asarray(_metric(args[0], jnp.asarray(S[c:c + _B]), jnp.asarray(U[c:c + _B]), *args[1:]))
                           for c in range(0, len(S), _B)])[:n]
    return P, vals


CASES = [("hold", "cable", 9, 0), ("hold", "cable", 10, 1), ("hold", "boom", 10, 4), ("pick", "cable", 9, 3),
         ("pick", "boom", 10, 2)]


@pytest.fixture
def lp_always(monkeypatch):
    """plan_stance with the LP phase forced on (lp_space = 0)."""
    monkeypatch.setattr(fast, "branch_and_bound", functools.partial(bnb.branch_and_bound, lp_space=0))


@pytest.mark.parametrize("kind, morph, n_sites, seed", CASES)
def test_lp_phase_matches_enumeration(lp_always, kind, morph, n_sites, seed):
    robot, cave, task = small_case(kind, morph, n_sites, seed)
    prob = build_problem(robot, cave, task, site_qualities(robot, cave, task))
    P, vals = enumerate_pairs(robot, cave, task, prob)
    plan = plan_stance(robot, cave, task)
    assert plan.status == "optimal"
    np.testing.assert_allclose(plan.metric, vals.max(), rtol=RTOL)
    # the top-5 list: the five best metrics of the enumeration, best first
    top = plan_stance(robot, cave, task, top_k=5)
    m = np.array([c["metric"] for c in top.candidates])
    ref = np.sort(vals[vals >= 0])[::-1][:5]
    assert len(m) == len(ref)
    np.testing.assert_allclose(m, ref, rtol=RTOL, atol=1e-12)


@pytest.mark.parametrize("kind, morph, n_sites, seed", CASES[:3])
def test_lp_bound_bounds_every_completion(kind, morph, n_sites, seed):
    """At random partial assignments (every depth) the LP over a pool of valid cuts is >= the
    best metric of the enumerated completions, and is -inf only where none exists."""
    robot, cave, task = small_case(kind, morph, n_sites, seed)
    prob = build_problem(robot, cave, task, site_qualities(robot, cave, task))
    P, vals = enumerate_pairs(robot, cave, task, prob)
    pool = bnb.Pool(prob)
    for p in range(prob.n_poses):
        for k in range(prob.directions.shape[0]):
            pool.add(p, prob.directions[k].copy())
    rng = np.random.default_rng(seed)
    for i in rng.choice(len(P), 6, replace=False):  # exit facets of a few stances
        pool.add_stance(stance_facets(prob, P[i]))
    pool.flush()
    lp = CutLP(prob)
    lp.sync(pool.CT, pool.r)
    order = rng.permutation(robot.n_booms)
    for i in rng.choice(len(P), 12, replace=False):
        for d in range(robot.n_booms + 1):
            booms = order[:d]
            fixed = P[i][booms]
            done = np.all(P[:, booms] == fixed[None], axis=1)
            assert done.any()
            assert lp.bound(fixed) >= vals[done].max() - 1e-9 * abs(vals[done].max())
    # a boom forced onto a site another fixed boom holds: no completion, the LP is infeasible
    b0, b1 = order[0], order[1]
    both = np.intersect1d(prob.site_of[prob.candidates(b0)], prob.site_of[prob.candidates(b1)])
    if both.size:
        pi = prob.pair_index()
        assert lp.bound(np.array([pi[b0, both[0]], pi[b1, both[0]]])) == -np.inf


def test_dive_returns_an_allowed_stance():
    robot, cave, task = small_case("hold", "cable", 12, 0)
    prob = build_problem(robot, cave, task, site_qualities(robot, cave, task))
    pool = bnb.Pool(prob)
    for k in range(prob.directions.shape[0]):
        pool.add(0, prob.directions[k].copy())
    pool.flush()
    lp = CutLP(prob)
    lp.sync(pool.CT, pool.r)
    for rng in (None, np.random.default_rng(1)):
        pairs = dive(lp, rng)
        assert pairs is not None and pairs.shape == (robot.n_booms,)
        assert prob.boom_of[pairs].tolist() == list(range(robot.n_booms))
        assert np.unique(prob.site_of[pairs]).size == robot.n_booms


def test_small_instances_skip_the_lp_phase():
    """By default the phase leaves an instance below lp_space exactly as without it."""
    robot, cave, task = small_case("hold", "cable", 12, 1)
    prob = build_problem(robot, cave, task, site_qualities(robot, cave, task))
    from rbmc.plan.stance import heuristic

    inc = heuristic.search(prob, n_starts=6, seed=0)
    starts = [(np.array(k), v) for k, v in inc.local_optima if v > -1e5]
    a = bnb.branch_and_bound(prob, starts)
    b = bnb.branch_and_bound(prob, starts, lp_space=float("inf"))
    assert a.pairs.tolist() == b.pairs.tolist() and a.metric == b.metric and a.nodes == b.nodes
    assert a.tuples == b.tuples and a.cuts == b.cuts
