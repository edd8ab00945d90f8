"""Workspace membership, volumes and symmetry against independent references (HiGHS LP,
Clarabel SOCP, analytic geometry, Monte Carlo)."""

import itertools
import math

import cvxpy as cp
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg
import scipy.optimize

jax.config.update("jax_enable_x64", True)

from rbmc.models import Cave, Robot, cube_corners  # noqa: E402
from rbmc.plan.tension import wrench_margin_reference  # noqa: E402
from rbmc.wrench import facets, is_degenerate, unit_wrenches  # noqa: E402
from rbmc.workspace import (  # noqa: E402
    WorkspaceOptions, check_points, grid_points, grid_volume, inside_cylinder, body_corners,
    sample_volume, shoulder_margin, workspace,
)

OPT = [4, 9, 12, 7, 15, 11, 14, 0]
NAIVE = [7, 1, 4, 10, 11, 17, 8, 2]
NO_FILTERS = WorkspaceOptions(cone=False, cave="off")


@pytest.fixture(scope="module")
def cave():
    return Cave.load("tests/data/original-seed0-20-sites.json")


def _unit_g(robot, cave, asg, p):
    g, d, length = unit_wrenches(jnp.asarray(robot.attachments), jnp.asarray(cave.positions[asg]),
                                 jnp.asarray(p), jnp.array([1.0, 0.0, 0.0, 0.0]))
    return np.asarray(g), np.asarray(d), np.asarray(length)


def _lp_feasible(G, w, upper):
    """HiGHS: exists 0 <= t <= upper with G t = w."""
    res = scipy.optimize.linprog(np.zeros(G.shape[1]), A_eq=G, b_eq=w, bounds=[(0, u) for u in upper], method="highs")
    assert res.status in (0, 2), res.message
    return res.status == 0


def _socp_residual(G, w, upper):
    """Clarabel: min |G_tau t - w_tau| s.t. G_f t = w_f, 0 <= t <= upper (inf if infeasible)."""
    t = cp.Variable(G.shape[1])
    prob = cp.Problem(cp.Minimize(cp.norm(G[3:] @ t - w[3:])), [G[:3] @ t == w[:3], t >= 0, t <= upper])
    prob.solve(solver=cp.CLARABEL)
    return math.inf if prob.status.startswith("infeasible") else float(prob.value)


def test_workspace_facets_match_null_space_reference():
    # The workspace uses rbmc.wrench.facets (Laplace minors); the reference normal of each
    # 5-subset is the null space of those 5 generators by scipy's SVD (the construction the
    # workspace used before), its supports summed in numpy.
    key = jax.random.PRNGKey(3)
    for n in (6, 7, 8, 9):
        key, sub = jax.random.split(key)
        g = jax.random.normal(sub, (6, n))
        f = jax.jit(facets)(g)
        assert not bool(is_degenerate(g))
        gn = np.asarray(g)
        for row, S in enumerate(itertools.combinations(range(n), 5)):
            ref = scipy.linalg.null_space(gn[:, list(S)].T)[:, 0]
            sign = np.sign(ref @ np.asarray(f.normals[row]))
            assert abs(sign) == 1
            np.testing.assert_allclose(sign * np.asarray(f.normals[row]), ref, atol=1e-12)
            proj = ref @ gn
            # a flipped normal swaps the two supports: hi(-a) = -lo(a)
            hi = float(f.hi[row]) if sign > 0 else -float(f.lo[row])
            assert hi == pytest.approx(np.sum(np.maximum(proj, 0.0)), abs=1e-12)
        assert bool(np.all(np.asarray(f.valid)))


def test_rank_test_flags_rank_deficient_generators():
    g = np.array(jax.random.normal(jax.random.PRNGKey(0), (6, 8)))
    g[5] = 0.0  # no generator has a z-torque: rank 5
    assert bool(is_degenerate(jnp.asarray(g)))


