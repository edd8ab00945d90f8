"""Per-trial outcome codes of the static Monte-Carlo check (stored as int8 in the records)."""

from __future__ import annotations

import enum


class Outcome(enum.IntEnum):
    SUCCESS = 0
    """Every task wrench is in the wrench space at its sampled pose (cones respected) and no
    planned tension exceeds its site's sampled strength."""
    GEOMETRIC_FAILURE = 1
    """At some step no admissible tensions apply the wrench (outside the wrench space, or a boom
    leaves its non-interference cone at the sampled pose)."""
    STOCHASTIC_FAILURE = 2
    """Geometrically feasible, but a planned tension exceeds a sampled grasp strength."""
    NOT_EVALUATED = 3
    """The stance could not be planned (solver failure, infeasible, time limit without an
    incumbent): the trials were not run. Never counted as a failure of the planner."""


OUTCOME_NAMES = [o.name.lower() for o in Outcome]
