"""The physics stage of the Monte-Carlo evaluator: MJX rollouts of statically successful trials.

For every group (stance x morphology) the first ``physics.max_trials`` trials whose static outcome
is success are rolled out with the tension planner in the loop (rbmc.sim). Each rollout replays
the trial's own sampled task (poses, wrenches) and strength draws z, so the static and dynamic
checks judge the same realisation; impulses and vibration are drawn from the trial's key.
"""

from __future__ import annotations

import numpy as np

from rbmc.vocab import NOT_SIMULATED, StaticOutcome
PHYSICS_COLUMNS = ("physics_outcome", "physics_peak_position_error", "physics_peak_orientation_error",
                   "physics_n_detached", "physics_first_detach_time", "physics_infeasible_replans")


def empty_columns(n: int) -> dict[str, np.ndarray]:
    return {"physics_outcome": np.full(n, NOT_SIMULATED, np.int8),
            "physics_peak_position_error": np.full(n, np.nan), "physics_peak_orientation_error": np.full(n, np.nan),
            "physics_n_detached": np.full(n, -1, np.int16), "physics_first_detach_time": np.full(n, np.nan),
            "physics_infeasible_replans": np.full(n, -1, np.int32)}


def select(outcome: np.ndarray, group: np.ndarray, max_trials: int) -> np.ndarray:
    """Indices of the first ``max_trials`` statically successful trials of every group."""
    chosen = []
    ok = np.flatnonzero(outcome == StaticOutcome.SUCCESS)
    for g in np.unique(group[ok]):
        chosen.append(ok[group[ok] == g][:max_trials])
    return np.concatenate(chosen) if chosen else np.zeros(0, np.int64)


def rollouts(cfg, robot, cave, groups, tasks, group_index, trial_index, samples, dtype):
    """Roll out the given trials (all of one cave) and return their physics columns.

    Args:
      groups, tasks: the kernels' Groups / Tasks of the batch; group_index, trial_index (m,) ints;
      samples: kernels.Samples of those m trials (their sampled task and strength draws).
    """
    import jax
    import jax.numpy as jnp

    from rbmc.sim import PhysicsOptions, TrialInputs, make_sim_model, rollout_batch
    from rbmc.sim.disturbances import sample_impulses

    options = PhysicsOptions.from_table(cfg.physics)
    model = make_sim_model(robot, cave, physics_dt=options.physics_dt, dtype=dtype)
    gi = jnp.asarray(group_index)
    task_of = groups.task[gi]
    keys = jax.vmap(lambda k, j: jax.random.fold_in(jax.random.fold_in(k, j), 0x5EED))(tasks.keys[task_of],
                                                                                     jnp.asarray(trial_index))
    k_imp, k_vib = jax.vmap(lambda k: jax.random.split(k, 2))(keys).transpose(1, 0, 2)
    times, imps = jax.vmap(lambda k: sample_impulses(k, options, dtype))(k_imp)
    n = robot.n_booms
    trials = TrialInputs(
        sites=groups.sites[gi], site_normals=groups.normals[gi], normal_force=groups.fn[gi],
        transverse_force=groups.ft[gi], normal_stdev=groups.sn[gi], transverse_stdev=groups.st[gi],
        upper=groups.upper[gi], attached=jnp.ones((gi.shape[0], n), bool), strength_z=samples.z,
        positions=samples.positions, quats=samples.quats, wrenches=samples.wrenches,
        ff_wrenches=tasks.wrenches[task_of], impulse_times=times, impulses=imps, key=k_vib)
    out = rollout_batch(model, options, trials).to_numpy()
    return {"physics_outcome": out["outcome"].astype(np.int8),
            "physics_peak_position_error": out["peak_position_error"].astype(np.float64),
            "physics_peak_orientation_error": out["peak_orientation_error"].astype(np.float64),
            "physics_n_detached": out["n_detached"].astype(np.int16),
            "physics_first_detach_time": out["first_detach_time"].astype(np.float64),
            "physics_infeasible_replans": out["infeasible_replans"].astype(np.int32)}

