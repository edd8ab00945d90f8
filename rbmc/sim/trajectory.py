"""Reference trajectory through a task's poses (pure JAX, one trial).

The reference dwells ``dwell`` s at pose 0, moves to pose 1 over ``move`` s, dwells, ... and holds
the last pose. Each move uses quintic (minimum-jerk) time scaling s(tau) = 10 tau^3 - 15 tau^4 +
6 tau^5 (zero velocity and acceleration at both ends) for the position (straight line), the
orientation (slerp: rotation vector phi of q_{k+1} q_k^-1, world frame, scaled by s) and the task
wrench (linear in s).
"""

from __future__ import annotations

import typing

import jax
import jax.numpy as jnp

from rbmc.rotations import axis_angle_to_quat, quat_multiply


class Reference(typing.NamedTuple):
    """Reference state at one time (world frame): position (3,) m, quat (4,) wxyz, velocity (3,)
    m/s, angular velocity (3,) rad/s, acceleration (3,) m/s^2, angular acceleration (3,) rad/s^2,
    and the interpolated wrenches (6,) N / Nm of each wrench sequence passed in (tuple)."""

    position: jax.Array
    quat: jax.Array
    velocity: jax.Array
    angular_velocity: jax.Array
    acceleration: jax.Array
    angular_acceleration: jax.Array
    wrenches: tuple


def quat_conj(q):
    """Conjugate (inverse of a unit quaternion), (..., 4) wxyz."""
    return q * jnp.array([1.0, -1.0, -1.0, -1.0], q.dtype)


def rotation_vector(q):
    """Rotation vector (axis * angle, angle in [0, pi]) of unit quaternion ``q`` (4,) -> (3,)."""
    q = jnp.where(q[0] < 0, -q, q)  # shortest rotation
    v = q[1:]
    s = jnp.linalg.norm(v)
    angle = 2.0 * jnp.arctan2(s, q[0])
    # angle / s -> 2 as s -> 0; the guarded division keeps the gradient finite too.
    scale = jnp.where(s > 1e-12, angle / jnp.where(s > 1e-12, s, 1.0), 2.0)
    return scale * v


def quat_from_rotation_vector(phi):
    """Unit quaternion (4,) of rotation vector ``phi`` (3,)."""
    angle = jnp.linalg.norm(phi)
    axis = jnp.where(angle > 1e-12, phi / jnp.where(angle > 1e-12, angle, 1.0), jnp.zeros_like(phi))
    return axis_angle_to_quat(axis, angle)


def quintic(tau):
    """Minimum-jerk scaling s(tau) and its derivatives ds/dtau, d2s/dtau2 for tau in [0, 1]."""
    tau = jnp.clip(tau, 0.0, 1.0)
    s = tau**3 * (10.0 - 15.0 * tau + 6.0 * tau * tau)
    ds = 30.0 * tau * tau * (1.0 - tau) ** 2
    dds = 60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau)
    return s, ds, dds


def reference(t, positions, quats, wrench_seqs, dwell: float, move: float) -> Reference:
    """Reference at time ``t`` (s, scalar) through poses positions (P, 3), quats (P, 4) wxyz, with
    each of ``wrench_seqs`` (tuple of (P, 6)) interpolated alongside. ``dwell``, ``move`` in s."""
    n_poses = positions.shape[0]
    zeros = jnp.zeros(3, positions.dtype)
    if n_poses == 1:  # static structure: branch at trace time
        return Reference(positions[0], quats[0], zeros, zeros, zeros, zeros, tuple(w[0] for w in wrench_seqs))
    period = dwell + move
    u = t - dwell
    k = jnp.clip(jnp.floor(u / period), 0, n_poses - 2).astype(jnp.int32)
    local = u - k.astype(positions.dtype) * period
    s, ds, dds = quintic(local / move)
    ds, dds = ds / move, dds / (move * move)
    p0, p1 = positions[k], positions[k + 1]
    q0, q1 = quats[k], quats[k + 1]
    dp = p1 - p0
    phi = rotation_vector(quat_multiply(q1, quat_conj(q0)))
    q = quat_multiply(quat_from_rotation_vector(s * phi), q0)
    ws = tuple(w[k] + s * (w[k + 1] - w[k]) for w in wrench_seqs)
    return Reference(p0 + s * dp, q, ds * dp, ds * phi, dds * dp, dds * phi, ws)
