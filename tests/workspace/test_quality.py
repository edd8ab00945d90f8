"""Quality metrics against LP/SOCP references, identities and the paper's check values."""

import math

import cvxpy as cp
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.optimize

jax.config.update("jax_enable_x64", True)

from rbmc.models import Cave, Robot  # noqa: E402
from rbmc.wrench import unit_wrenches  # noqa: E402
from rbmc.workspace import ball_radius, ellipsoid_scale, min_singular_value, task_polytope_metric  # noqa: E402

OPT = [4, 9, 12, 7, 15, 11, 14, 0]
NAIVE = [7, 1, 4, 10, 11, 17, 8, 2]
BASIS = np.concatenate([np.eye(6), -np.eye(6)])


@pytest.fixture(scope="module")
def setup():
    cave = Cave.load("tests/data/original-seed0-20-sites.json")
    robot = Robot()
    out = {}
    for name, asg in (("opt", OPT), ("naive", NAIVE)):
        g, _, _ = unit_wrenches(jnp.asarray(robot.attachments), jnp.asarray(cave.positions[asg]), jnp.zeros(3),
                                jnp.array([1.0, 0, 0, 0]))
        out[name] = np.asarray(g)
    return robot, out


def _in_zonotope(G, w):
    res = scipy.optimize.linprog(np.zeros(G.shape[1]), A_eq=G, b_eq=w, bounds=[(0, 1)] * G.shape[1], method="highs")
    return res.status == 0


def _torque_residual(G, w):
    t = cp.Variable(G.shape[1])
    prob = cp.Problem(cp.Minimize(cp.norm(G[3:] @ t - w[3:])), [G[:3] @ t == w[:3], t >= 0, t <= 1])
    prob.solve(solver=cp.CLARABEL)
    return math.inf if prob.status.startswith("infeasible") else float(prob.value)


def test_task_polytope_metric_reproduces_paper_check_values(setup):
    robot, g = setup
    w = jnp.asarray(robot.weight_wrench)
    assert float(task_polytope_metric(jnp.asarray(g["opt"] * 30), w, BASIS)) == pytest.approx(31.5461, abs=1e-4)
    assert float(task_polytope_metric(jnp.asarray(g["naive"] * 30), w, BASIS)) == pytest.approx(2.7438, abs=1e-4)


@pytest.mark.parametrize("length", [1.0, 0.5])
def test_ball_radius_is_tight_against_lp(setup, length):
    robot, g = setup
    G = g["opt"] * 30
    w = robot.weight_wrench
    d = np.array([1, 1, 1, 1 / length, 1 / length, 1 / length])
    r = float(ball_radius(jnp.asarray(G), jnp.asarray(w), length=length))
    assert r > 0
    rng = np.random.default_rng(0)
    for u in rng.normal(size=(12, 6)):  # the ball of radius r (scaled coordinates) is inside
        u /= np.linalg.norm(u)
        assert _in_zonotope(d[:, None] * G, d * w + 0.999 * r * u)
    # ... and no larger ball is: some direction leaves Z just beyond r (the nearest facet normal)
    from rbmc.wrench import facets
    f = facets(jnp.asarray(d[:, None] * G))
    c = np.asarray(f.normals) @ (d * w)
    slack = np.where(np.asarray(f.valid), np.minimum(np.asarray(f.hi) - c, c - np.asarray(f.lo)), np.inf)
    j = int(np.argmin(slack))
    sgn = 1.0 if np.asarray(f.hi)[j] - c[j] <= c[j] - np.asarray(f.lo)[j] else -1.0
    a = sgn * np.asarray(f.normals)[j]
    assert _in_zonotope(d[:, None] * G, d * w + 0.999 * r * a)
    assert not _in_zonotope(d[:, None] * G, d * w + 1.001 * r * a)


def test_ellipsoid_scale_is_ball_radius_in_stretched_coordinates(setup):
    robot, g = setup
    G, w = jnp.asarray(g["naive"] * 30), jnp.asarray(robot.weight_wrench)
    # {w + k E u} inside Z  <=>  ball of radius k about E^-1 w inside E^-1 Z
    E = np.diag([2.0, 1.0, 3.0, 0.2, 0.3, 0.1])
    k = float(ellipsoid_scale(G, w, jnp.asarray(E)))
    ref = float(ball_radius(jnp.asarray(np.linalg.inv(E)) @ G, jnp.asarray(np.linalg.inv(E)) @ w))
    assert k == pytest.approx(ref, rel=1e-10)
    assert float(ellipsoid_scale(G, w, jnp.eye(6))) == pytest.approx(float(ball_radius(G, w)), rel=1e-12)


def test_boom_task_metric_rays_end_on_the_boom_wrench_space_boundary(setup):
    robot, g = setup
    G = g["naive"] * 30
    w = robot.weight_wrench
    s = 8.0
    dirs = BASIS[[0, 2, 3, 10]]
    metric = jax.jit(lambda G, w, e: task_polytope_metric(G, w, e, shoulder=s))
    ks = [float(metric(jnp.asarray(G), jnp.asarray(w), jnp.asarray(e[None]))) for e in dirs]
    cable = float(task_polytope_metric(jnp.asarray(G), jnp.asarray(w), jnp.asarray(dirs)))
    assert min(ks) >= cable - 1e-9  # shoulder torques only add capacity
    for e, k in zip(dirs, ks):
        assert _torque_residual(G, w + k * (1 - 1e-5) * e) <= s + 1e-6
        assert _torque_residual(G, w + (k * (1 + 1e-3) + 1e-3) * e) > s


def test_boom_ball_radius_bounds(setup):
    robot, g = setup
    G, w = jnp.asarray(g["naive"] * 30), jnp.asarray(robot.weight_wrench)
    cable = float(ball_radius(G, w))
    boom = float(jax.jit(lambda G, w: ball_radius(G, w, shoulder=8.0))(G, w))
    assert boom >= cable - 1e-9
    # the ball about w of radius `boom` fits in Z + (0, tau) for some tau: a random sample of
    # its points is in the boom wrench space (SOCP)
    rng = np.random.default_rng(1)
    for u in rng.normal(size=(8, 6)):
        u /= np.linalg.norm(u)
        assert _torque_residual(np.asarray(G), np.asarray(w) + 0.999 * boom * u) <= 8.0 + 1e-6


def test_min_singular_value_matches_numpy(setup):
    _, g = setup
    for length in (1.0, 0.5):
        d = np.array([1, 1, 1, 1 / length, 1 / length, 1 / length])
        ref = np.linalg.svd(d[:, None] * g["opt"], compute_uv=False)[-1]
        assert float(min_singular_value(jnp.asarray(g["opt"]), length=length)) == pytest.approx(ref, rel=1e-12)
