"""Chance constraints, cone margin and reach limit of the stance optimisation: the restricted
pairs and tension caps against an independent per-pair computation (scipy rotations and normal
quantiles, the limit-surface formulas written out), and the constrained optimum against
brute-force enumeration under the same constraints (scored by rbmc.wrench.stance_metric)."""

import itertools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats
from scipy.spatial.transform import Rotation

jax.config.update("jax_enable_x64", True)

from rbmc.errors import InputError  # noqa: E402
from rbmc.models import Robot, hold_task, pick_and_place_task, sample_cave  # noqa: E402
from rbmc.plan.stance import plan_stance, site_qualities  # noqa: E402
from rbmc.plan.stance.margins import Margins, check_margins, pose_bounds, restrict  # noqa: E402
from rbmc.plan.stance.problem import build_problem  # noqa: E402
from tests.helpers import batched_metric, small_case  # noqa: E402

RTOL = 1e-6
_metric = batched_metric()

make = small_case


def reference_limits(robot, cave, task, q, eps, margin, reach):
    """Per (boom, site), by loops: allowed (cone test with the margin, reach, positive chance
    cap) and the tension bound min(t_max q, cap)."""
    nb, ns = robot.n_booms, cave.n_sites
    allowed = np.ones((nb, ns), bool)
    upper = robot.t_max * np.array(q, float)
    z = stats.norm.ppf(1 - eps) if eps is not None else None
    for p in range(task.n_poses):
        w, x, y, zq = task.quats[p]
        R = Rotation.from_quat([x, y, zq, w]).as_matrix()
        for i in range(nb):
            att = task.positions[p] + R @ robot.attachments[i]
            axis = R @ robot.cone_axes[i]
            for j in range(ns):
                v = cave.positions[j] - att
                L = np.linalg.norm(v)
                d = v / L
                if d @ axis < math.cos(robot.cone_half_angle - margin) - 1e-12:
                    allowed[i, j] = False
                if reach is not None and L > reach:
                    allowed[i, j] = False
                if z is not None:
                    th = math.acos(np.clip(-d @ cave.normals[j], -1, 1))
                    fn, ft = cave.normal_force[j], cave.transverse_force[j]
                    sn, st = cave.normal_stdev[j], cave.transverse_stdev[j]
                    if th > math.pi / 2:
                        mu, sd = 0.0, 1.0
                    else:
                        mu = fn * ft / math.sqrt((ft * math.cos(th)) ** 2 + (fn * math.sin(th)) ** 2)
                        sd = sn + th / (math.pi / 2) * (st - sn)
                    cap = mu - z * sd
                    if cap <= 0:
                        allowed[i, j] = False
                    upper[i, j] = min(upper[i, j], cap)
    return allowed, upper


def brute_force(robot, cave, task, allowed, upper):
    cands = [np.flatnonzero(allowed[i]) for i in range(robot.n_booms)]
    A = np.array([a for a in itertools.product(*cands) if len(set(a)) == len(a)], np.int64)
    if A.size == 0:
        return -math.inf
    U = upper[np.arange(robot.n_booms)[None], A]
    args = [jnp.asarray(x) for x in (robot.attachments, task.positions, task.quats, task.wrenches, task.directions)]
    B, best = 2048, -math.inf
    for c in range(0, len(A), B):
        a, u = A[c:c + B], U[c:c + B]
        pad = B - len(a)  # fixed batch shape: one compile per task shape
        s = np.concatenate([cave.positions[a], np.repeat(cave.positions[a[:1]], pad, 0)])
        u = np.concatenate([u, np.repeat(u[:1], pad, 0)])
        v = np.asarray(_metric(args[0], jnp.asarray(s), jnp.asarray(u), *args[1:]))[:len(a)]
        best = max(best, float(v.max()))
    return best


# every case's constraints change the optimum; the last one leaves no feasible stance
CASES = [("hold", "cable", 10, 0, "unit", 0.05, 0.0, None), ("hold", "cable", 10, 0, "unit", None, 0.3, None),
         ("hold", "boom", 10, 2, "unit", None, 0.0, 17.0), ("pick", "cable", 10, 3, "unit", 0.3, 0.0, 22.0),
         ("hold", "cable", 10, 2, "limit-surface", 0.3, 0.1, None), ("pick", "boom", 9, 0, "unit", 0.2, 0.0, None),
         ("pick", "cable", 10, 3, "unit", 0.1, 0.05, 20.0)]


