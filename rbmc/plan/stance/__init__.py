"""Stance planners: which grasp site each boom clips to.

``plan_stance(robot, cave, task, method)`` with

- ``method="optimal"``: the paper's task-polytope MILP, eq. (3)-(9) (multi-pose tasks, the
  lambda-rescaled task polytope ``Task.directions``, site qualities). ``formulation="paper"`` is
  the literal cvxpy transcription; ``formulation="fast"`` returns the same optimum faster (see
  ``rbmc.plan.stance.fast``).
- ``method="naive"``: the paper's baseline (Section III-A): booms along their cone axes, nominal
  wrench feasible.
- ``method="heuristic"``: the local search alone (no optimality proof), for comparison.

Options of ``plan_stance``: ``top_k`` / ``top_gap`` (the K best distinct stances, proven, in
``StancePlan.candidates``), and the constraints of ``rbmc.plan.stance.margins``
(``chance_epsilon``, ``cone_margin``, ``max_reach``, ``pose_confidence``), all off by default.
``rbmc.plan.stance.halving.successive_halving`` picks the best of such candidates by paired
simulated trials (best-arm identification).

Every plan is scored by ``rbmc.wrench.stance_metric`` (float64), whatever the method, and
carries the solver status, proven gap, time and where its assignment came from.
"""

from rbmc.plan.stance.api import (
    cached_stance as cached_stance,
    FORMULATIONS as FORMULATIONS,
    METHODS as METHODS,
    StancePlan as StancePlan,
    plan_stance as plan_stance,
)
from rbmc.plan.stance.halving import HalvingResult as HalvingResult, successive_halving as successive_halving
from rbmc.plan.stance.margins import Margins as Margins
from rbmc.plan.stance.quality import QUALITIES as QUALITIES, site_qualities as site_qualities
from rbmc.plan.stance.solve import SOLVERS as SOLVERS

__all__ = ["FORMULATIONS", "HalvingResult", "METHODS", "Margins", "QUALITIES", "SOLVERS", "StancePlan", "cached_stance",
           "plan_stance", "site_qualities", "successive_halving"]