def test_cable_membership_matches_highs_lp(cave):
    robot = Robot()
    rng = np.random.default_rng(0)
    # boxes around each stance's workspace (seen on a 1 m grid), so both answers occur often
    for asg, lo, hi in ((OPT, [-6, -6, -9], [6, 6, 6]), (NAIVE, [-5, -3, -9], [2, 2, 2])):
        pts = rng.uniform(lo, hi, (60, 3))
        chk = check_points(robot, cave, asg, pts, options=NO_FILTERS)
        n_in = 0
        for i, p in enumerate(pts):
            G, _, _ = _unit_g(robot, cave, asg, p)
            lp = _lp_feasible(G, robot.weight_wrench, np.full(8, robot.t_max))
            if abs(chk.margin[i]) > 1e-7:  # points on the boundary (to solver precision) may go either way
                assert bool(chk.wrench_ok[i]) == lp, (asg, p, chk.margin[i])
            n_in += lp
        assert 5 < n_in < 55  # the sample must exercise both answers


def test_boom_membership_matches_clarabel_socp(cave):
    robot = Robot(morphology="boom")
    shoulder = robot.total_shoulder()
    rng = np.random.default_rng(1)
    pts = rng.uniform(-8, 8, (300, 3))
    chk = check_points(robot, cave, NAIVE, pts, options=NO_FILTERS)
    # test every point the convex solve decided plus a few the cheap pass decided
    idx = np.concatenate([np.where(chk.solved)[0][:40], np.where(~chk.solved)[0][:15]])
    assert chk.solved.sum() >= 20
    agree = 0
    for i in idx:
        G, _, _ = _unit_g(robot, cave, NAIVE, pts[i])
        res = _socp_residual(G, robot.weight_wrench, np.full(8, robot.t_max))
        if abs(res - shoulder) > 1e-5:
            assert bool(chk.wrench_ok[i]) == (res <= shoulder), (pts[i], res, chk.margin[i])
            agree += 1
    assert agree >= 45
    assert not chk.undecided.any()


def test_shoulder_margin_brackets_and_agrees_with_tension_phase1(cave):
    robot = Robot(morphology="boom")
    rng = np.random.default_rng(2)
    pts = rng.uniform(-6, 6, (24, 3))
    w = jnp.asarray(robot.weight_wrench)
    margin = jax.jit(lambda g: shoulder_margin(facets(g), w, 8.0))
    n_checked = 0
    for p in pts:
        G, _, _ = _unit_g(robot, cave, OPT, p)
        m = margin(jnp.asarray(G * 30.0))
        assert float(m.lower) <= float(m.upper) + 1e-9
        assert float(m.upper) - float(m.lower) < 1e-2  # the barrier converged
        assert np.linalg.norm(m.tau) <= 8.0 + 1e-9
        ref, _ = wrench_margin_reference(G, np.asarray(w), np.full(8, 30.0), shoulder=8.0)
        if abs(ref) > 1e-5 and abs(float(m.lower)) > 1e-5:
            assert (float(m.lower) >= 0) == (ref >= 0), (p, float(m.lower), ref)
            n_checked += 1
    assert n_checked >= 18


def test_cave_volume_converges_to_analytic():
    # A unit cube (axis-aligned) fits in the cylinder y^2 + z^2 <= R^2, |x| <= L/2 iff its
    # centre has |x| <= L/2 - 1/2 and (|y| + 1/2)^2 + (|z| + 1/2)^2 <= R^2 (the farthest corner).
    # Cross-section area: 4 * int_0^{R - 1/2} (sqrt(R^2 - (y + 1/2)^2) - 1/2) dy.
    R, L = 3.0, 4.0
    area = 4 * scipy.integrate.quad(lambda y: math.sqrt(R * R - (y + 0.5) ** 2) - 0.5, 0, math.sqrt(R * R - 0.25) - 0.5)[0]
    exact = area * (L - 1.0)
    errs = []
    for h in (0.5, 0.25, 0.125):
        pts, shape = grid_points([[-2.5, 2.5], [-3.5, 3.5], [-3.5, 3.5]], h)
        corners = jax.vmap(lambda p: body_corners(p, jnp.array([1.0, 0, 0, 0]), jnp.ones(3)))(jnp.asarray(pts))
        inside = np.asarray(jnp.all(inside_cylinder(corners, jnp.zeros(3), jnp.array([1.0, 0, 0]), R, L), axis=1))
        vol = grid_volume(inside.reshape(shape), h)
        errs.append(abs(vol["volume"] - exact))
        assert abs(vol["volume"] - exact) <= vol["error"]  # the boundary-cell estimate covers the error
    # lattice counts of a closed set converge at first order (a layer of points sits on the
    # boundary): the error must roughly halve with h
    assert errs[1] < 0.7 * errs[0] and errs[2] < 0.7 * errs[1]
    assert errs[2] < 0.05 * exact