@pytest.mark.parametrize("kind, morph, n_sites, seed, quality, eps, margin, reach", CASES)
def test_constrained_optimum_matches_enumeration(kind, morph, n_sites, seed, quality, eps, margin, reach):
    robot, cave, task = make(kind, morph, n_sites, seed)
    q = site_qualities(robot, cave, task, quality)
    allowed, upper = reference_limits(robot, cave, task, q, eps, margin, reach)
    # the restricted problem has exactly the reference's pairs and tension bounds
    prob = restrict(build_problem(robot, cave, task, q), robot, cave, task, check_margins(robot, eps, margin, reach))
    ref_pairs = np.argwhere(allowed)
    np.testing.assert_array_equal(prob.pairs, ref_pairs)
    np.testing.assert_allclose(prob.upper, upper[allowed], rtol=1e-12, atol=1e-12)
    plain = plan_stance(robot, cave, task, quality=quality)
    plan = plan_stance(robot, cave, task, quality=quality, chance_epsilon=eps, cone_margin=margin, max_reach=reach)
    ref = brute_force(robot, cave, task, allowed, upper)
    if ref < 0:
        assert plan.status == "infeasible" or plan.metric < 0
        return
    assert plan.status == "optimal"
    np.testing.assert_allclose(plan.metric, ref, rtol=RTOL)
    assert plan.metric < plain.metric * (1 - 1e-3)  # the constraints bite
    a = plan.assignment
    assert np.all(allowed[np.arange(robot.n_booms), a])
    np.testing.assert_allclose(plan.upper, upper[np.arange(robot.n_booms), a], rtol=1e-12)


def test_defaults_leave_the_problem_alone(tmp_path):
    robot, cave, task = make("hold", "cable", 9, 0)
    prob = build_problem(robot, cave, task, site_qualities(robot, cave, task))
    assert restrict(prob, robot, cave, task, Margins()) is prob
    assert not check_margins(robot).active and not check_margins(robot, None, 0.0, None).active
    a = plan_stance(robot, cave, task, cache_dir=tmp_path)
    b = plan_stance(robot, cave, task, cache_dir=tmp_path, chance_epsilon=None, cone_margin=0.0, max_reach=None)
    assert b.cached and b.assignment.tolist() == a.assignment.tolist() and b.metric == a.metric
    c = plan_stance(robot, cave, task, cache_dir=tmp_path, cone_margin=0.1)  # another key
    assert not c.cached


@pytest.mark.parametrize("kw, field", [({"chance_epsilon": 0.0}, "chance_epsilon"), ({"chance_epsilon": 1.0}, "chance_epsilon"),
                                       ({"chance_epsilon": "0.1"}, "chance_epsilon"), ({"cone_margin": -0.1}, "cone_margin"),
                                       ({"cone_margin": math.pi / 2}, "cone_margin"), ({"max_reach": 0.0}, "max_reach"),
                                       ({"max_reach": math.inf}, "max_reach"), ({"pose_confidence": 1.0}, "pose_confidence"),
                                       ({"pose_confidence": -0.5}, "pose_confidence")])
def test_margin_options_are_validated(kw, field):
    robot, cave, task = make("hold", "cable", 9, 0)
    with pytest.raises(InputError, match=field):
        plan_stance(robot, cave, task, **kw)


def _uncertain(seed=0, n_sites=10, pv=0.04, od=5.0):
    robot = Robot()
    cave = sample_cave(n_sites, seed)
    return robot, cave, hold_task(robot, position_var=(pv,) * 3, orientation_var=math.radians(od) ** 2)


def _cone_cos(robot, cave, task, assignment, pos, R):
    """d . axis of every boom of an assignment at poses (pos (N, 3), R (N, 3, 3)) -> (N, n_booms)."""
    att = pos[:, None] + np.einsum("nij,bj->nbi", R, robot.attachments)
    d = cave.positions[assignment][None] - att
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    return np.einsum("nbi,nbi->nb", d, np.einsum("nij,bj->nbi", R, robot.cone_axes))


