"""Reference trajectory (quintic time scaling, slerp) and disturbance models, against closed forms."""

import math

import jax
import jax.numpy as jnp
import numpy as np

jax.config.update("jax_enable_x64", True)

from rbmc.rotations import axis_angle_to_quat, quat_angle  # noqa: E402
from rbmc.sim import PhysicsOptions  # noqa: E402
from rbmc.sim import disturbances as dist  # noqa: E402
from rbmc.sim.trajectory import quintic, reference, rotation_vector  # noqa: E402


def test_quintic_boundary_conditions_and_derivatives():
    """s(0)=0, s(1)=1, s(1/2)=1/2, zero velocity/acceleration at both ends, peak velocity 15/8 at
    tau = 1/2, and ds, dds match central differences of s."""
    s, ds, dds = quintic(jnp.array([0.0, 0.5, 1.0]))
    np.testing.assert_allclose(s, [0.0, 0.5, 1.0], atol=1e-15)
    np.testing.assert_allclose(ds, [0.0, 15.0 / 8.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(np.asarray(dds)[[0, 2]], 0.0, atol=1e-15)
    tau = jnp.linspace(0.05, 0.95, 19)
    h = 1e-6
    np.testing.assert_allclose(quintic(tau)[1], (quintic(tau + h)[0] - quintic(tau - h)[0]) / (2 * h), rtol=1e-7)
    np.testing.assert_allclose(quintic(tau)[2], (quintic(tau + h)[1] - quintic(tau - h)[1]) / (2 * h), rtol=1e-6,
                               atol=1e-7)


def test_reference_through_two_poses():
    """Two poses 4 m apart along x, rotated 90 deg about z, wrenches 37.1 -> 40.81 N: during the
    dwell the reference sits at pose 0; halfway through the move it is at the midpoint, rotated
    45 deg, with velocity 15/8 * 4 m / move and the mean wrench; after the move it holds pose 1."""
    p = jnp.array([[-2.0, 0.0, -8.0], [2.0, 0.0, -8.0]])
    q1 = axis_angle_to_quat(jnp.array([0.0, 0.0, 1.0]), jnp.asarray(math.pi / 2))
    q = jnp.stack([jnp.array([1.0, 0.0, 0.0, 0.0]), q1])
    w = jnp.zeros((2, 6)).at[:, 2].set(jnp.array([37.1, 40.81]))
    dwell, move = 1.0, 4.0
    r = reference(0.5, p, q, (w,), dwell, move)
    np.testing.assert_allclose(r.position, p[0])
    np.testing.assert_allclose(r.velocity, 0.0)
    r = reference(dwell + move / 2, p, q, (w,), dwell, move)
    np.testing.assert_allclose(r.position, [0.0, 0.0, -8.0], atol=1e-12)
    np.testing.assert_allclose(r.velocity, [15.0 / 8.0 * 4.0 / move, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(float(quat_angle(r.quat, q[0])), math.pi / 4, atol=1e-12)
    np.testing.assert_allclose(r.angular_velocity, [0.0, 0.0, 15.0 / 8.0 * (math.pi / 2) / move], atol=1e-12)
    np.testing.assert_allclose(r.wrenches[0][2], (37.1 + 40.81) / 2, atol=1e-12)
    r = reference(dwell + move + 3.0, p, q, (w,), dwell, move)
    np.testing.assert_allclose(r.position, p[1], atol=1e-12)
    np.testing.assert_allclose(float(quat_angle(r.quat, q1)), 0.0, atol=1e-7)
    np.testing.assert_allclose(r.velocity, 0.0, atol=1e-12)


def test_rotation_vector_roundtrip():
    rng = np.random.default_rng(0)
    axes = rng.normal(size=(50, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = rng.uniform(0.0, math.pi - 1e-3, 50)
    q = axis_angle_to_quat(jnp.asarray(axes), jnp.asarray(angles))
    phi = jax.vmap(rotation_vector)(q)
    np.testing.assert_allclose(phi, axes * angles[:, None], atol=1e-12)
    np.testing.assert_allclose(rotation_vector(jnp.array([1.0, 0.0, 0.0, 0.0])), 0.0)


def test_vibration_is_stationary_with_the_requested_stdev_and_bandwidth():
    """OU at the control rate: stationary stdev s and lag-1 autocorrelation a = exp(-2 pi f dt)
    (over 4000 independent 200-step chains, so the sample estimates are within ~3 %)."""
    opts = PhysicsOptions(vibration_force=2.0, vibration_torque=0.2, vibration_bandwidth=2.0)
    a, b = dist.vibration_scale(opts, jnp.float64)
    keys = jax.random.split(jax.random.PRNGKey(3), 4000)

    def chain(key):
        x0 = dist.vibration_init(key, opts, jnp.float64)
        return jax.lax.scan(lambda x, c: (dist.vibration_step(x, key, c, a, b),) * 2, x0, jnp.arange(200))[1]

    xs = np.asarray(jax.jit(jax.vmap(chain))(keys))  # (4000, 200, 6)
    np.testing.assert_allclose(xs.std(axis=(0, 1)), [2.0] * 3 + [0.2] * 3, rtol=0.03)
    x0, x1 = xs[:, :-1, 0].ravel(), xs[:, 1:, 0].ravel()
    np.testing.assert_allclose(np.corrcoef(x0, x1)[0, 1], math.exp(-2 * math.pi * 2.0 / 60.0), atol=0.01)


def test_impulses_magnitudes_window_and_step():
    opts = PhysicsOptions(duration=10.0, impulse_count=5, impulse_force=3.0, impulse_torque=0.4, impulse_start=1.0,
                          impulse_end=4.0)
    t, j = dist.sample_impulses(jax.random.PRNGKey(0), opts, jnp.float64)
    assert t.shape == (5,) and j.shape == (5, 6)
    assert np.all((np.asarray(t) >= 1.0) & (np.asarray(t) <= 4.0))
    np.testing.assert_allclose(np.linalg.norm(j[:, :3], axis=1), 3.0)
    np.testing.assert_allclose(np.linalg.norm(j[:, 3:], axis=1), 0.4)
    dt = opts.physics_dt
    k = int(np.floor(float(t[0]) / dt))
    w = dist.impulse_wrench(k, t[:1], j[:1], dt)
    np.testing.assert_allclose(w * dt, j[0])  # J / dt for one step carries the impulse J
    np.testing.assert_allclose(dist.impulse_wrench(k + 1, t[:1], j[:1], dt), 0.0)
