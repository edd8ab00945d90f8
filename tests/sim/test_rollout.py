"""Closed-loop rollouts with the tension planner: equilibrium, impulse rejection, detachment
cascades, and the batch API."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

jax.config.update("jax_enable_x64", True)

from rbmc.models import Cave, Robot, hold_task  # noqa: E402
from rbmc.models.robot import cube_corners  # noqa: E402
from rbmc.sim import Outcome, PhysicsOptions, make_sim_model, make_trials, rollout_batch  # noqa: E402

CAVE_FILE = "tests/data/original-seed0-20-sites.json"
OPTIMAL = np.array([4, 9, 12, 7, 15, 11, 14, 0])
F64 = jnp.float64


def seed0(n_trials, options, **kw):
    cave = Cave.load(CAVE_FILE)
    robot = Robot()
    model = make_sim_model(robot, cave, dtype=F64)
    task = hold_task(robot, wrench_var=np.zeros(6))
    trials = make_trials(model, options, cave, OPTIMAL, task, n_trials, jax.random.PRNGKey(1), sample_task=False,
                         strength_z=jnp.zeros((n_trials, 8)), **kw)
    return model, trials


def test_static_equilibrium_stays_put():
    """Seed-0 cave, optimal stance, body at rest at the origin under the planned tensions, no
    disturbance: over 10 s the body drifts less than 1 mm and 0.01 degrees, no grasp fails (the
    planned tensions, ~21 N at most, are far below the mean strengths, z = 0) and every re-plan is
    feasible."""
    opts = PhysicsOptions(duration=10.0)
    model, trials = seed0(1, opts)
    out = rollout_batch(model, opts, trials)
    assert int(out.outcome[0]) == Outcome.HELD
    assert float(out.peak_position_error[0]) < 1e-3
    assert float(out.peak_orientation_error[0]) < math.radians(0.01)
    assert int(out.n_detached[0]) == 0 and int(out.infeasible_replans[0]) == 0
    assert 15.0 < float(out.peak_tension[0]) < 30.0  # the booms really carry the 37.1 N weight


def test_impulse_is_rejected_and_body_settles():
    """A 2 N s push (0.2 m/s velocity change of the 10 kg body) at t = 1 s along x, y and z in
    three trials: the body leaves a 1 cm tolerance, comes back and stays (RECOVERED), with no grasp
    failure. Linear PD at wn = sqrt(100 / 10) = 3.16 rad/s, zeta = 63 / (2 sqrt(100 * 10)) = 1.0:
    the critically damped peak displacement is v0 / (e wn) = 0.2 / (2.718 * 3.162) = 2.3 cm,
    reached at t = 1 / wn = 0.32 s after the push (bounds allow for the boom geometry coupling
    translation and rotation and the control-rate hold)."""
    opts = PhysicsOptions(duration=8.0, settle_time=2.0, position_tolerance=0.01)
    model, trials = seed0(3, opts)
    imp = np.zeros((3, 1, 6))
    imp[np.arange(3), 0, np.arange(3)] = 2.0
    trials = trials.__class__(**{**trials.__dict__, "impulse_times": jnp.ones((3, 1), F64),
                                 "impulses": jnp.asarray(imp)})
    out = rollout_batch(model, opts, trials)
    np.testing.assert_array_equal(np.asarray(out.outcome), Outcome.RECOVERED)
    pe = np.asarray(out.peak_position_error)
    np.testing.assert_allclose(pe, 0.023, rtol=0.3)
    assert np.all(np.asarray(out.final_position_error) < 1e-3)
    assert np.all(np.asarray(out.first_exceed_time) > 1.0) and np.all(np.asarray(out.first_exceed_time) < 1.3)
    assert np.all(np.asarray(out.n_detached) == 0)


def pendulum_stance():
    """A contrived stance: boom 0 at the body's top centre to a site straight above it (the only
    boom that can pull upwards), the seven others from the lower cube corners to sites below the
    body (every one pulls downwards). t_max 60 N so that boom 0 alone carries the weight."""
    att = cube_corners()
    att[0] = (0.0, 0.0, 0.5)
    robot = Robot(attachments=att, t_max=60.0)
    sites = [(0.0, 0.0, 10.0)]
    for c in cube_corners()[1:]:
        z = -3.0 if c[2] > 0 else -6.0
        sites.append((8.0 * c[0], math.copysign(math.sqrt(100.0 - z * z), c[1]), z))
    sites = np.array(sites)
    normals = -sites * np.array([0.0, 1.0, 1.0])
    cave = Cave(positions=sites, normals=normals, normal_force=np.full(8, 80.0),
                transverse_force=np.full(8, 60.0), normal_stdev=np.full(8, 2.0), transverse_stdev=np.full(8, 3.0))
    return robot, cave


def test_losing_the_load_bearing_boom_loses_the_body():
    """Pendulum stance: with every grasp intact it holds; when boom 0's grasp is weaker than any
    tension (z = -40: strength ~ 80 - 40*2 = 0 N) it fails at the first step, the re-plan without
    it is infeasible (no remaining boom pulls upwards while the body is above their sites), and
    the body falls onto the wall: LOST. A free fall from the origin would reach the wall after
    sqrt(2 (sqrt(99.75) - 0.5) / 3.71) = 2.26 s; once below the lower sites (z = -6) the remaining
    booms pull up and sideways, which can delay the impact, so allow [1, 4) s."""
    robot, cave = pendulum_stance()
    opts = PhysicsOptions(duration=4.0, settle_time=1.0)
    model = make_sim_model(robot, cave, dtype=F64)
    task = hold_task(robot, wrench_var=np.zeros(6))
    z = np.zeros((2, 8))
    z[1, 0] = -40.0
    trials = make_trials(model, opts, cave, np.arange(8), task, 2, jax.random.PRNGKey(0), sample_task=False,
                         strength_z=jnp.asarray(z))
    out = rollout_batch(model, opts, trials)
    assert int(out.outcome[0]) == Outcome.HELD and int(out.n_detached[0]) == 0
    assert float(out.peak_tension[0]) > robot.mass * robot.gravity  # boom 0 carries the weight
    assert int(out.outcome[1]) == Outcome.LOST
    assert bool(out.detached[1, 0]) and float(out.first_detach_time[1]) == 0.0
    assert int(out.infeasible_replans[1]) > 0
    assert 1.0 < float(out.lost_time[1]) < 4.0


def test_batch_chunking_and_shapes():
    """lax.map over chunks gives the same per-trial outcomes as one vmap; fields are (n_trials,)."""
    opts = PhysicsOptions(duration=0.5, settle_time=0.1, impulse_count=1, impulse_force=8.0, impulse_start=0.05,
                          impulse_end=0.2)
    model, trials = seed0(5, opts)
    a = rollout_batch(model, opts, trials)
    b = rollout_batch(model, opts.replace(chunk_size=2), trials)
    assert a.outcome.shape == (5,) and a.detached.shape == (5, 8)
    for f in ("peak_position_error", "peak_tension", "outcome"):
        np.testing.assert_allclose(np.asarray(getattr(a, f)), np.asarray(getattr(b, f)), rtol=1e-9, atol=1e-12)
    assert len(set(np.round(np.asarray(a.peak_position_error), 9))) > 1  # trials differ (random impulses)


@pytest.mark.parametrize("field,value,match", [
    ("control_rate", 50.0, "physics.control_rate"),
    ("duration", 0.0, "physics.duration"),
    ("kp_position", -1.0, "physics.kp_position"),
    ("vibration_bandwidth", 40.0, "physics.vibration_bandwidth"),
    ("impulse_count", 1.5, "physics.impulse_count"),
    ("settle_time", 20.0, "physics.settle_time"),
])
def test_options_validation_names_the_field(field, value, match):
    with pytest.raises(ValueError, match=match):
        PhysicsOptions(**{field: value})
