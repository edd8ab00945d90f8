"""Per-site stochastic grasp strength (the ellipsoidal limit surface of the microspine model).

The pull direction is the direction in which the boom pulls the gripper out of the wall: from
the site towards the robot, i.e. minus the boom direction d_i (attachment -> site). With theta the
angle between the pull direction and the site normal n_s (pointing from the wall into the cave):

    mu(theta)    = Fn Ft / sqrt(Ft^2 cos^2 theta + Fn^2 sin^2 theta)          (N)
    sigma(theta) = sn + (theta / (pi/2)) (st - sn)                             (N)

and a site pulled past 90 degrees holds nothing (mu = 0; the original code returns sigma = 1
there, which we keep so that Phi((mu - t)/sigma) stays finite).

All functions are written with ``jax.numpy`` and broadcast over leading axes.
"""

from __future__ import annotations

import jax.numpy as jnp
from jax.scipy.special import ndtri

#: stdev returned past 90 degrees, N (the original code's value; strength there is 0 anyway).
STDEV_PAST_90 = 1.0


def pull_angle(pull_dir, normal):
    """Angle (rad, [0, pi]) between unit pull directions (..., 3) and unit site normals (..., 3)."""
    c = jnp.sum(pull_dir * normal, axis=-1)
    return jnp.arccos(jnp.clip(c, -1.0, 1.0))


def strength(theta, normal_force, transverse_force, normal_stdev, transverse_stdev):
    """Mean and stdev (N) of the pull-out force at pull angle ``theta`` (rad); all (...,).

    Returns (mu, sigma), each (...,). Past 90 degrees mu = 0 and sigma = STDEV_PAST_90.
    """
    fn, ft = normal_force, transverse_force
    c, s = jnp.cos(theta), jnp.sin(theta)
    mu = fn * ft / jnp.sqrt(ft * ft * c * c + fn * fn * s * s)
    sigma = normal_stdev + (theta / (jnp.pi / 2)) * (transverse_stdev - normal_stdev)
    past = theta > jnp.pi / 2
    return jnp.where(past, 0.0, mu), jnp.where(past, STDEV_PAST_90, sigma)


def lower_bound(mu, sigma, confidence):
    """One-sided lower confidence bound mu - z sigma with P(strength >= bound) = confidence."""
    return mu - ndtri(confidence) * sigma


def site_quality(mu, sigma, t_max, confidence):
    """Planner site quality q = clip(lower_bound / t_max, 0, 1) (fraction of t_max usable)."""
    return jnp.clip(lower_bound(mu, sigma, confidence) / t_max, 0.0, 1.0)
