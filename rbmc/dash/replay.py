"""Rollouts for the dashboard's Rollouts tab when a physics run wrote none: replay a few seeded
trials of each group's stance in MJX with the trajectory recorded (rbmc.sim.rollout_one, record).

The physics stage of ``rbmc run`` keeps only per-trial summaries (records.parquet's physics_*
columns), not trajectories. For the animation, ``replay_rollouts(cell)`` rebuilds the cell's
models from its config.json exactly as the evaluator does (rbmc.scenario), in the dtype its
summary.json records, takes the stance of cave 0, task 0 of every (planner, morphology, family) group from stances.json, draws
``per_group`` fresh trials with rbmc.sim.make_trials (key from the config's seed; they are new
draws of the same stance and task model, not the records' trials) and rolls them out with the
config's [physics] options. The result has the format of rbmc.dash.rollouts (``trial`` = replay
index), detach times are exact: a boom's applied tension is zero from the physics step its grasp
failed on (rbmc.sim.rollout: a failure needs a positive planned tension, and the step applies
none), so a detached boom's detach time is the start of its final run of zero tension.
"""

from __future__ import annotations

import functools

import numpy as np

REPLAY_SALT = 0xDA5B  # folded into the config seed: replays never reuse the evaluator's keys


@functools.cache
def _recorded_batch_jit():
    import jax

    from rbmc.precision import full_precision
    from rbmc.sim import rollout_one

    @full_precision
    def batch(model, trials, options, planner):
        return jax.vmap(lambda tr: rollout_one(model, options, planner, tr, record=True))(trials)

    # the model is an argument (not a constant of the program): one compile per morphology and
    # shapes, reused across caves and cells and kept in JAX's persistent cache
    return jax.jit(batch, static_argnames=("options", "planner"))


def _recorded_batch(model, trials, *, options, planner):
    """(SimOutcome, Trace) of a batch of trials, each with a leading (n_trials,) axis."""
    return _recorded_batch_jit()(model, trials, options=options, planner=planner)


def detach_times(tensions: np.ndarray, detached: np.ndarray, dt: float) -> np.ndarray:
    """Detach time per boom, s (+inf if it held).

    Args:
      tensions: (T, n) applied tension per physics step, N; detached: (n,) bool at the end; dt: s.
    """
    tensions = np.asarray(tensions)
    steps = tensions.shape[0]
    nonzero = tensions != 0
    # last step with a non-zero tension; the boom detached on the step after it
    last = np.where(nonzero.any(axis=0), steps - 1 - np.argmax(nonzero[::-1], axis=0), -1)
    return np.where(np.asarray(detached, bool), (last + 1) * dt, np.inf)


_CACHE: dict = {}  # (cell path, records mtime, per_group, max_groups) -> rollouts, within one process


def replay_rollouts(cell, per_group: int = 3, max_groups: int = 8) -> dict[str, np.ndarray] | None:
    """Replayed rollouts (rbmc.dash.rollouts format) of a physics cell (rbmc.dash.data.Cell), or
    None when the cell has no physics, no config or no stances. Memoised per process (building
    one dashboard per tab replays once)."""
    if not (cell.has_physics and cell.config and cell.stances):
        return None
    import os

    rec_path = os.path.join(cell.path, "records.parquet")
    key = (os.path.abspath(cell.path), os.path.getmtime(rec_path) if os.path.exists(rec_path) else None,
           per_group, max_groups)
    if key not in _CACHE:
        _CACHE[key] = _replay(cell, per_group, max_groups)
    return _CACHE[key]


def _replay(cell, per_group: int, max_groups: int) -> dict[str, np.ndarray] | None:
    import jax
    import jax.numpy as jnp

    from rbmc.config.schema import Config
    from rbmc.scenario import build_caves, build_robot, build_tasks
    from rbmc.sim import PhysicsOptions, make_sim_model, make_trials
    from rbmc.sim.controller import default_planner

    cfg = Config.model_validate(cell.config)
    if cell.summary.get("dtype") == "float64":
        jax.config.update("jax_enable_x64", True)  # the dtype the run evaluated in (its summary.json)
    options = PhysicsOptions.from_table(cfg.physics)
    caves = build_caves(cfg)
    labels = cell.labels
    planner = default_planner()
    parts = []
    key = jax.random.fold_in(jax.random.PRNGKey(cfg.seed), REPLAY_SALT)
    groups = [g for g in cell.groups if g.physics_n][:max_groups]
    by_morph: dict[str, list] = {}
    for g in groups:
        by_morph.setdefault(g.morphology, []).append(g)
    for morph, grps in by_morph.items():
        robot = build_robot(cfg, morph)
        dtype = jnp.float64 if jax.config.jax_enable_x64 else jnp.float32
        model = make_sim_model(robot, caves[0], physics_dt=options.physics_dt, dtype=dtype)
        run = functools.partial(_recorded_batch, model, options=options, planner=planner)
        for g in grps:
            stance = next((s for s in cell.stances if (s["cave"], s["task"], s["family"], s["planner"])
                           == (0, 0, g.family, g.planner)), None)
            if stance is None:
                continue
            task = build_tasks(cfg, robot, g.family, 0)[0]
            gkey = jax.random.fold_in(key, len(parts))
            trials = make_trials(model, options, caves[0], np.asarray(stance["assignment"]), task, per_group, gkey,
                                 robot=robot, upper=np.asarray(stance["upper"]))
            out, trace = run(trials)
            out = jax.tree_util.tree_map(np.asarray, out)
            trace = jax.tree_util.tree_map(np.asarray, trace)
            det = np.stack([detach_times(trace.tensions[i], out.detached[i], options.physics_dt)
                            for i in range(per_group)])
            code = lambda k, v: np.full(per_group, labels[k].index(v), np.int64)  # noqa: E731
            parts.append(dict(position=trace.position, quat=trace.quat, sites=np.asarray(trials.sites),
                              attachments=np.asarray(robot.attachments, float), detach_time=det,
                              planner=code("planner", g.planner), morphology=code("morphology", g.morphology),
                              family=code("family", g.family), cave=np.zeros(per_group, np.int64),
                              task=np.zeros(per_group, np.int64), trial=np.arange(per_group, dtype=np.int64),
                              outcome=out.outcome.astype(np.int64),
                              peak_position_error=out.peak_position_error.astype(float)))
    if not parts:
        return None
    steps = min(p["position"].shape[1] for p in parts)
    r = {k: np.concatenate([p[k][:, :steps] if k in ("position", "quat") else p[k] for p in parts])
         for k in parts[0] if k != "attachments"}
    r["attachments"] = parts[0]["attachments"]
    r["time"] = np.arange(steps) * options.physics_dt
    from rbmc.dash.rollouts import validate

    return validate(r, source="replay_rollouts")
