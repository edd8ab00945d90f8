"""Stance-level wrench geometry: a stance (one site per boom) evaluated at a task's poses."""

from __future__ import annotations

import jax.numpy as jnp

from rbmc.wrench.geometry import unit_wrenches
from rbmc.wrench.rays import polytope_metric
from rbmc.wrench.zonotope import facets


def stance_metric(attachments, sites, upper, positions, quats, wrenches, directions, *, complete: bool = False):
    """The paper's stance metric (eq. 3) over a task's poses, batched over stances.

    Args:
      attachments: body-frame attachment points, m (n_booms, 3).
      sites: site position per boom, world, m (..., n_booms, 3).
      upper: tension bound per boom t_max q_j, N (..., n_booms).
      positions (n_poses, 3), quats (n_poses, 4) wxyz, wrenches (n_poses, 6): the task.
      directions: task polytope directions E_k (n_basis, 6) (``Task.directions``).
      complete: handle generator sets that do not span R^6 (static).
    Returns:
      (...,): min over poses and k of max{kappa >= 0 : w_p + kappa E_k in W_p}; -inf if infeasible.
    """
    sites = jnp.asarray(sites)[..., None, :, :]  # (..., 1, n, 3): the pose axis goes before the booms
    g, _, _ = unit_wrenches(attachments, sites, positions, quats)  # (..., P, 6, n)
    gen = g * jnp.asarray(upper)[..., None, None, :]
    metric = polytope_metric(facets(gen, complete=complete), wrenches, directions)  # (..., P)
    return jnp.min(metric, axis=-1)
