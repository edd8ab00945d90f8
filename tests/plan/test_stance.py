"""Stance planners: the original code's seed-0 checks, the naive baseline, bad input, infeasible
instances, the plan cache, site qualities and the CLI."""

import json
import math
import os

import jax
import numpy as np
import pytest

jax.config.update("jax_enable_x64", True)

from rbmc.models import Cave, Robot, hold_task, sample_cave  # noqa: E402
from rbmc.models import limit_surface as ls  # noqa: E402
from rbmc.plan.stance import plan_stance, site_qualities  # noqa: E402
from rbmc.plan.stance.evaluate import reported_metric  # noqa: E402
from rbmc.plan.stance.problem import build_problem  # noqa: E402

DATA = os.path.join(os.path.dirname(__file__), "..", "data")
SEED0 = os.path.join(DATA, "original-seed0-20-sites.json")
SEED0_OPTIMAL = [4, 9, 12, 7, 15, 11, 14, 0]
SEED0_NAIVE = [7, 1, 4, 10, 11, 17, 8, 2]


@pytest.fixture(scope="module")
def seed0():
    robot = Robot()
    return robot, Cave.load(SEED0), hold_task(robot)


@pytest.mark.slow
def test_seed0_optimal_matches_original(seed0):
    robot, cave, task = seed0
    plan = plan_stance(robot, cave, task, "optimal")
    assert plan.status == "optimal" and plan.gap <= 1e-6
    # The original's optimum (HiGHS and MOSEK): metric 31.546 with [4, 9, 12, 7, 15, 11, 14, 0].
    # The MILP has ties (boom 6 can take site 2 or 14 at the same metric), so compare metrics and
    # check that the original assignment scores the same.
    ref = reported_metric(robot, cave, task, SEED0_OPTIMAL, np.full(8, 30.0))
    np.testing.assert_allclose(ref, 31.5461, atol=1e-4)
    np.testing.assert_allclose(plan.metric, ref, rtol=1e-6)
    # The planner's own assignment: 8 distinct sites of the 20, scoring the original's optimum
    # when re-scored independently (plan.metric is not trusted for it).
    a = plan.assignment.tolist()
    assert len(a) == 8 and len(set(a)) == 8 and all(0 <= s < cave.n_sites for s in a), a
    np.testing.assert_allclose(reported_metric(robot, cave, task, a, plan.upper), ref, rtol=1e-6)
    np.testing.assert_allclose(plan.upper, 30.0)
    assert plan.incumbent_source in ("heuristic", "solver")


@pytest.mark.slow
def test_seed0_pick_and_place_matches_original():
    # The original manip_task check: seed-0 20 sites, 4 poses (above pick, pick, above place,
    # place), 40.81 N each, T_max = 100 -> [10, 1, 13, 16, 2, 17, 5, 8], metric 57.54.
    from rbmc.models import pick_and_place_task

    robot = Robot(t_max=100.0)
    task = pick_and_place_task(robot)
    np.testing.assert_allclose(task.wrenches[1:, 2], 40.81, atol=1e-9)
    plan = plan_stance(robot, Cave.load(SEED0), task, "optimal")
    assert plan.status == "optimal"
    np.testing.assert_allclose(plan.metric, 57.54, atol=5e-3)
    assert plan.assignment.tolist() == [10, 1, 13, 16, 2, 17, 5, 8]


def test_seed0_naive_matches_original(seed0):
    robot, cave, task = seed0
    plan = plan_stance(robot, cave, task, "naive")
    prob = build_problem(robot, cave, task, np.ones((8, cave.n_sites)))
    pidx = prob.pair_index()

    def objective(assignment):  # sum_i d_i . n_i of the naive MILP
        return float(np.sum(prob.cone_cos[pidx[np.arange(8), assignment]]))

    # Ties: check the objective of our answer equals that of the original's [7, 1, 4, 10, 11, 17, 8, 2].
    np.testing.assert_allclose(objective(plan.assignment), objective(SEED0_NAIVE), rtol=1e-7)
    np.testing.assert_allclose(reported_metric(robot, cave, task, SEED0_NAIVE, np.full(8, 30.0)), 2.7438, atol=1e-4)
    assert math.isfinite(plan.metric) and plan.status == "feasible"


@pytest.mark.parametrize("kwargs, field", [
    ({"method": "best"}, "method"), ({"solver": "gurobi"}, "solver"), ({"quality": "perfect"}, "quality"),
    ({"formulation": "tight"}, "formulation"), ({"time_limit": 0.0}, "time_limit"),
    ({"time_limit": -1.0}, "time_limit"), ({"confidence": 1.5}, "confidence"),
])
def test_bad_parameters_name_the_field(kwargs, field):
    robot = Robot()
    cave = sample_cave(10, 0)
    kwargs = dict(kwargs)
    method = kwargs.pop("method", "optimal")
    with pytest.raises(ValueError, match=field):
        plan_stance(robot, cave, hold_task(robot), method, **kwargs)


@pytest.mark.parametrize("method, formulation", [("optimal", "fast"), ("optimal", "paper"), ("naive", "fast"),
                                                 ("heuristic", "fast")])
def test_fewer_sites_than_booms_is_infeasible(method, formulation):
    robot = Robot()
    cave = sample_cave(6, 0)
    plan = plan_stance(robot, cave, hold_task(robot), method, formulation=formulation)
    assert plan.status == "infeasible"
    assert plan.metric == -math.inf and np.all(plan.assignment == -1)


