"""Shared vocabularies: every name and integer code that configs, records.parquet, summary.json and
stances.json use, defined once (stdlib only, the lowest layer with rbmc.errors).

The codes are on-disk formats: a record's ``planner`` / ``morphology`` / ``family`` column holds
the index into PLANNERS / MORPHOLOGIES / FAMILIES (also stored as the records' ``rbmc.labels``
metadata), ``outcome`` a StaticOutcome, ``physics_outcome`` a PhysicsOutcome (or NOT_SIMULATED),
``tension_status`` a TensionStatus. Never reorder or renumber them.
"""

from __future__ import annotations

import enum

from rbmc.errors import InputError

PLANNERS = ["naive", "optimal", "robust"]
"""Stance planners of a Monte-Carlo run (config ``planning.planners``), record code = index
(append only)."""


class Morphology(str, enum.Enum):
    """``cable``: pure tension members. ``boom``: tension plus a bounded net shoulder moment."""

    CABLE = "cable"
    BOOM = "boom"

    @classmethod
    def _missing_(cls, value):
        if isinstance(value, str):
            for m in cls:
                if m.value == value.strip().lower():
                    return m
        return None

    @classmethod
    def parse(cls, value) -> "Morphology":
        try:
            return cls(value)
        except ValueError:
            raise InputError(f"morphology: {value!r} is not one of {[m.value for m in cls]}") from None


MORPHOLOGIES = [m.value for m in Morphology]
"""Robot morphologies (config ``robot.morphologies``), record code = index: cable 0, boom 1."""


class TaskFamily(str, enum.Enum):
    SINGLE_POSE = "single_pose"
    PICK_AND_PLACE = "pick_and_place"
    CUSTOM = "custom"


FAMILIES = [TaskFamily.SINGLE_POSE.value, TaskFamily.PICK_AND_PLACE.value]
"""Task families a run samples (config ``tasks.families``), record code = index."""
FAMILY_INDEX = {f: i for i, f in enumerate(FAMILIES)}
"""Family -> record code; also folded into the seeds of a cell's tasks and trial keys."""
LABELS = {"planner": PLANNERS, "morphology": MORPHOLOGIES, "family": FAMILIES}
"""Record column -> names by code."""


def labels(planners) -> dict:
    """The records' labels (records.parquet metadata ``rbmc.labels``) of a run planning
    ``planners``: ``LABELS`` with the planner names cut after the last one used (at least naive
    and optimal; every code stays valid), so a run without "robust" writes the labels it wrote
    before the robust planner existed."""
    n = max([2] + [1 + PLANNERS.index(p) for p in planners])
    return {**LABELS, "planner": PLANNERS[:n]}


class StaticOutcome(enum.IntEnum):
    """Per-trial outcome of the static (geometric and tension) Monte-Carlo check, stored as int8
    in the records' ``outcome`` column."""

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


STATIC_OUTCOMES = [o.name.lower() for o in StaticOutcome]
"""Names by code: success, geometric_failure, stochastic_failure, not_evaluated."""
RATED_OUTCOMES = STATIC_OUTCOMES[:3]
"""The outcomes a summary group rates (keys of summary.json groups); not_evaluated is excluded."""


class PhysicsOutcome(enum.IntEnum):
    """Per-trial outcome of a physics rollout (rbmc.sim, ``SimOutcome.outcome``; the records'
    ``physics_outcome`` column, int8, NOT_SIMULATED where the trial was not rolled out).

    HELD: pose errors within tolerance for the whole rollout, body never lost.
    RECOVERED: the errors left the tolerance at some time and stayed inside it for the final
      settle_time seconds.
    UNSETTLED: left the tolerance and was still outside it (or re-left it) in the final
      settle_time seconds, without reaching the wall (e.g. swinging on the remaining booms).
    LOST: a body corner crossed the cave wall (cylinder) at some time.
    """

    HELD = 0
    RECOVERED = 1
    UNSETTLED = 2
    LOST = 3


PHYSICS_OUTCOMES = [o.name.lower() for o in PhysicsOutcome]
"""Names by code: held, recovered, unsettled, lost."""
NOT_SIMULATED = -1
"""``physics_outcome`` of a trial that was not rolled out."""


class TensionStatus(enum.IntEnum):
    """Per-instance outcome of the tension planner (stored as int32 in `TensionPlan.status`, and
    per trial in the records' ``tension_status`` column)."""

    OPTIMAL = 0
    """Feasible; KKT conditions met to tolerance: `t` is the optimum of eq. 10-12."""
    INFEASIBLE = 1
    """No tensions within the bounds produce w (phase-1 margin <= 0). `t` is the
    least-violation point (see `TensionPlan.t`)."""
    OUT_OF_SPAN = 2
    """The attached booms cannot produce the equality part of w at all (e.g. fewer than 6
    attached cables or 3 attached booms, or a degenerate geometry)."""
    MAX_ITERATIONS = 3
    """Feasible (strictly interior point found), but phase 2 did not reach the optimality
    tolerance within its budget: `t` is feasible, possibly suboptimal."""
    UNDECIDED = 4
    """Phase 1 ran out of iterations with margin <= 0: flagged infeasible."""
    DEGENERATE = 5
    """The equality rows of the attached booms are rank-deficient (fewer than 6 attached cables
    or 3 booms, or collinear geometry) and w lies in their span: the planner searched only a
    subspace of the solutions of the equality. `feasible` is True only if a strictly feasible
    point was found there (then it is one); `t` is then the best tension vector in that subspace,
    possibly not the optimum."""
    NEAR_OPTIMAL = 6
    """Feasible, phase 2 stopped short of the KKT tolerance (in float32 the iterate freezes at
    rounding a little above it), but certified: the iterate is strictly inside the bounds (and
    the torque ball), the equality holds to max |G_eq t - w_eq| <= eq (1 + max |w_eq|) (scaled
    by max upper; eq = 1e-5 float32, 1e-12 float64), and weak duality with the final multipliers
    bounds the objective's gap, optimum log_p - log_p <= 1e-3 (float32) / 1e-8 (float64)
    (``rbmc.plan.tension.ipm.gap_bound``). A success: `t` is a feasible plan within that bound
    of the optimum. (Float32 OPTIMAL plans themselves certify to ~4e-4 by the same bound.)"""
