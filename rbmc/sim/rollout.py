"""Batched physics rollouts with the tension planner in the loop (MJX, jit + vmap + scan).

One trial (``rollout_one``) is a ``lax.scan`` over control steps, each re-planning the tensions
and running ``options.substeps`` physics steps under zero-order hold. Every physics step:
  1. boom directions, lever arms and the limit surface (mu, sigma) along the current pull
     direction are re-evaluated at the current pose; a boom whose tension exceeds its strength
     mu + z sigma (z: the trial's standard-normal draw per site, fixed for the rollout) detaches
     for good, and its tension drops to 0 at once (the controller re-plans without it at the next
     control step);
  2. the body wrench sum_i t_i G_i(pose) + shoulder torque, the task load (the task wrench minus the
     body weight, reversed: what the booms must carry beyond gravity, e.g. a grasped object), the
     vibration and impulse wrenches are applied through xfrc_applied, and mjx.step advances;
  3. pose errors against the reference and the analytic wall check (any body corner at or past
     the cylinder radius from the cave axis -> lost) update the outcome statistics.
After a loss the booms are released and statistics stop.

Strength model (documented choice): per trial and site a z ~ N(0, 1) is drawn once; the strength
along the current pull angle theta(t) is mu(theta(t)) + z sigma(theta(t)). At the nominal pose this
is the static check's N(mu, sigma) draw (pass the same z to make the two agree trial by trial), and
it stays meaningful when the body swings and the pull angles change.
"""

from __future__ import annotations

import dataclasses
import functools
import typing

import jax
import jax.numpy as jnp
import numpy as np

from rbmc.errors import InputError
from rbmc.models import Cave, Robot, Task, sample_task_instances
from rbmc.models.task import standard_normal
from rbmc.precision import full_precision
from rbmc.rotations import quat_angle, quat_to_matrix
from rbmc.sim import disturbances as dist
from rbmc.sim._mjx import mjx
from rbmc.sim.controller import BodyState, default_planner, desired_wrench, plan_tensions, site_strength
from rbmc.sim.model import SimModel
from rbmc.models.physics import PhysicsOptions
from rbmc.sim.outcomes import SimOutcome
from rbmc.sim.trajectory import reference
from rbmc.vocab import PhysicsOutcome
from rbmc.wrench.geometry import unit_wrenches

BODY_ID = 1  # the only non-world body of the MJCF


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class TrialInputs:
    """Per-trial inputs; ``rollout_batch`` takes them with a leading (n_trials,) axis on every field.

    Attributes (one trial):
      sites: grasp-site position of each boom's site, world, m (n_booms, 3).
      site_normals: unit inward site normals (n_booms, 3).
      normal_force, transverse_force, normal_stdev, transverse_stdev: limit-surface parameters of
        each boom's site, N (n_booms,).
      upper: planner tension bound per boom (e.g. t_max or t_max q_j), N (n_booms,).
      attached: booms attached at the start, bool (n_booms,).
      strength_z: standard-normal strength draw per boom's site (n_booms,).
      positions (n_poses, 3) m, quats (n_poses, 4) wxyz: the task poses (reference trajectory).
      wrenches: actual task wrench at each pose (sets the external load), N / Nm (n_poses, 6).
      ff_wrenches: the controller's feed-forward task wrench at each pose (n_poses, 6).
      impulse_times: s (n_impulses,). impulses: (linear N s; angular N m s), world (n_impulses, 6).
      key: uint32 PRNG key data (2,) for the vibration noise.
    """

    sites: jax.Array
    site_normals: jax.Array
    normal_force: jax.Array
    transverse_force: jax.Array
    normal_stdev: jax.Array
    transverse_stdev: jax.Array
    upper: jax.Array
    attached: jax.Array
    strength_z: jax.Array
    positions: jax.Array
    quats: jax.Array
    wrenches: jax.Array
    ff_wrenches: jax.Array
    impulse_times: jax.Array
    impulses: jax.Array
    key: jax.Array

    @property
    def n_trials(self) -> int:
        return int(self.sites.shape[0])


