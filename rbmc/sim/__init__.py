"""Physics rollouts of stances with the tension planner in the loop (MJX, batched).

``import rbmc.sim`` needs JAX, mujoco and mujoco-mjx only (no rerun, no cvxpy); the tension
planner (rbmc.plan.tension) is imported when a rollout first needs it.
"""

from rbmc.sim.model import SimModel as SimModel, build_mjcf as build_mjcf, make_sim_model as make_sim_model
from rbmc.models.physics import PhysicsOptions as PhysicsOptions
from rbmc.sim.outcomes import SimOutcome as SimOutcome
from rbmc.vocab import PhysicsOutcome as PhysicsOutcome
from rbmc.sim.rollout import (
    TrialInputs as TrialInputs,
    concat_trials as concat_trials,
    make_trials as make_trials,
    rollout_batch as rollout_batch,
    rollout_one as rollout_one,
)

__all__ = [
    "PhysicsOptions", "PhysicsOutcome", "SimModel", "SimOutcome", "TrialInputs", "build_mjcf", "concat_trials",
    "make_sim_model", "make_trials", "rollout_batch", "rollout_one",
]