def test_unreachable_wrench_is_infeasible():
    # 10 sites, but a wrench far beyond 8 x 30 N: no stance can apply it; the MILP is infeasible.
    robot = Robot()
    cave = sample_cave(10, 0)
    task = hold_task(robot).replace(wrenches=np.array([[0.0, 0.0, 1000.0, 0.0, 0.0, 0.0]]))
    for formulation in ("fast", "paper"):
        plan = plan_stance(robot, cave, task, "optimal", formulation=formulation)
        assert plan.status == "infeasible", formulation


def test_optimal_at_least_naive_and_heuristic():
    robot = Robot()
    task = hold_task(robot)
    for seed in range(3):
        cave = sample_cave(10, seed)
        opt = plan_stance(robot, cave, task, "optimal")
        naive = plan_stance(robot, cave, task, "naive")
        heur = plan_stance(robot, cave, task, "heuristic")
        assert opt.status == "optimal"
        assert opt.metric >= naive.metric - 1e-9 * abs(opt.metric)
        assert opt.metric >= heur.metric - 1e-9 * abs(opt.metric)


def test_cache_returns_the_same_plan(tmp_path):
    robot = Robot()
    cave = sample_cave(10, 1)
    task = hold_task(robot)
    a = plan_stance(robot, cave, task, "optimal", cache_dir=tmp_path)
    files = [f for f in os.listdir(tmp_path) if f.endswith(".json")]
    assert len(files) == 1 and not [f for f in os.listdir(tmp_path) if f.endswith(".tmp")]
    b = plan_stance(robot, cave, task, "optimal", cache_dir=tmp_path)
    assert b.cached and not a.cached
    np.testing.assert_array_equal(a.assignment, b.assignment)
    assert a.metric == b.metric and a.status == b.status
    # A different input (the method) is a different key.
    plan_stance(robot, cave, task, "naive", cache_dir=tmp_path)
    assert len([f for f in os.listdir(tmp_path) if f.endswith(".json")]) == 2


def test_limit_surface_quality_matches_the_model():
    robot = Robot()
    cave = sample_cave(12, 3)
    task = hold_task(robot)
    q = site_qualities(robot, cave, task, "limit-surface", confidence=0.95)
    assert q.shape == (8, 12) and np.all((q >= 0) & (q <= 1))
    # By hand for boom 2, site 5: pull direction = site -> attachment (body at the origin).
    i, j = 2, 5
    pull = robot.attachments[i] - cave.positions[j]
    pull /= np.linalg.norm(pull)
    theta = math.acos(np.clip(pull @ cave.normals[j], -1, 1))
    fn, ft = cave.normal_force[j], cave.transverse_force[j]
    mu = fn * ft / math.sqrt(ft**2 * math.cos(theta) ** 2 + fn**2 * math.sin(theta) ** 2) if theta <= math.pi / 2 else 0
    sig = cave.normal_stdev[j] + theta / (math.pi / 2) * (cave.transverse_stdev[j] - cave.normal_stdev[j])
    want = np.clip((mu - 1.6448536269514722 * sig) / robot.t_max, 0, 1)
    np.testing.assert_allclose(q[i, j], want, rtol=1e-9)
    np.testing.assert_allclose(q, np.asarray(ls.site_quality(*ls.strength(
        ls.pull_angle(np.asarray(-(cave.positions[None] - robot.attachments[:, None])
                                 / np.linalg.norm(cave.positions[None] - robot.attachments[:, None], axis=-1,
                                                  keepdims=True)), cave.normals[None]),
        cave.normal_force, cave.transverse_force, cave.normal_stdev, cave.transverse_stdev), robot.t_max, 0.95)))
    plan = plan_stance(robot, cave, task, "optimal", quality="limit-surface")
    unit = plan_stance(robot, cave, task, "optimal", quality="unit")
    np.testing.assert_allclose(plan.upper, robot.t_max * q[np.arange(8), plan.assignment])
    # Weaker sites can only shrink the wrench space: the limit-surface optimum is no better.
    assert plan.metric <= unit.metric * (1 + 1e-9)


def test_cli_plan_sites(tmp_path, capfd):
    from rbmc.cli import main

    out = tmp_path / "plan.json"
    rc = main(["plan", "--sites", SEED0, "--method", "naive", "--json", str(out), "--time-limit", "60"])
    assert rc == 0
    d = json.loads(out.read_text())
    assert set(["assignment", "metric", "status", "gap", "solve_time_s"]) <= set(d)
    assert len(d["assignment"]) == 8 and d["status"] == "feasible"
    np.testing.assert_allclose(d["metric"], 2.7438, atol=1e-3)
    printed = capfd.readouterr()
    assert "HiGHS" not in printed.out and "HiGHS" not in printed.err
    assert "naive" in printed.out and "2.7438" in printed.out


def test_cli_bad_input_is_one_line(capfd):
    from rbmc.cli import main

    assert main(["plan", "--sites", SEED0, "--solver", "cplex"]) == 2
    err = capfd.readouterr().err
    assert "solver" in err and len(err.strip().splitlines()) == 1
    assert main(["plan", "--sites", SEED0, "--time-limit", "0"]) == 2
    assert "time_limit" in capfd.readouterr().err