def make_trials(model: SimModel, options: PhysicsOptions, cave: Cave, assignment, task: Task, n_trials: int,
                key, *, robot: Robot | None = None, upper=None, attached=None, strength_z=None,
                sample_task: bool = True) -> TrialInputs:
    """Build ``n_trials`` trial inputs for one stance and task.

    Args:
      model: the SimModel (its dtype is used).
      options: impulses are sampled from its disturbance model.
      cave, assignment: the stance, site index per boom (n_booms,).
      task: nominal task; with ``sample_task`` each trial draws a realisation (Task's wrench,
        position and orientation noise): the reference follows the drawn poses, the load is the
        drawn wrench and the feed-forward stays the nominal wrench (the controller does not know
        the realised load). Without it every trial uses the nominal task.
      key: jax PRNG key; split into task, strength, impulse and vibration keys.
      robot: only to validate the assignment length (optional).
      upper: planner tension bounds (n_booms,) N; default t_max for every boom.
      attached: (n_booms,) or (n_trials, n_booms) bool; default all attached.
      strength_z: (n_trials, n_booms) standard-normal strength draws; default drawn from ``key``.
    """
    dtype = model.attachments.dtype
    a = np.asarray(assignment)
    n = model.n_booms
    if a.shape != (n,) or not np.issubdtype(a.dtype, np.integer):
        raise InputError(f"assignment: expected {n} integer site indices, got {a.tolist()}")
    if np.any(a < 0) or np.any(a >= cave.n_sites):
        raise InputError(f"assignment: site indices must be in [0, {cave.n_sites - 1}], got {a.tolist()}")
    if robot is not None and robot.n_booms != n:
        raise InputError(f"robot.attachments: {robot.n_booms} booms, but the model has {n}")
    k_task, k_z, k_imp, k_vib = jax.random.split(key, 4)
    b = lambda x: jnp.broadcast_to(jnp.asarray(x, dtype), (n_trials,) + np.shape(x))  # noqa: E731
    if sample_task:
        pos, quat, wr = sample_task_instances(k_task, jnp.asarray(task.positions, dtype), jnp.asarray(task.quats, dtype),
                                              jnp.asarray(task.wrenches, dtype), jnp.asarray(task.wrench_var, dtype),
                                              jnp.asarray(task.position_var, dtype),
                                              jnp.asarray(task.orientation_var, dtype), n_trials)
    else:
        pos, quat, wr = b(task.positions), b(task.quats), b(task.wrenches)
    if strength_z is None:
        strength_z = standard_normal(k_z, (n_trials, n), dtype)
    strength_z = jnp.asarray(strength_z, dtype)
    if strength_z.shape != (n_trials, n):
        raise InputError(f"strength_z: expected shape ({n_trials}, {n}), got {strength_z.shape}")
    up = jnp.full((n,), model.t_max, dtype) if upper is None else jnp.asarray(upper, dtype)
    if up.shape != (n,):
        raise InputError(f"upper: expected shape ({n},), got {up.shape}")
    att = jnp.ones((n,), bool) if attached is None else jnp.asarray(attached, bool)
    att = jnp.broadcast_to(att, (n_trials, n))
    times, imps = jax.vmap(lambda k: dist.sample_impulses(k, options, dtype))(jax.random.split(k_imp, n_trials))
    return TrialInputs(
        sites=b(cave.positions[a]), site_normals=b(cave.normals[a]), normal_force=b(cave.normal_force[a]),
        transverse_force=b(cave.transverse_force[a]), normal_stdev=b(cave.normal_stdev[a]),
        transverse_stdev=b(cave.transverse_stdev[a]), upper=jnp.broadcast_to(up, (n_trials, n)), attached=att,
        strength_z=strength_z, positions=pos, quats=quat, wrenches=wr, ff_wrenches=b(task.wrenches),
        impulse_times=times, impulses=imps, key=jax.random.split(k_vib, n_trials),
    )


def concat_trials(parts) -> TrialInputs:
    """Concatenate TrialInputs along the trial axis (e.g. several stances in one batch)."""
    return jax.tree_util.tree_map(lambda *xs: jnp.concatenate(xs, axis=0), *parts)


def _state(d) -> BodyState:
    q = d.qpos[3:7]
    q = q / jnp.linalg.norm(q)
    # MuJoCo free joint: qvel[0:3] linear velocity (world), qvel[3:6] angular velocity (body frame).
    return BodyState(d.qpos[0:3], q, d.qvel[0:3], quat_to_matrix(q) @ d.qvel[3:6])


def _lost(model: SimModel, state: BodyState):
    """True iff a body corner is at or past the cave wall (distance from the axis >= radius)."""
    x = state.position + model.corners @ quat_to_matrix(state.quat).T - model.cave_center
    radial = x - (x @ model.cave_axis)[:, None] * model.cave_axis[None, :]
    return jnp.any(jnp.sum(radial * radial, axis=-1) >= model.cave_radius**2)


