"""Models: seeded caves reproduce the original's sites, the limit surface's analytic cases,
task sampling statistics, the orientation heuristic, and validation messages."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from helpers import SEED0_SITES
from rbmc.models import Cave, Robot, Task, hold_task, pick_and_place_task, sample_cave, sample_task_instances
from rbmc.models.limit_surface import lower_bound, pull_angle, site_quality, strength
from rbmc.rotations import axis_angle_to_quat, quat_angle, quat_to_matrix


def test_seed0_cave_reproduces_original_sites():
    cave, ref = sample_cave(20, 0), Cave.load(SEED0_SITES)
    np.testing.assert_allclose(cave.positions, ref.positions, atol=1e-12)
    np.testing.assert_allclose(cave.normals, ref.normals, atol=1e-12)
    for k in ("normal_force", "transverse_force", "normal_stdev", "transverse_stdev"):
        np.testing.assert_allclose(getattr(cave, k), getattr(ref, k), atol=1e-12)
    # The reference notes' check values.
    np.testing.assert_allclose(cave.positions[0], [-1.237, -9.641, 2.655], atol=1e-3)
    np.testing.assert_allclose(cave.normals[0], [-0.233, 0.971, -0.055], atol=1e-3)


def test_sites_lie_on_the_wall_of_an_offset_tilted_cylinder():
    axis = np.array([0.0, 1.0, 1.0]) / math.sqrt(2)
    center = np.array([5.0, -2.0, 3.0])
    cave = sample_cave(50, 3, radius=7.0, length=30.0, center=center, axis=axis)
    rel = cave.positions - center
    radial = rel - np.outer(rel @ axis, axis)
    np.testing.assert_allclose(np.linalg.norm(radial, axis=1), 7.0, atol=1e-9)
    assert np.all(np.abs(rel @ axis) <= 15.0 + 1e-9)
    # Normals point inwards (towards the axis through the true centre) up to the noise.
    inward = -radial / np.linalg.norm(radial, axis=1, keepdims=True)
    assert np.mean(np.sum(inward * cave.normals, axis=1)) > 0.9


def test_limit_surface_analytic_cases():
    fn, ft, sn, st = 40.0, 20.0, 3.0, 5.0
    # theta = 0: the ellipse's polar radius is Fn and the stdev sn; theta = 90 deg: Ft and st.
    mu, sig = strength(jnp.array([0.0, math.pi / 2]), fn, ft, sn, st)
    np.testing.assert_allclose(mu, [fn, ft], rtol=1e-12)
    np.testing.assert_allclose(sig, [sn, st], rtol=1e-12)
    # theta = 45 deg: mu = Fn Ft / sqrt((Ft^2 + Fn^2) / 2) = 800 / sqrt(1000) and sigma halfway.
    mu, sig = strength(jnp.array(math.pi / 4), fn, ft, sn, st)
    assert float(mu) == pytest.approx(800 / math.sqrt(1000), rel=1e-12)
    assert float(sig) == pytest.approx(4.0, rel=1e-12)
    mu, sig = strength(jnp.array(2.0), fn, ft, sn, st)  # past 90 degrees: holds nothing
    assert float(mu) == 0.0 and float(sig) == 1.0
    # 95 % lower bound is mu - 1.6449 sigma.
    assert float(lower_bound(40.0, 3.0, 0.95)) == pytest.approx(40 - 1.6448536 * 3, rel=1e-6)
    assert float(site_quality(40.0, 3.0, 30.0, 0.95)) == 1.0
    assert float(site_quality(20.0, 5.0, 30.0, 0.95)) == pytest.approx((20 - 1.6448536 * 5) / 30, rel=1e-6)
    assert float(pull_angle(jnp.array([0.0, 0, 1]), jnp.array([0.0, 1, 0]))) == pytest.approx(math.pi / 2)


def test_task_samples_are_centred_on_a_non_identity_nominal_orientation():
    robot = Robot()
    q_nom = np.asarray(axis_angle_to_quat(jnp.array([1.0, 0, 0]), jnp.array(math.radians(30))))
    task = hold_task(robot, quat=q_nom, orientation_var=math.radians(3) ** 2, position_var=(0.01, 0.02, 0.03))
    p, q, w = sample_task_instances(jax.random.PRNGKey(0), jnp.asarray(task.positions), jnp.asarray(task.quats),
                                    jnp.asarray(task.wrenches), jnp.asarray(task.wrench_var),
                                    jnp.asarray(task.position_var), task.orientation_var, 20000)
    assert p.shape == (20000, 1, 3) and q.shape == (20000, 1, 4) and w.shape == (20000, 1, 6)
    # The original code returned samples around Rx(-30 deg); ours are within a few degrees of Rx(+30).
    ang = np.asarray(quat_angle(q[:, 0], jnp.asarray(q_nom)))
    assert np.mean(ang) == pytest.approx(math.radians(3) * math.sqrt(2 / math.pi), rel=0.05)
    mean_rot = np.asarray(quat_to_matrix(q[:, 0])).mean(axis=0)
    np.testing.assert_allclose(mean_rot[1:, 1:], np.asarray(quat_to_matrix(jnp.asarray(q_nom)))[1:, 1:], atol=0.01)
    np.testing.assert_allclose(np.var(np.asarray(p[:, 0]), axis=0), [0.01, 0.02, 0.03], rtol=0.05)
    np.testing.assert_allclose(np.var(np.asarray(w[:, 0]), axis=0), task.wrench_var, rtol=0.05)
    np.testing.assert_allclose(np.mean(np.asarray(w[:, 0, 2])), 37.1, atol=0.05)


def test_orientation_heuristic_lambda():
    # sigma = (1,1,3 | 0.1,0.1,0.1) on +-I6 and |dTheta| = 10 deg: lambda = 1 + |sF| dTheta / |sT|
    # with |sF| = sqrt(11), |sT| = sqrt(0.03) (the common sqrt(2) of the +- halves cancels).
    sigma = np.tile([1, 1, 3, 0.1, 0.1, 0.1], 2)
    task = hold_task(Robot(), sigma=sigma, orientation_heuristic=True).replace(orientation_error=math.radians(10))
    lam = 1 + math.sqrt(11) * math.radians(10) / math.sqrt(0.03)
    assert task.torque_scale == pytest.approx(lam, rel=1e-12)
    np.testing.assert_allclose(task.directions[3], [0, 0, 0, 0.1 * lam, 0, 0], rtol=1e-12)
    np.testing.assert_allclose(task.directions[2], [0, 0, 3, 0, 0, 0])
    assert hold_task(Robot(), sigma=sigma).torque_scale == 1.0


def test_pick_and_place_has_four_poses_and_object_weight():
    task = pick_and_place_task(Robot())
    assert task.n_poses == 4
    np.testing.assert_allclose(task.wrenches[:, 2], [37.1, 40.81, 40.81, 40.81])
    np.testing.assert_allclose(task.positions[1], [-2, 0, -8])


@pytest.mark.parametrize(
    "build, field",
    [
        (lambda: Robot(mass=-1), "robot.mass"),
        (lambda: Robot(cone_half_angle=0.0), "robot.cone_half_angle"),
        (lambda: Robot(cone_half_angle=4.0), "robot.cone_half_angle"),
        (lambda: Robot(t_max=0), "robot.t_max"),
        (lambda: Robot(morphology="tentacle"), "morphology"),
        (lambda: Robot(attachments=np.zeros((0, 3))), "robot.attachments"),
        (lambda: sample_cave(0, 0), "cave.sites"),
        (lambda: sample_cave(10, 0, radius=float("nan")), "cave.radius"),
        (lambda: Cave.from_sites([]), "empty"),
        (lambda: Cave.from_sites([{"position": [0, 0, 0]}]), "sites[0]"),
        (lambda: hold_task(Robot(), position=(0, float("nan"), 0)), "task.positions"),
        (lambda: hold_task(Robot(), wrench_var=(-1, 0, 0, 0, 0, 0)), "task.wrench_var"),
        (lambda: hold_task(Robot(), sigma=-np.ones(12)), "task.sigma"),
        (lambda: Task(positions=np.zeros((1, 3)), quats=np.zeros((1, 4)), wrenches=np.zeros((1, 6))), "task.quats"),
    ],
)
def test_bad_parameters_name_the_field(build, field):
    with pytest.raises(ValueError, match=field.replace("[", r"\[").replace("]", r"\]")):
        build()


def test_sites_file_validation(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text('[{"position": [0,0,0], "normal": [0,0,1], "normal_force": -1, "transverse_force": 1, '
                   '"normal_stdev": 1, "transverse_stdev": 1}]')
    with pytest.raises(ValueError, match=r"\[0\]\.normal_force"):
        Cave.load(bad)
    with pytest.raises(ValueError, match="no such file"):
        Cave.load(tmp_path / "missing.json")
    (tmp_path / "junk.json").write_text("{not json")
    with pytest.raises(ValueError, match="not valid JSON"):
        Cave.load(tmp_path / "junk.json")
    cave = sample_cave(5, 1)
    cave.save(tmp_path / "c.json")
    np.testing.assert_allclose(Cave.load(tmp_path / "c.json").positions, cave.positions)