def test_pose_margin_keeps_every_allowed_pair_inside_under_the_bounded_perturbations():
    """The geometric argument: any displacement <= rho and rotation <= phi (world frame, as the
    sampler applies them) keeps every allowed pair inside its cone."""
    robot, cave, task = _uncertain()
    rho, phi = pose_bounds(task, 0.9)
    prob = restrict(build_problem(robot, cave, task, site_qualities(robot, cave, task)), robot, cave, task,
                    check_margins(robot, pose_confidence=0.9))
    rng = np.random.default_rng(0)
    N = 4000
    dp = rng.normal(size=(N, 3))
    dp *= rho * rng.random((N, 1)) ** 0.01 / np.linalg.norm(dp, axis=1, keepdims=True)  # mostly on the boundary
    ax = rng.normal(size=(N, 3))
    ax /= np.linalg.norm(ax, axis=1, keepdims=True)
    Rn = Rotation.from_rotvec(ax * phi * np.sign(rng.normal(size=(N, 1)))).as_matrix()
    w, x, y, z = task.quats[0]
    R0 = Rotation.from_quat([x, y, z, w]).as_matrix()
    for b, j in prob.pairs:
        att = task.positions[0] + dp + np.einsum("nij,j->ni", Rn, R0 @ robot.attachments[b])
        d = cave.positions[j] - att
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        axis = np.einsum("nij,j->ni", Rn, R0 @ robot.cone_axes[b])
        assert np.min(np.einsum("ni,ni->n", d, axis)) >= math.cos(robot.cone_half_angle) - 1e-12


def test_pose_confidence_bounds_the_sampled_cone_failures():
    """Sampled as rbmc.models.task.sample_task_instances does (numpy, independent code): the
    planned stance leaves a cone in at most 1 - confidence of the trials; the plain optimum, on
    its cone edges, far more often."""
    robot, cave, task = _uncertain(seed=3)
    conf = 0.9
    plan = plan_stance(robot, cave, task, pose_confidence=conf)
    plain = plan_stance(robot, cave, task)
    assert plan.status == "optimal" and plan.metric < plain.metric
    rng = np.random.default_rng(1)
    N = 20000
    pos = task.positions[0] + np.sqrt(task.position_var) * rng.normal(size=(N, 3))
    ax = rng.normal(size=(N, 3))
    ax /= np.linalg.norm(ax, axis=1, keepdims=True)
    ang = math.sqrt(task.orientation_var) * rng.normal(size=(N, 1))
    w, x, y, z = task.quats[0]
    R = (Rotation.from_rotvec(ax * ang) * Rotation.from_quat([x, y, z, w])).as_matrix()
    lim = math.cos(robot.cone_half_angle)
    out = np.mean(np.any(_cone_cos(robot, cave, task, plan.assignment, pos, R) < lim, axis=1))
    out_plain = np.mean(np.any(_cone_cos(robot, cave, task, plain.assignment, pos, R) < lim, axis=1))
    assert out <= (1 - conf) + 3 * math.sqrt(0.1 * 0.9 / N)
    assert out_plain > 0.2


def test_pose_confidence_optimum_matches_enumeration():
    robot, cave, task = _uncertain(seed=2, n_sites=10, pv=0.01, od=2.0)
    q = site_qualities(robot, cave, task)
    base = build_problem(robot, cave, task, q)
    rho, phi = pose_bounds(task, 0.9)
    allowed = np.zeros((robot.n_booms, cave.n_sites), bool)
    allowed[base.boom_of, base.site_of] = True
    w, x, y, z = task.quats[0]
    R0 = Rotation.from_quat([x, y, z, w]).as_matrix()
    for i in range(robot.n_booms):  # the margin by loops: phi + asin((rho + 2 sin(phi/2) |r|) / L)
        att = task.positions[0] + R0 @ robot.attachments[i]
        for j in range(cave.n_sites):
            v = cave.positions[j] - att
            L = np.linalg.norm(v)
            m = phi + math.asin(min(1.0, (rho + 2 * math.sin(phi / 2) * np.linalg.norm(robot.attachments[i])) / L))
            if (v / L) @ (R0 @ robot.cone_axes[i]) < math.cos(robot.cone_half_angle - m) - 1e-12:
                allowed[i, j] = False
    upper = robot.t_max * q
    ref = brute_force(robot, cave, task, allowed, upper)
    plan = plan_stance(robot, cave, task, pose_confidence=0.9)
    plain = plan_stance(robot, cave, task)
    assert plan.status == "optimal" and plan.metric < plain.metric * (1 - 1e-3)
    np.testing.assert_allclose(plan.metric, ref, rtol=RTOL)
    assert np.all(allowed[np.arange(robot.n_booms), plan.assignment])
