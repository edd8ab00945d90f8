"""Per-trial rollout outcomes (codes: rbmc.vocab.PhysicsOutcome)."""

from __future__ import annotations

import dataclasses

import jax
import numpy as np

from rbmc.vocab import PhysicsOutcome


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class SimOutcome:
    """Outcomes of a batch of rollouts; every field has leading axis (n_trials,).

    Times are s from the rollout start; ``inf`` where the event never happened. Statistics stop
    accumulating when the body is lost.

    Attributes:
      outcome: ``PhysicsOutcome`` code, int32 (n_trials,).
      lost: a corner crossed the cave wall, bool (n_trials,). lost_time: s (n_trials,).
      peak_position_error: max |p - p_ref|, m (n_trials,).
      peak_orientation_error: max angle(q, q_ref), rad (n_trials,).
      final_position_error, final_orientation_error: at the end (or when lost), m / rad (n_trials,).
      first_exceed_time: first time outside the tolerance, s (n_trials,).
      last_exceed_time: last time outside the tolerance, s (n_trials,); -inf if never.
      detached: booms whose grasp failed during the rollout (or were detached at start), bool
        (n_trials, n_booms).
      n_detached: number of grasps that failed during the rollout, int32 (n_trials,).
      first_detach_time: s (n_trials,).
      infeasible_replans: control steps whose tension plan was infeasible, int32 (n_trials,).
      first_infeasible_time: s (n_trials,).
      peak_tension: max applied boom tension, N (n_trials,).
    """

    outcome: jax.Array
    lost: jax.Array
    lost_time: jax.Array
    peak_position_error: jax.Array
    peak_orientation_error: jax.Array
    final_position_error: jax.Array
    final_orientation_error: jax.Array
    first_exceed_time: jax.Array
    last_exceed_time: jax.Array
    detached: jax.Array
    n_detached: jax.Array
    first_detach_time: jax.Array
    infeasible_replans: jax.Array
    first_infeasible_time: jax.Array
    peak_tension: jax.Array

    def to_numpy(self) -> dict[str, np.ndarray]:
        """The fields as numpy arrays (for records / Parquet)."""
        return {f.name: np.asarray(getattr(self, f.name)) for f in dataclasses.fields(self)}

    def summary(self) -> dict:
        """Fractions of each outcome and a few means (JSON-ready)."""
        code = np.asarray(self.outcome)
        n = int(code.size)
        out = {"n_trials": n}
        for o in PhysicsOutcome:
            out[o.name.lower()] = float(np.mean(code == o)) if n else float("nan")
        out["any_detachment"] = float(np.mean(np.asarray(self.n_detached) > 0)) if n else float("nan")
        out["any_infeasible_replan"] = float(np.mean(np.asarray(self.infeasible_replans) > 0)) if n else float("nan")
        held = ~np.asarray(self.lost)
        pe = np.asarray(self.peak_position_error)[held]
        out["median_peak_position_error_not_lost"] = float(np.median(pe)) if pe.size else float("nan")
        return out
