"""The naive planner's LP branch-and-bound (rbmc.plan.stance.naive_bnb) against an independent
reference: the same MILP built by cvxpy (rbmc.plan.stance.naive) and solved by HiGHS's MIP solver
to a zero gap."""

from __future__ import annotations

import math

import cvxpy as cp
import numpy as np
import pytest

from rbmc.models import Robot, hold_task, pick_and_place_task, sample_cave
from rbmc.plan.stance import naive_bnb, plan_stance, site_qualities
from rbmc.plan.stance.deadline import unlimited
from rbmc.plan.stance.naive import naive_problem
from rbmc.plan.stance.problem import build_problem


def _milp(prob):
    problem, x = naive_problem(prob)
    problem.solve(solver=cp.HIGHS, mip_rel_gap=0.0, mip_abs_gap=1e-12)
    if problem.status == cp.INFEASIBLE:
        return None, math.nan
    chosen = np.flatnonzero(x.value > 0.5)
    return chosen, float(np.sum(prob.cone_cos[chosen]))


@pytest.mark.parametrize("n_sites, seed, task", [(10, 0, "hold"), (12, 3, "hold"), (15, 5, "pnp"), (20, 2, "hold")])
def test_branch_and_bound_equals_the_milp(n_sites, seed, task):
    robot = Robot() if task == "hold" else Robot(t_max=100.0)
    cave = sample_cave(n_sites, seed)
    t = hold_task(robot) if task == "hold" else pick_and_place_task(robot)
    prob = build_problem(robot, cave, t, site_qualities(robot, cave, t, "limit-surface"))
    ref_pairs, ref_obj = _milp(prob)
    res = naive_bnb.solve(prob, unlimited())
    assert res.status == "optimal" and res.nodes >= 1
    np.testing.assert_allclose(res.objective, ref_obj, rtol=1e-9)
    assert res.pairs.tolist() == ref_pairs.tolist()
    # the chosen stance carries the nominal wrench within its tension bounds
    g, w, up = prob.g[0][:, res.pairs], prob.wrenches[0], prob.upper[res.pairs]
    tens = cp.Variable(len(res.pairs))
    lp = cp.Problem(cp.Minimize(0), [g @ tens == w, tens >= 0, tens <= up])
    lp.solve(solver=cp.HIGHS)
    assert lp.status == cp.OPTIMAL


def test_unreachable_wrench_is_infeasible_for_both():
    robot = Robot()
    cave = sample_cave(10, 0)
    task = hold_task(robot).replace(wrenches=np.array([[0.0, 0.0, 1000.0, 0.0, 0.0, 0.0]]))
    prob = build_problem(robot, cave, task, np.ones((8, 10)))
    assert _milp(prob)[0] is None
    assert naive_bnb.solve(prob, unlimited()).status == "infeasible"
    plan = plan_stance(robot, cave, task, "naive")
    assert plan.status == "infeasible" and plan.metric == -math.inf


def test_runner_up_equals_the_milp_with_the_optimum_cut_off():
    robot = Robot()
    cave = sample_cave(12, 4)
    task = hold_task(robot)
    prob = build_problem(robot, cave, task, site_qualities(robot, cave, task, "limit-surface"))
    best = naive_bnb.solve(prob, unlimited())
    second = naive_bnb.solve(prob, unlimited(), exclude=[best.pairs])
    problem, x = naive_problem(prob)
    cut = cp.Problem(problem.objective, problem.constraints + [cp.sum(x[best.pairs]) <= prob.n_booms - 1])
    cut.solve(solver=cp.HIGHS, mip_rel_gap=0.0, mip_abs_gap=1e-12)
    ref = np.flatnonzero(x.value > 0.5)
    assert second.pairs.tolist() == ref.tolist() and second.pairs.tolist() != best.pairs.tolist()
    np.testing.assert_allclose(second.objective, float(np.sum(prob.cone_cos[ref])), rtol=1e-9)
    assert second.objective < best.objective
