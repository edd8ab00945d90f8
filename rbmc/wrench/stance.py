"""Stance-level wrench geometry: a stance (one site per boom) evaluated at one or more task poses."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from rbmc.wrench.geometry import unit_wrenches
from rbmc.wrench.zonotope import facets, polytope_metric


def stance_metric(attachments, sites, upper, positions, quats, wrenches, directions, *, complete: bool = False):
    """The paper's stance metric (eq. 3) of one stance over a task's poses, ().

    Args:
      attachments: body-frame attachment points, m (n_booms, 3).
      sites: site position per boom, world, m (n_booms, 3).
      upper: tension bound per boom t_max q_j, N (n_booms,).
      positions (n_poses, 3), quats (n_poses, 4) wxyz, wrenches (n_poses, 6): the task.
      directions: task polytope directions E_k (n_basis, 6) (``Task.directions``).
      complete: handle generator sets that do not span R^6 (static).
    Returns:
      min over poses and k of max{kappa >= 0 : w_p + kappa E_k in W_p}; -inf if infeasible.
    """

    def at_pose(p, q, w):
        g, _, _ = unit_wrenches(attachments, sites, p, q)
        return polytope_metric(facets(g * upper[None, :], complete=complete), w, directions)

    return jnp.min(jax.vmap(at_pose)(positions, quats, wrenches))
