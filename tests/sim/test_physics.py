"""Physics of rbmc.sim against independent references: C MuJoCo on the tendon + motor model, and
analytic free fall."""

import math
import os
import typing

import jax
import jax.numpy as jnp
import numpy as np
import pytest

jax.config.update("jax_enable_x64", True)

from rbmc.models import Cave, Robot, hold_task  # noqa: E402
from rbmc.sim import PhysicsOutcome, PhysicsOptions, build_mjcf, make_sim_model, make_trials, rollout_one  # noqa: E402
from rbmc.sim._mjx import mujoco  # noqa: E402

CAVE_FILE = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "data",
                         "original-seed0-20-sites.json")
OPTIMAL = np.array([4, 9, 12, 7, 15, 11, 14, 0])


class _Plan(typing.NamedTuple):
    t: jax.Array
    tau: jax.Array
    feasible: jax.Array


def constant_planner(tensions):
    """A 'planner' that ignores its inputs and returns fixed tensions (open-loop physics tests)."""
    t_fixed = tuple(float(x) for x in tensions)

    def planner(G, w, upper, mu, sigma, shoulder=None):
        return _Plan(jnp.asarray(t_fixed, G.dtype), jnp.zeros(3, G.dtype), jnp.asarray(True))

    return planner


def one_trial(trials):
    return jax.tree_util.tree_map(lambda x: x[0], trials)


def test_mjx_xfrc_matches_c_mujoco_tendons():
    """Our MJX rollout (booms as xfrc_applied, directions re-evaluated each step) against C MuJoCo
    mj_step on the MJCF with spatial tendons + motors (ctrl = tension): 480 steps (2 s) of open-loop
    tensions that do not balance the weight, so the body translates and rotates by decimetres."""
    cave = Cave.load(CAVE_FILE)
    robot = Robot()
    sites = cave.positions[OPTIMAL]
    tensions = np.array([14.0, 2.0, 15.0, 9.0, 8.0, 19.0, 1.0, 10.0])  # unbalanced on purpose
    n_steps = 480
    opts = PhysicsOptions(duration=n_steps / 240.0, control_rate=60.0, settle_time=0.0)

    # C reference
    mj = mujoco.MjModel.from_xml_string(build_mjcf(robot, cave, sites, tendons=True))
    data = mujoco.MjData(mj)
    data.ctrl[:] = tensions
    ref_pos, ref_quat = [], []
    for _ in range(n_steps):
        ref_pos.append(data.qpos[:3].copy())
        ref_quat.append(data.qpos[3:7].copy())
        mujoco.mj_step(mj, data)
    ref_pos, ref_quat = np.array(ref_pos), np.array(ref_quat)
    assert np.linalg.norm(ref_pos[-1]) > 0.1  # the body really moves
    assert 2 * math.acos(min(1.0, abs(ref_quat[-1, 0]))) > 0.02  # and rotates

    model = make_sim_model(robot, cave, dtype=jnp.float64)
    trials = make_trials(model, opts, cave, OPTIMAL, hold_task(robot, wrench_var=np.zeros(6)), 1,
                         jax.random.PRNGKey(0), sample_task=False, strength_z=jnp.full((1, 8), 50.0))
    _, trace = jax.jit(lambda tr: rollout_one(model, opts, constant_planner(tensions), tr, record=True))(one_trial(trials))
    # Same integrator, same forces, float64 on both sides: agreement to round-off growth; 1e-9 m
    # leaves room for the different (but equivalent) tendon-Jacobian vs cross-product arithmetic.
    np.testing.assert_allclose(np.asarray(trace.position), ref_pos, atol=1e-9, rtol=0)
    np.testing.assert_allclose(np.asarray(trace.quat), ref_quat, atol=1e-9, rtol=0)


def test_free_fall_all_detached():
    """No boom attached: the body falls at g = 3.71. MuJoCo's semi-implicit Euler gives exactly
    z_n = -g dt^2 n (n + 1) / 2, within g dt t / 2 of the analytic -g t^2 / 2; a bottom corner
    (y = +-0.5) reaches the 10 m wall after a drop of sqrt(10^2 - 0.5^2) - 0.5 m."""
    cave = Cave.load(CAVE_FILE)
    robot = Robot()
    dt, g = 1.0 / 240.0, 3.71
    opts = PhysicsOptions(duration=3.0, physics_dt=dt, control_rate=60.0, settle_time=0.0)
    model = make_sim_model(robot, cave, dtype=jnp.float64)
    trials = make_trials(model, opts, cave, OPTIMAL, hold_task(robot), 1, jax.random.PRNGKey(0),
                         sample_task=False, attached=np.zeros(8, bool))
    out, trace = jax.jit(lambda tr: rollout_one(model, opts, constant_planner(np.full(8, 20.0)), tr,
                                                record=True))(one_trial(trials))
    n = np.arange(opts.n_steps)
    t = n * dt
    z = np.asarray(trace.position[:, 2])
    drop = math.sqrt(100.0 - 0.25) - 0.5
    t_wall = math.sqrt(2 * drop / g)
    before = t < t_wall - 2 * dt
    np.testing.assert_allclose(z[before], -g * dt * dt * n[before] * (n[before] + 1) / 2, atol=1e-9)
    assert np.all(np.abs(z[before] + 0.5 * g * t[before] ** 2) <= 0.5 * g * dt * t[before] + 1e-9)
    np.testing.assert_allclose(np.asarray(trace.position[before, :2]), 0.0, atol=1e-12)
    assert np.all(np.asarray(trace.tensions) == 0.0)  # a detached boom never pulls
    assert bool(out.lost) and int(out.outcome) == PhysicsOutcome.LOST
    assert abs(float(out.lost_time) - t_wall) <= 2 * dt