def test_wrench_volume_converges_to_monte_carlo(cave):
    robot = Robot()
    lim = [[-8, 8], [-8, 8], [-8, 8]]
    mc = sample_volume(robot, cave, OPT, limits=lim, n_samples=40000, seed=0, options=NO_FILTERS)
    diffs = []
    for h in (1.0, 0.5):
        ws = workspace(robot, cave, OPT, limits=lim, spacing=h, options=NO_FILTERS)
        d = abs(ws.volume["volume"] - mc["volume"])
        assert d <= ws.volume["error"] + 4 * mc["stderr"]
        diffs.append(d)
    assert diffs[1] < 4 * mc["stderr"] + 0.01 * mc["volume"]


def _symmetric_cave():
    # 8 sites at 8 * (corner direction), perturbed identically under y -> -y and x -> -x
    base = cube_corners(2.0) * np.array([5.0, 4.0, 3.0])
    base = base + np.abs(cube_corners(2.0)[:, :1]) * np.array([0.0, 0.0, 0.7])  # break z symmetry only
    n = len(base)
    return Cave(positions=base, normals=-base / np.linalg.norm(base, axis=1, keepdims=True),
                normal_force=np.full(n, 40.0), transverse_force=np.full(n, 20.0), normal_stdev=np.full(n, 3.0),
                transverse_stdev=np.full(n, 5.0), radius=10.0, length=40.0)


@pytest.mark.parametrize("morph", ["cable", "boom"])
def test_symmetric_stance_gives_symmetric_workspace(morph):
    cave = _symmetric_cave()
    robot = Robot(morphology=morph)
    ws = workspace(robot, cave, list(range(8)), limits=[[-3, 3], [-3, 3], [-3, 3]], spacing=0.5,
                   options=WorkspaceOptions(cone=True, cave="off"))
    m = ws.feasible.reshape(ws.shape)
    assert 20 < m.sum() < m.size - 20
    # reflections x -> -x and y -> -y map the stance (and the vertical wrench) onto itself
    np.testing.assert_array_equal(m, m[::-1, :, :])
    np.testing.assert_array_equal(m, m[:, ::-1, :])
    assert not np.array_equal(m, m[:, :, ::-1])  # gravity breaks z symmetry: the test can fail


def test_reach_and_cone_filters_match_brute_force(cave):
    robot = Robot()  # half-angle pi/2: the paper's cones
    pts = np.random.default_rng(3).uniform(-6, 6, (60, 3))
    chk = check_points(robot, cave, OPT, pts, options=WorkspaceOptions(cone=True, max_reach=21.0, cave="center"))
    for i, p in enumerate(pts):
        _, d, length = _unit_g(robot, cave, OPT, p)
        cos = np.sum(d * robot.cone_axes, axis=1)
        assert bool(chk.cone_ok[i]) == bool(np.all(cos >= math.cos(robot.cone_half_angle)))
        assert bool(chk.reach_ok[i]) == bool(np.all(length <= 21.0))
        assert bool(chk.cave_ok[i]) == bool(p[1] ** 2 + p[2] ** 2 <= 100 and abs(p[0]) <= 20)
    assert 0 < chk.cone_ok.sum() < len(pts) and 0 < chk.reach_ok.sum() < len(pts)
    assert np.array_equal(chk.feasible, chk.wrench_ok & chk.cone_ok & chk.reach_ok & chk.cave_ok)


def test_bad_input_names_the_field(cave):
    with pytest.raises(ValueError, match="grid.spacing"):
        grid_points([[0, 1]] * 3, 0.0)
    with pytest.raises(ValueError, match="options.cave"):
        WorkspaceOptions(cave="inside")
    with pytest.raises(ValueError, match="assignment"):
        check_points(Robot(), cave, [0, 0, 1, 2, 3, 4, 5, 6], np.zeros((1, 3)))
    with pytest.raises(ValueError, match="options.max_reach"):
        WorkspaceOptions(max_reach=-1.0)
