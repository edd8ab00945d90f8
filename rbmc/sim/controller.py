"""The batched controller: feed-forward task wrench + PD on the pose error, mapped to boom
tensions by the tension planner (pure JAX, one trial; the rollout vmaps it).

Desired wrench (world frame, torque about the body centre), eq. of a computed-torque PD:
    f   = w_ff[:3] + m a_ref + Kp (p_ref - p) + Kd (v_ref - v)
    tau = w_ff[3:] + I_w alpha_ref + Kr phi(q_ref q^-1) + Kw (omega_ref - omega)
with phi the world-frame rotation vector of the orientation error and I_w = R diag(I) R^T.
The planner gets the unit wrenches G(pose) of the current pose, the limit-surface (mu, sigma) of
each site along its current pull direction, and upper = 0 for detached booms.
"""

from __future__ import annotations

import typing

import jax
import jax.numpy as jnp

from rbmc.models.limit_surface import pull_angle, strength
from rbmc.rotations import quat_multiply, quat_to_matrix
from rbmc.sim.trajectory import Reference, quat_conj, rotation_vector
from rbmc.wrench.geometry import unit_wrenches


class Planner(typing.Protocol):
    """solve_tensions-compatible: (G (6, n), w (6,), upper (n,), mu (n,), sigma (n,),
    shoulder () or None) -> object with t (n,) N, tau (3,) Nm and feasible () bool."""

    def __call__(self, G, w, upper, mu, sigma, shoulder=None): ...


def default_planner():
    """rbmc.plan.tension.solve_tensions (imported lazily: rbmc.sim imports without it)."""
    from rbmc.plan.tension import solve_tensions

    return solve_tensions


class BodyState(typing.NamedTuple):
    """position (3,) m, quat (4,) wxyz body -> world, velocity (3,) m/s and angular velocity (3,)
    rad/s, both world frame."""

    position: jax.Array
    quat: jax.Array
    velocity: jax.Array
    angular_velocity: jax.Array


def pose_errors(state: BodyState, ref: Reference):
    """(position error m (3,), orientation error rotation vector rad (3,)), world frame, ref - state."""
    return ref.position - state.position, rotation_vector(quat_multiply(ref.quat, quat_conj(state.quat)))


def desired_wrench(model, options, state: BodyState, ref: Reference, w_ff):
    """Desired body wrench (6,) N / Nm (world, about the body centre); see module docstring."""
    e_p, e_r = pose_errors(state, ref)
    rot = quat_to_matrix(state.quat)
    inertia_w = (rot * model.inertia[None, :]) @ rot.T
    f = w_ff[:3] + model.mass * ref.acceleration + options.kp_position * e_p \
        + options.kd_position * (ref.velocity - state.velocity)
    tau = w_ff[3:] + inertia_w @ ref.angular_acceleration + options.kp_orientation * e_r \
        + options.kd_orientation * (ref.angular_velocity - state.angular_velocity)
    return jnp.concatenate([f, tau])


def site_strength(d, site_normals, site_params):
    """Limit-surface (mu, sigma) (n,) N of each site along its pull direction -d (n, 3).

    ``site_params``: (normal_force, transverse_force, normal_stdev, transverse_stdev), each (n,)."""
    return strength(pull_angle(-d, site_normals), *site_params)


def plan_tensions(model, planner, sites, site_normals, site_params, upper, attached, state: BodyState, w_des):
    """One re-plan. Returns (t (n,) N, tau (3,) Nm shoulder torque, feasible () bool).

    Tensions are clipped to [0, min(upper, t_max)] (0 for detached booms) and the shoulder torque
    to its aggregate bound n_attached * shoulder_moment; NaNs from a failed solve become 0."""
    g, d, _ = unit_wrenches(model.attachments, sites, state.position, state.quat)
    mu, sigma = site_strength(d, site_normals, site_params)
    up = jnp.where(attached, jnp.minimum(upper, model.t_max), 0.0)
    if model.is_boom:  # static: morphology
        shoulder = model.shoulder_moment * jnp.sum(attached).astype(up.dtype)
        plan = planner(g, w_des, up, mu, sigma, shoulder)
        tau = jnp.nan_to_num(jnp.asarray(plan.tau, up.dtype))
        norm = jnp.linalg.norm(tau)
        tau = tau * jnp.minimum(1.0, shoulder / jnp.maximum(norm, 1e-12))
    else:
        plan = planner(g, w_des, up, mu, sigma, None)
        tau = jnp.zeros(3, up.dtype)
    t = jnp.clip(jnp.nan_to_num(jnp.asarray(plan.t, up.dtype)), 0.0, up)
    feasible = jnp.asarray(plan.feasible, bool) & jnp.all(jnp.isfinite(plan.t))
    return t, tau, feasible