class Trace(typing.NamedTuple):
    """Per-physics-step record of one trial (``rollout_one(..., record=True)``), pre-step state:
    position (n_steps, 3) m, quat (n_steps, 4) wxyz, tensions (n_steps, n_booms) N applied."""

    position: jax.Array
    quat: jax.Array
    tensions: jax.Array


def rollout_one(model: SimModel, options: PhysicsOptions, planner, trial: TrialInputs, *, record: bool = False):
    """Roll out one trial (unbatched ``trial``).

    Returns a SimOutcome of scalars (detached: (n_booms,)); with ``record`` (static) the pair
    (SimOutcome, Trace)."""
    dtype = model.attachments.dtype
    m = model.mjx_model
    dt = options.physics_dt
    inf = jnp.asarray(jnp.inf, dtype)
    weight = jnp.zeros(6, dtype).at[2].set(model.mass * model.gravity)
    params = (trial.normal_force, trial.transverse_force, trial.normal_stdev, trial.transverse_stdev)
    key = trial.key
    vib_a, vib_b = dist.vibration_scale(options, dtype)

    def ref_at(t):
        return reference(t, trial.positions, trial.quats, (trial.wrenches, trial.ff_wrenches),
                         options.dwell_time, options.move_time)

    d0 = mjx.make_data(m)
    d0 = d0.replace(qpos=jnp.concatenate([trial.positions[0], trial.quats[0]]).astype(d0.qpos.dtype))
    stats0 = dict(
        lost=jnp.asarray(False), lost_time=inf, peak_p=jnp.zeros((), dtype), peak_r=jnp.zeros((), dtype),
        final_p=jnp.zeros((), dtype), final_r=jnp.zeros((), dtype), first_exceed=inf, last_exceed=-inf,
        n_detached=jnp.zeros((), jnp.int32), first_detach=inf, infeasible=jnp.zeros((), jnp.int32),
        first_infeasible=inf, peak_t=jnp.zeros((), dtype),
    )
    carry0 = (d0, trial.attached, dist.vibration_init(key, options, dtype), stats0)

    def physics_step(carry, k, tensions, tau, vib):
        d, attached, st = carry
        time = k.astype(dtype) * dt
        state = _state(d)
        ref = ref_at(time)
        w_act = ref.wrenches[0]
        # 1. grasp failure along the current pull directions
        g, dirs, _ = unit_wrenches(model.attachments, trial.sites, state.position, state.quat)
        mu, sigma = site_strength(dirs, trial.site_normals, params)
        live = attached & ~st["lost"]
        breaks = live & (tensions > mu + trial.strength_z * sigma) & (tensions > 0)
        attached = attached & ~breaks
        live = attached & ~st["lost"]
        t_app = jnp.where(live, tensions, 0.0)
        tau_app = jnp.where(st["lost"], 0.0, tau)
        # 2. wrenches and one physics step
        booms = g @ t_app + jnp.concatenate([jnp.zeros(3, dtype), tau_app])
        load = weight - w_act  # the task wrench beyond gravity compensation, acting on the body
        ext = load + vib + dist.impulse_wrench(k, trial.impulse_times, trial.impulses, dt)
        xfrc = d.xfrc_applied.at[BODY_ID].set((booms + ext).astype(d.xfrc_applied.dtype))
        # 3. outcome statistics at this step's (pre-step) state
        e_p = jnp.linalg.norm(ref.position - state.position)
        e_r = quat_angle(ref.quat, state.quat)
        lost_now = _lost(model, state)
        active = ~st["lost"]
        exceed = (e_p > options.position_tolerance) | (e_r > options.orientation_tolerance)
        upd = lambda old, new: jnp.where(active, new, old)  # noqa: E731
        n_break = jnp.sum(breaks).astype(jnp.int32)
        st = dict(
            lost=st["lost"] | lost_now, lost_time=jnp.where(active & lost_now, time, st["lost_time"]),
            peak_p=upd(st["peak_p"], jnp.maximum(st["peak_p"], e_p)),
            peak_r=upd(st["peak_r"], jnp.maximum(st["peak_r"], e_r)),
            final_p=upd(st["final_p"], e_p), final_r=upd(st["final_r"], e_r),
            first_exceed=jnp.where(active & exceed & jnp.isinf(st["first_exceed"]), time, st["first_exceed"]),
            last_exceed=jnp.where(active & exceed, time, st["last_exceed"]),
            n_detached=st["n_detached"] + n_break,
            first_detach=jnp.where((n_break > 0) & jnp.isinf(st["first_detach"]), time, st["first_detach"]),
            infeasible=st["infeasible"], first_infeasible=st["first_infeasible"],
            peak_t=upd(st["peak_t"], jnp.maximum(st["peak_t"], jnp.max(t_app))),
        )
        d = mjx.step(m, d.replace(xfrc_applied=xfrc))
        y = Trace(state.position, state.quat, t_app) if record else None
        return (d, attached, st), y

    def control_step(carry, c):
        d, attached, vib, st = carry
        time = c.astype(dtype) * options.control_dt
        state = _state(d)
        ref = ref_at(time)
        w_des = desired_wrench(model, options, state, ref, ref.wrenches[1])
        tensions, tau, feasible = plan_tensions(model, planner, trial.sites, trial.site_normals, params,
                                                trial.upper, attached, state, w_des)
        bad = ~feasible & ~st["lost"]
        st = dict(st, infeasible=st["infeasible"] + bad.astype(jnp.int32),
                  first_infeasible=jnp.where(bad & jnp.isinf(st["first_infeasible"]), time, st["first_infeasible"]))
        vib = dist.vibration_step(vib, key, c, vib_a, vib_b)
        ks = c * options.substeps + jnp.arange(options.substeps, dtype=jnp.int32)
        (d, attached, st), ys = jax.lax.scan(lambda cr, k: physics_step(cr, k, tensions, tau, vib),
                                             (d, attached, st), ks)
        return (d, attached, vib, st), ys

    (d, attached, _, st), trace = jax.lax.scan(control_step, carry0, jnp.arange(options.n_control, dtype=jnp.int32))
    duration = jnp.asarray(options.n_steps * dt, dtype)
    exceeded = jnp.isfinite(st["first_exceed"])
    settled = st["last_exceed"] < duration - options.settle_time
    outcome = jnp.where(st["lost"], PhysicsOutcome.LOST,
                        jnp.where(~exceeded, PhysicsOutcome.HELD, jnp.where(settled, PhysicsOutcome.RECOVERED, PhysicsOutcome.UNSETTLED)))
    out = SimOutcome(
        outcome=outcome.astype(jnp.int32), lost=st["lost"], lost_time=st["lost_time"],
        peak_position_error=st["peak_p"], peak_orientation_error=st["peak_r"],
        final_position_error=st["final_p"], final_orientation_error=st["final_r"],
        first_exceed_time=st["first_exceed"], last_exceed_time=st["last_exceed"],
        detached=~attached, n_detached=st["n_detached"], first_detach_time=st["first_detach"],
        infeasible_replans=st["infeasible"], first_infeasible_time=st["first_infeasible"], peak_tension=st["peak_t"],
    )
    if record:
        return out, jax.tree_util.tree_map(lambda x: x.reshape((-1,) + x.shape[2:]), trace)
    return out


