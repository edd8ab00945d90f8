"""``formulation="fast"``: a closed-form local search for the incumbent, then an exact depth-first
branch-and-bound over boom assignments with closed-form facet-cut bounds (``bnb.py``).

No LP or MILP solver is involved: every bound is a valid inequality of the zonotope wrench space
(support function along a facet normal, linear in the assignment), every leaf is scored exactly
by the closed-form stance metric, and the search stops only when no unexplored subtree can beat
the incumbent by more than the relative tolerance ``MIP_REL_GAP / 2``. A time-limited search
reports "time_limit" with the best bound of the subtrees it did not finish.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from rbmc.plan.stance import heuristic
from rbmc.plan.stance.bnb import branch_and_bound
from rbmc.plan.stance.deadline import Deadline
from rbmc.plan.stance.problem import StanceProblem


@dataclasses.dataclass(frozen=True)
class FastResult:
    pairs: np.ndarray | None
    status: str
    bound: float
    gap: float
    source: str
    details: dict
    #: the top-K list ((pairs, metric), ...), best first (``bnb.BnbResult.top``)
    top: tuple = ()


def solve(prob: StanceProblem, *, time_limit: float = 300.0, seed: int = 0, n_starts: int = 6,
          deadline: Deadline | None = None, top_k: int = 1, top_gap: float | None = None) -> FastResult:
    """Local search, then the exact search, both under ``deadline`` (default: ``time_limit`` s
    from now). top_k, top_gap: the exact search's top-K list (``bnb``)."""
    deadline = deadline or Deadline(time_limit)
    inc = heuristic.search(prob, n_starts=n_starts, seed=seed, deadline=deadline)
    details = {"heuristic_metric": inc.metric if math.isfinite(inc.metric) else None,
               "heuristic_time_s": inc.solve_time_s, "heuristic_evaluations": inc.evaluations}
    starts = [(np.array(k), v) for k, v in inc.local_optima if v > -1e5]
    res = branch_and_bound(prob, starts, deadline=deadline, top_k=top_k, top_gap=top_gap)
    details.update(nodes=res.nodes, leaves=res.leaves, cuts=res.cuts, tuples=res.tuples, search_time_s=res.time_s)
    if res.pairs is None:
        return FastResult(None, res.status, math.nan, math.inf, "search", details)
    source = "heuristic" if res.found_by == "heuristic" else "solver"
    return FastResult(res.pairs, res.status, res.bound, res.gap, source, details, res.top)
