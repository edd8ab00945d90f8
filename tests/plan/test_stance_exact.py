"""The fast exact planner against two independent references: brute-force enumeration of every
assignment (scored by rbmc.wrench.stance_metric in JAX) and the paper's MILP (cvxpy + HiGHS)."""

import itertools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

jax.config.update("jax_enable_x64", True)

from rbmc.models import Robot, hold_task, pick_and_place_task, sample_cave  # noqa: E402
from rbmc.plan.stance import plan_stance, site_qualities  # noqa: E402
from rbmc.plan.stance.problem import build_problem  # noqa: E402
from rbmc.wrench import stance_metric  # noqa: E402

# The planners prove optimality within a relative gap of 1e-6; the metric itself is exact to ~1e-12.
RTOL = 1e-6


def _task(kind, robot):
    if kind == "hold":
        return hold_task(robot)
    # pick-and-place nearer the sites of a small cave, 4 poses
    return pick_and_place_task(robot, pick=(-1.0, 0.0, -3.0), place=(1.0, 0.0, -3.0))


def brute_force(robot, cave, task, quality="unit"):
    """Best metric over every assignment that respects the cones and one boom per site."""
    q = site_qualities(robot, cave, task, quality)
    prob = build_problem(robot, cave, task, q)
    cands = [prob.site_of[prob.candidates(i)] for i in range(robot.n_booms)]
    assigns = np.array([a for a in itertools.product(*cands) if len(set(a)) == len(a)], dtype=np.int64)
    if assigns.size == 0:
        return -math.inf, None
    upper = robot.t_max * q[np.arange(robot.n_booms)[None, :], assigns]
    n = len(assigns)
    pad = -n % CHUNK  # fixed batch shape: one compile per task shape for the whole module
    sites = np.concatenate([cave.positions[assigns], np.repeat(cave.positions[assigns[:1]], pad, 0)])
    upper = np.concatenate([upper, np.repeat(upper[:1], pad, 0)])
    args = tuple(jnp.asarray(a) for a in (robot.attachments, task.positions, task.quats, task.wrenches,
                                          task.directions))
    vals = np.concatenate([np.asarray(_batched(args[0], jnp.asarray(sites[c:c + CHUNK]), jnp.asarray(upper[c:c + CHUNK]), *args[1:]))
                           for c in range(0, len(sites), CHUNK)])[:n]
    return float(vals.max()), assigns[int(vals.argmax())]


CHUNK = 2048
_batched = jax.jit(jax.vmap(stance_metric, in_axes=(None, 0, 0, None, None, None, None)))


CASES = [(n, s, "hold", "unit") for n, s in [(9, 0), (9, 1), (9, 2), (10, 0), (10, 1), (10, 2), (10, 3)]] + \
        [(9, 3, "pick", "unit"), (10, 4, "pick", "unit"), (10, 5, "hold", "limit-surface")]


@pytest.mark.parametrize("n_sites, seed, kind, quality", CASES)
def test_fast_matches_enumeration(n_sites, seed, kind, quality):
    robot = Robot()
    cave = sample_cave(n_sites, seed)
    task = _task(kind, robot)
    ref, _ = brute_force(robot, cave, task, quality)
    plan = plan_stance(robot, cave, task, "optimal", quality=quality)
    if ref == -math.inf:
        assert plan.status == "infeasible"
        return
    assert plan.status == "optimal" and plan.gap <= 1e-6
    np.testing.assert_allclose(plan.metric, ref, rtol=RTOL)
    assert plan.metric <= ref * (1 + 1e-9)  # never above the true optimum


PAPER_CASES = [(n, s, "hold") for n in (8, 9, 10) for s in range(5)] + [(9, s, "pick") for s in range(3)] + \
              [(12, 0, "hold")]


@pytest.mark.slow
@pytest.mark.parametrize("n_sites, seed, kind", PAPER_CASES)
def test_fast_matches_paper_formulation(n_sites, seed, kind):
    robot = Robot()
    cave = sample_cave(n_sites, seed)
    task = _task(kind, robot)
    paper = plan_stance(robot, cave, task, "optimal", formulation="paper", time_limit=120)
    fast = plan_stance(robot, cave, task, "optimal", formulation="fast")
    assert paper.status == fast.status
    if paper.status == "infeasible":
        return
    assert paper.status == "optimal"
    np.testing.assert_allclose(fast.metric, paper.metric, rtol=RTOL)
    assert fast.metric <= paper.metric * (1 + RTOL)
    # and the answer is a valid stance: distinct sites, allowed pairs, upper = t_max q
    assert len(set(fast.assignment.tolist())) == robot.n_booms
    np.testing.assert_allclose(fast.upper, robot.t_max * fast.quality)


def test_heuristic_never_beats_optimal_and_reports_no_proof():
    robot = Robot()
    task = hold_task(robot)
    for seed in range(3):
        cave = sample_cave(10, seed)
        h = plan_stance(robot, cave, task, "heuristic")
        opt = plan_stance(robot, cave, task, "optimal")
        assert h.status in ("feasible", "infeasible") and math.isnan(h.gap)
        assert h.metric <= opt.metric * (1 + 1e-9)


class _SteppingClock:
    """A deadline clock for the search: each perf_counter() reading is 1 s later."""

    def __init__(self):
        self.t = 0.0

    def perf_counter(self):
        self.t += 1.0
        return self.t


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["hold", "pick"])
def test_search_settings_do_not_change_the_optimum(kind):
    # The cut subsets (h1 / hot / warm / pinned), the stop depths and the chunk size only change how much
    # work the search does, never its answer: every setting proves the same optimum, which the
    # paper MILP (HiGHS) confirms. A search stopped by its time limit reports "time_limit" with a
    # bound that is never below the optimum (the limit is made to expire on the search's own clock,
    # after two expansions: no race with the wall clock).
    from rbmc.plan.stance import heuristic
    from rbmc.plan.stance.bnb import branch_and_bound
    from rbmc.plan.stance.deadline import Deadline

    robot = Robot()
    cave = sample_cave(14, 7)
    task = _task(kind, robot)
    prob = build_problem(robot, cave, task, site_qualities(robot, cave, task, "unit"))
    starts = [(np.array(k), v) for k, v in heuristic.search(prob, n_starts=2).local_optima if v > -1e5]
    settings = [{}, dict(h1=1, hot_size=2, warm=3), dict(stops=(), warm_stops=()),
                dict(stops=(1, 2, 3, 4, 5, 6, 7), warm_stops=(3, 5), chunk=1, pin=False),
                dict(h1=50, hot_size=400, warm=1000)]
    metrics = []
    for kw in settings:
        res = branch_and_bound(prob, starts, time_limit=300, **kw)
        assert res.status == "optimal" and res.gap <= 1e-6
        metrics.append(res.metric)
    np.testing.assert_allclose(metrics, metrics[0], rtol=1e-12)
    paper = plan_stance(robot, cave, task, "optimal", formulation="paper", time_limit=300)
    assert paper.status == "optimal"
    np.testing.assert_allclose(metrics[0], paper.metric, rtol=RTOL)
    assert metrics[0] <= paper.metric * (1 + RTOL)
    clock = _SteppingClock()  # the search's own deadline clock: each reading is 1 s later (no wall-clock race)
    res = branch_and_bound(prob, [], deadline=Deadline(2.5, clock=clock.perf_counter))  # stops at the third check
    assert res.status == "time_limit" and res.bound >= metrics[0] * (1 - 1e-9)
