"""Boom geometry at a body pose: directions, lever arms, unit wrenches and cone tests (pure JAX,
broadcasting over leading axes)."""

from __future__ import annotations

import jax.numpy as jnp

from rbmc.rotations import quat_to_matrix
from rbmc.precision import full_precision


@full_precision
def unit_wrenches(attachments, sites, position, quat):
    """Unit boom wrenches of a stance at a body pose.

    Args:
      attachments: boom attachment points, body frame, m (n_booms, 3) or (..., n_booms, 3).
      sites: world positions of the grasp site each boom is clipped to, m (..., n_booms, 3).
      position: body position, world frame, m (..., 3).
      quat: body orientation, wxyz, body -> world (..., 4).
    Leading axes broadcast against each other.
    Returns:
      G: unit wrench per boom, (..., 6, n_booms): column i is [d_i; r_i x d_i], the wrench on the
        body per newton of tension (world frame, torque about the body origin).
      d: unit directions from the world attachment point to the site (..., n_booms, 3).
      length: attachment-to-site distances, m (..., n_booms).
    """
    rot = quat_to_matrix(quat)  # (..., 3, 3)
    r = _rotate(rot, attachments)  # (..., n, 3)
    delta = sites - (position[..., None, :] + r)
    length = jnp.linalg.norm(delta, axis=-1)
    d = delta / jnp.maximum(length, jnp.finfo(delta.dtype).tiny)[..., None]
    r = jnp.broadcast_to(r, d.shape)
    g = jnp.swapaxes(jnp.concatenate([d, jnp.cross(r, d)], axis=-1), -1, -2)
    return g, d, length


def cone_cosines(cone_axes, d, quat):
    """cos of the angle between each boom direction d_i (..., n_booms, 3) and its cone axis (body
    frame (n_booms, 3) or (..., n_booms, 3), rotated to the world by ``quat`` (..., 4)),
    (..., n_booms); the cone constraint holds iff this is >= cos(half_angle)."""
    axes = _rotate(quat_to_matrix(quat), cone_axes)
    return jnp.sum(axes * d, axis=-1)


def _rotate(rot, body):
    """rot (..., 3, 3) applied to body-frame rows (n, 3) shared by the batch, or (..., n, 3) per
    batch element (the Monte-Carlo groups); (..., n, 3)."""
    if body.ndim == 2:
        return jnp.einsum("...ij,nj->...ni", rot, body)
    return jnp.einsum("...ij,...nj->...ni", rot, body)
