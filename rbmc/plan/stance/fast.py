"""``formulation="fast"``: an incumbent from the closed-form local search, then an exact solve
that starts from it.

The exact part is the stance MILP of ``milp.py`` (one shared kappa when the task polytope is
symmetric) solved by HiGHS or SCIP with the incumbent as a warm start.
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np

from rbmc.plan.stance import heuristic
from rbmc.plan.stance.evaluate import batch_metric
from rbmc.plan.stance.milp import build_milp, solve_highs, solve_scip
from rbmc.plan.stance.problem import StanceProblem


@dataclasses.dataclass(frozen=True)
class FastResult:
    pairs: np.ndarray | None
    status: str
    bound: float
    gap: float
    source: str
    details: dict


def solve(prob: StanceProblem, *, solver: str = "highs", time_limit: float = 300.0, seed: int = 0,
          n_starts: int = 6) -> FastResult:
    t0 = time.perf_counter()
    inc = heuristic.search(prob, n_starts=n_starts, seed=seed)
    details = {"heuristic_metric": inc.metric if math.isfinite(inc.metric) else None,
               "heuristic_time_s": inc.solve_time_s, "heuristic_evaluations": inc.evaluations}
    m = build_milp(prob)
    start = None
    if inc.pairs is not None and math.isfinite(inc.metric):
        start = np.zeros(prob.n_pairs)
        start[inc.pairs] = 1.0
    remaining = max(time_limit - (time.perf_counter() - t0), 1e-3)
    run = solve_highs if solver == "highs" else solve_scip
    out, x = run(m, remaining, start_x=start)
    details.update(solver_status=out.message, solver_time_s=out.solve_time_s, solver_objective=out.objective)
    if out.status == "infeasible" or (x is None and start is None):
        return FastResult(None, out.status if out.status != "time_limit" else "time_limit", math.nan, math.inf,
                          "solver", details)
    pairs, source = inc.pairs, "heuristic"
    if x is not None:
        cand = np.flatnonzero(x > 0.5)
        cand = cand[np.argsort(prob.boom_of[cand])]
        if cand.size == prob.n_booms:
            val = float(batch_metric(prob, cand[None])[0][0])
            if pairs is None or val > inc.metric * (1 + 1e-9) + 1e-12:
                pairs, source = cand, "solver"
    return FastResult(pairs, out.status, out.bound, out.gap, source, details)