@functools.partial(jax.jit, static_argnames=("options", "planner"))
@full_precision
def _rollout_batch(model, trials, options, planner):
    one = lambda tr: rollout_one(model, options, planner, tr)  # noqa: E731
    n = trials.sites.shape[0]
    if n <= options.chunk_size:
        return jax.vmap(one)(trials)
    # lax.map over chunks of chunk_size vmapped trials bounds the live memory (the remainder is
    # vmapped on its own by lax.map).
    return jax.lax.map(one, trials, batch_size=options.chunk_size)


def rollout_batch(model: SimModel, options: PhysicsOptions, trials: TrialInputs, *, planner=None) -> SimOutcome:
    """Roll out a batch of trials (jit-compiled per (options, planner, shapes)).

    Args:
      model: SimModel (robot + cave; ``make_sim_model``).
      options: PhysicsOptions (static: a new value recompiles).
      trials: TrialInputs with a leading (n_trials,) axis (``make_trials``, ``concat_trials``).
      planner: solve_tensions-compatible callable (static); default rbmc.plan.tension.solve_tensions.
    Returns:
      SimOutcome with (n_trials,) fields (detached: (n_trials, n_booms)).
    """
    if not isinstance(options, PhysicsOptions):
        raise InputError(f"options: expected PhysicsOptions, got {type(options).__name__}")
    if trials.sites.ndim != 3 or trials.sites.shape[1:] != (model.n_booms, 3):
        raise InputError(f"trials.sites: expected shape (n_trials, {model.n_booms}, 3), got {trials.sites.shape}")
    return _rollout_batch(model, trials, options, default_planner() if planner is None else planner)
