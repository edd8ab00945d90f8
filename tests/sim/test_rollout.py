"""Closed-loop rollouts with the tension planner: equilibrium, impulse rejection; the batch API
and options validation."""

import dataclasses
import math
import os
import typing

import jax
import jax.numpy as jnp
import numpy as np
import pytest

jax.config.update("jax_enable_x64", True)

from rbmc.models import Cave, Robot, hold_task  # noqa: E402
from rbmc.sim import PhysicsOutcome, PhysicsOptions, make_sim_model, make_trials, rollout_batch  # noqa: E402

CAVE_FILE = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "data",
                         "original-seed0-20-sites.json")
OPTIMAL = np.array([4, 9, 12, 7, 15, 11, 14, 0])
F64 = jnp.float64


class _Plan(typing.NamedTuple):
    t: jax.Array
    tau: jax.Array
    feasible: jax.Array


def constant_planner(tensions):
    """A 'planner' returning fixed tensions whatever its inputs (planner-independent checks)."""
    t_fixed = tuple(float(x) for x in tensions)
    return lambda G, w, upper, mu, sigma, shoulder=None: _Plan(
        jnp.asarray(t_fixed, G.dtype), jnp.zeros(3, G.dtype), jnp.asarray(True))


def seed0(n_trials, options, **kw):
    cave = Cave.load(CAVE_FILE)
    robot = Robot()
    model = make_sim_model(robot, cave, dtype=F64)
    task = hold_task(robot, wrench_var=np.zeros(6))
    trials = make_trials(model, options, cave, OPTIMAL, task, n_trials, jax.random.PRNGKey(1), sample_task=False,
                         strength_z=jnp.zeros((n_trials, 8)), **kw)
    return model, trials


def test_equilibrium_stays_put_and_impulses_are_rejected():
    """Seed-0 cave, optimal stance, 10 s, four trials in one batch.

    Trial 0, no disturbance: the body at rest at the origin under the planned tensions drifts less
    than 1 mm and 0.01 degrees, no grasp fails (planned tensions ~21 N at most, far below the mean
    strengths; z = 0) and every re-plan is feasible.

    Trials 1-3: a 2 N s push (0.2 m/s velocity change of the 10 kg body) at t = 1 s along x, y, z:
    the body leaves a 1 cm tolerance, comes back and stays (RECOVERED), with no grasp failure.
    Linear PD at wn = sqrt(100 / 10) = 3.16 rad/s, zeta = 63 / (2 sqrt(100 * 10)) = 1.0: the
    critically damped peak displacement is v0 / (e wn) = 0.2 / (2.718 * 3.162) = 2.3 cm, reached
    1 / wn = 0.32 s after the push (30 % slack for the boom geometry coupling translation and
    rotation and the control-rate hold)."""
    opts = PhysicsOptions(duration=10.0, settle_time=2.0, position_tolerance=0.01)
    model, trials = seed0(4, opts)
    imp = np.zeros((4, 1, 6))
    imp[np.arange(1, 4), 0, np.arange(3)] = 2.0
    trials = dataclasses.replace(trials, impulse_times=jnp.ones((4, 1), F64), impulses=jnp.asarray(imp))
    out = rollout_batch(model, opts, trials)
    assert int(out.outcome[0]) == PhysicsOutcome.HELD
    assert float(out.peak_position_error[0]) < 1e-3
    assert float(out.peak_orientation_error[0]) < math.radians(0.01)
    assert 15.0 < float(out.peak_tension[0]) < 30.0  # the booms really carry the 37.1 N weight
    np.testing.assert_array_equal(np.asarray(out.outcome[1:]), PhysicsOutcome.RECOVERED)
    np.testing.assert_allclose(np.asarray(out.peak_position_error[1:]), 0.023, rtol=0.3)
    assert np.all(np.asarray(out.final_position_error[1:]) < 1e-3)
    first = np.asarray(out.first_exceed_time[1:])
    assert np.all(first > 1.0) and np.all(first < 1.3)
    assert np.all(np.asarray(out.n_detached) == 0) and np.all(np.asarray(out.infeasible_replans) == 0)


@pytest.mark.slow
def test_batch_chunking_and_shapes():
    """lax.map over chunks gives the same per-trial outcomes as one vmap; fields are (n_trials,).
    (Constant open-loop tensions: chunking does not depend on the planner, and it compiles fast.)"""
    opts = PhysicsOptions(duration=0.5, settle_time=0.1, impulse_count=1, impulse_force=8.0, impulse_start=0.05,
                          impulse_end=0.2)
    model, trials = seed0(5, opts)
    planner = constant_planner([21.3, 15.1, 20.0, 6.8, 5.6, 13.4, 0.0, 14.8])
    a = rollout_batch(model, opts, trials, planner=planner)
    b = rollout_batch(model, opts.replace(chunk_size=2), trials, planner=planner)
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
