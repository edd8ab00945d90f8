"""The planner's time limit is honoured by every phase (issue 16, section 3): tested with an
injected clock, never with wall-clock timings (those are in experiments/bench_time_limit.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from rbmc.models import Robot, hold_task, sample_cave
from rbmc.plan.stance import plan_stance
from rbmc.plan.stance.bnb import branch_and_bound
from rbmc.plan.stance.deadline import Deadline
from rbmc.plan.stance.heuristic import search
from rbmc.plan.stance.problem import build_problem
from rbmc.plan.stance.quality import site_qualities


class TickClock:
    """Every reading advances the time by ``tick`` s: a deterministic stand-in for work taking time."""

    def __init__(self, tick: float = 1.0):
        self.tick, self.t, self.reads = tick, 0.0, 0

    def __call__(self) -> float:
        self.reads += 1
        self.t += self.tick
        return self.t


def _problem(n_sites: int, seed: int = 0):
    robot = Robot()
    cave = sample_cave(n_sites, seed)
    task = hold_task(robot)
    return robot, cave, task, build_problem(robot, cave, task, site_qualities(robot, cave, task))


@pytest.fixture(scope="module")
def prob60():
    return _problem(60)


@pytest.fixture(scope="module")
def prob20():
    """A 20-site instance (its exact search takes about a second) and its unlimited optimum."""
    robot, cave, task, prob = _problem(20)
    inc = search(prob, n_starts=2, seed=0)
    starts = [(np.array(k), v) for k, v in inc.local_optima if v > -1e5]
    return prob, starts, branch_and_bound(prob, starts)


def test_local_search_stops_at_the_deadline(prob60):
    """An unbounded search takes many steps; with a clock that expires at its 3rd consultation the
    search stops after at most 2 steps of its first start and skips the second start."""
    *_, prob = prob60
    free = search(prob, n_starts=2, seed=0)
    clock = TickClock()
    dl = Deadline(3.5, clock)  # construction reads once: expires at the 3rd consultation
    res = search(prob, n_starts=2, seed=0, deadline=dl)
    assert res.timed_out and dl.stopped_in == "heuristic"
    assert dl.checks["heuristic"] <= 6  # the expiring consultation, then one per remaining loop level
    assert res.evaluations < free.evaluations
    assert res.pairs is not None  # the first start is always scored: an incumbent to report


def test_branch_and_bound_stops_and_reports_an_honest_bound(prob60):
    """An expired deadline: bnb stops at once with status time_limit, the incumbent it was given
    and an open bound >= the incumbent (never 'optimal')."""
    *_, prob = prob60
    inc = search(prob, n_starts=2, seed=0)
    starts = [(np.array(k), v) for k, v in inc.local_optima if v > -1e5]
    dl = Deadline(0.5, TickClock())
    res = branch_and_bound(prob, starts, deadline=dl)
    assert res.status == "time_limit" and dl.stopped_in == "bnb"
    assert res.metric == pytest.approx(max(v for _, v in starts))
    assert res.bound >= res.metric and res.gap > 0


@pytest.mark.parametrize("budget", [3, 6, 12, 40])
def test_branch_and_bound_checks_inside_an_expansion(prob20, budget):
    """With a clock that expires after ``budget`` readings, bnb stops after exactly that many
    consultations (within its expansion levels and leaf batches too, not only between
    expansions) and its bound stays valid: >= the proven optimum of an unlimited run."""
    prob, starts, full = prob20
    assert full.status == "optimal"
    dl = Deadline(budget + 0.5, TickClock())
    res = branch_and_bound(prob, starts, deadline=dl)
    if res.status == "time_limit":
        assert dl.checks["bnb"] <= budget + 1  # stopped at the first consultation past the limit
        assert res.bound >= full.metric * (1 - 1e-9)
        assert res.metric <= full.metric * (1 + 1e-9)
    else:  # finished inside the budget: then it must be the optimum
        assert res.status == "optimal" and res.metric == pytest.approx(full.metric, rel=1e-9)
        assert dl.checks["bnb"] <= budget


def test_plan_stance_every_phase_consults_the_deadline(prob20):
    """Each consultation 'takes' 1 s; with a 30 s limit the fast planner stops inside the limit's
    consultations, says time_limit (never optimal) and reports which phases consulted it."""
    robot, cave, task = Robot(), sample_cave(20, 0), hold_task(Robot())
    clock = TickClock(1.0)
    plan = plan_stance(robot, cave, task, "optimal", time_limit=30, clock=clock)
    dl = plan.details["deadline"]
    assert plan.status == "time_limit" and plan.status != "optimal"
    assert dl["stopped_in"] in ("heuristic", "bnb")
    assert dl["checks"].get("heuristic", 0) >= 1
    # one reading per consultation: the limit is reached at the 30th, then each later phase looks once
    assert sum(dl["checks"].values()) <= 30 + 2 and set(dl["checks"]) == {"heuristic", "bnb"}
    unlimited = plan_stance(robot, cave, task, "optimal", time_limit=1e5)
    assert unlimited.details["deadline"]["stopped_in"] is None
    assert plan.metric <= unlimited.metric * (1 + 1e-9)
    assert {"heuristic", "bnb"} <= set(unlimited.details["deadline"]["checks"])


@pytest.mark.parametrize("method,formulation,phase", [("optimal", "paper", "paper")])
def test_milp_solvers_get_the_time_left(monkeypatch, method, formulation, phase):
    """The MILP solve is given the time left after the build, and none when the build used it all."""
    import rbmc.plan.stance.api as api

    seen = []

    def fake_solve(problem, solver, time_limit, **kw):
        seen.append(time_limit)
        from rbmc.plan.stance.solve import MilpOutcome

        return MilpOutcome("time_limit", math.nan, math.nan, math.inf, False, 0.0, "fake")

    monkeypatch.setattr(api, "solve_milp", fake_solve)
    robot, cave, task = Robot(), sample_cave(10, 0), hold_task(Robot())
    clock = TickClock(1.0)
    plan = plan_stance(robot, cave, task, method, formulation=formulation, time_limit=100, clock=clock)
    assert len(seen) == 1 and 0 < seen[0] < 100  # less than the limit: the clock advanced before the solve
    assert plan.details["deadline"]["checks"][phase] == 1
    seen.clear()
    plan = plan_stance(robot, cave, task, method, formulation=formulation, time_limit=1.0, clock=TickClock(1.0))  # used up before the solve
    assert seen == [] and plan.status == "time_limit"


def test_naive_branch_and_bound_honours_the_deadline():
    """The naive planner's LP branch-and-bound consults the deadline before every node LP: used up
    before the solve gives no stance; expiring mid-search gives "time_limit", never "feasible"."""
    robot, cave, task = Robot(), sample_cave(20, 1), hold_task(Robot())
    plan = plan_stance(robot, cave, task, "naive", time_limit=1.0, clock=TickClock(1.0))
    assert plan.status == "time_limit" and np.all(plan.assignment == -1)
    full = plan_stance(robot, cave, task, "naive", time_limit=1e5)
    assert full.status == "feasible" and full.details["deadline"]["stopped_in"] is None
    assert full.details["naive_nodes"] > 3  # this instance branches, so a 3-tick budget stops inside the search
    cut = plan_stance(robot, cave, task, "naive", time_limit=6.0, clock=TickClock(1.0))
    assert cut.status == "time_limit" and cut.details["deadline"]["stopped_in"] == "naive"
    assert cut.details["naive_nodes"] < full.details["naive_nodes"]
