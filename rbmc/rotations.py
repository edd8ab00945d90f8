"""Rotation helpers. Quaternions are (w, x, y, z) (scalar first, as MuJoCo/MJX), unit norm,
rotating body-frame vectors into the world frame. Works on numpy and JAX arrays alike
(everything is written with ``jax.numpy``; pass numpy in, get a JAX array out)."""

from __future__ import annotations

import jax.numpy as jnp


def quat_to_matrix(q):
    """Rotation matrix of quaternion ``q`` (..., 4) wxyz -> (..., 3, 3)."""
    q = q / jnp.linalg.norm(q, axis=-1, keepdims=True)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    r = [
        1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
        2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
        2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
    ]
    return jnp.stack(r, axis=-1).reshape(q.shape[:-1] + (3, 3))


def axis_angle_to_quat(axis, angle):
    """Quaternion (..., 4) of a rotation by ``angle`` (...,) rad about unit ``axis`` (..., 3)."""
    half = 0.5 * angle
    return jnp.concatenate([jnp.cos(half)[..., None], jnp.sin(half)[..., None] * axis], axis=-1)


def quat_multiply(a, b):
    """Hamilton product a * b of (..., 4) wxyz quaternions (apply b first, then a)."""
    aw, ax, ay, az = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bw, bx, by, bz = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return jnp.stack([
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    ], axis=-1)


def quat_angle(a, b):
    """Rotation angle (rad, in [0, pi]) between orientations ``a`` and ``b`` (..., 4)."""
    d = jnp.abs(jnp.sum(a * b, axis=-1)) / (jnp.linalg.norm(a, axis=-1) * jnp.linalg.norm(b, axis=-1))
    return 2.0 * jnp.arccos(jnp.clip(d, 0.0, 1.0))
