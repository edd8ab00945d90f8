"""Grasp failure and detachment cascades in closed-loop rollouts."""

import math

import jax
import jax.numpy as jnp
import numpy as np

jax.config.update("jax_enable_x64", True)

from rbmc.models import Cave, Robot, hold_task  # noqa: E402
from rbmc.models.robot import cube_corners  # noqa: E402
from rbmc.sim import PhysicsOutcome, PhysicsOptions, make_sim_model, make_trials, rollout_batch  # noqa: E402

F64 = jnp.float64


def pendulum_stance():
    """A contrived 9-boom stance: boom 0 from the body's top centre to a site straight above it,
    eight more from the cube corners to sites below the body (pulling down and sideways), mirror
    symmetric in x and y so that equal tensions on them cancel in force and torque (the plan has an
    interior). t_max 60 N so that boom 0 alone can carry the weight."""
    att = np.concatenate([[(0.0, 0.0, 0.5)], cube_corners()])
    robot = Robot(attachments=att, t_max=60.0)
    sites = [(0.0, 0.0, 10.0)]
    for c in cube_corners():
        z = -3.0 if c[2] > 0 else -6.0
        sites.append((8.0 * c[0], math.copysign(math.sqrt(100.0 - z * z), c[1]), z))
    sites = np.array(sites)
    normals = -sites * np.array([0.0, 1.0, 1.0])
    cave = Cave(positions=sites, normals=normals, normal_force=np.full(9, 80.0),
                transverse_force=np.full(9, 60.0), normal_stdev=np.full(9, 2.0), transverse_stdev=np.full(9, 3.0))
    return robot, cave


def test_losing_the_load_bearing_boom_loses_the_body():
    """Pendulum stance where only boom 0 can carry the load: the eight others are limited to
    upper = 2 N each (say, poor sites). Intact, it holds with feasible plans. When boom 0's grasp
    is weaker than any tension (z = -40: strength ~ 80 - 40 * 2 = 0 N) it fails at the first step;
    the re-plans are infeasible, and the remaining booms can lift at most 8 * 2 = 16 N < 37.1 N,
    so the body accelerates downwards at >= (37.1 - 16) / 10 = 2.11 m/s^2 and a bottom corner
    reaches the wall (a drop of sqrt(99.75) - 0.5 = 9.49 m) within sqrt(2 * 9.49 / 2.11) = 3.0 s:
    LOST."""
    robot, cave = pendulum_stance()
    opts = PhysicsOptions(duration=4.0, settle_time=1.0)
    model = make_sim_model(robot, cave, dtype=F64)
    task = hold_task(robot, wrench_var=np.zeros(6))
    z = np.zeros((2, 9))
    z[1, 0] = -40.0
    upper = np.array([60.0] + [2.0] * 8)
    trials = make_trials(model, opts, cave, np.arange(9), task, 2, jax.random.PRNGKey(0), sample_task=False,
                         strength_z=jnp.asarray(z), upper=upper)
    out = rollout_batch(model, opts, trials)
    assert int(out.outcome[0]) == PhysicsOutcome.HELD and int(out.n_detached[0]) == 0
    assert float(out.peak_tension[0]) > robot.mass * robot.gravity  # boom 0 carries the weight
    assert int(out.infeasible_replans[0]) == 0
    assert int(out.outcome[1]) == PhysicsOutcome.LOST
    assert bool(out.detached[1, 0]) and float(out.first_detach_time[1]) == 0.0
    assert int(out.infeasible_replans[1]) > 0
    g_net = (robot.mass * robot.gravity - 8 * 2.0) / robot.mass
    assert float(out.lost_time[1]) <= math.sqrt(2 * (math.sqrt(99.75) - 0.5) / g_net) + opts.physics_dt


