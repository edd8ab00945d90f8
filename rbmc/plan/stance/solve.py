"""Running a cvxpy MILP with HiGHS or SCIP and reading back an honest outcome.

Both solvers are asked for a relative MIP gap of ``MIP_REL_GAP``; a plan is "optimal" only when the
solver proved it within that gap. A time-limited incumbent is "time_limit" with its gap, never
"optimal".
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import os
import sys
import time

import cvxpy as cp

from rbmc.errors import InputError

SOLVERS = ("highs", "scip")
#: Relative MIP gap asked of the solvers (the issue's acceptance tolerance).
MIP_REL_GAP = 1e-6


def check_solver(solver: str) -> str:
    name = str(solver).strip().lower()
    if name not in SOLVERS:
        raise InputError(f"solver: {solver!r} is not one of {list(SOLVERS)}")
    if name.upper() not in cp.installed_solvers():
        raise InputError(f"solver: {name!r} is not installed (installed: {cp.installed_solvers()})")
    return name


@contextlib.contextmanager
def quiet():
    """Silence C-level stdout/stderr (HiGHS prints its banner even with output off)."""
    try:
        sys.stdout.flush()
        sys.stderr.flush()
        saved = os.dup(1), os.dup(2)
    except (OSError, ValueError):  # no real file descriptors (e.g. some notebook kernels)
        yield
        return
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        os.dup2(devnull, 2)
        yield
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in (*saved, devnull):
            os.close(fd)


@dataclasses.dataclass(frozen=True)
class MilpOutcome:
    """status: optimal | time_limit | infeasible | error; objective: incumbent value (nan if none);
    bound: proven dual bound; gap: relative gap |bound - objective| / |objective| (inf if none);
    has_solution: whether the variables hold an incumbent; solve_time_s: solver wall time."""

    status: str
    objective: float
    bound: float
    gap: float
    has_solution: bool
    solve_time_s: float
    message: str = ""


def _rel_gap(obj: float, bound: float) -> float:
    if not (math.isfinite(obj) and math.isfinite(bound)):
        return math.inf
    return abs(bound - obj) / max(abs(obj), 1e-10)


def solve_milp(prob: cp.Problem, solver: str, time_limit: float, *, sense: str = "max",
               options: dict | None = None) -> MilpOutcome:
    """Solve ``prob`` (a MILP) and report what the solver proved."""
    options = dict(options or {})
    t0 = time.perf_counter()
    try:
        with quiet():
            if solver == "highs":
                prob.solve(solver=cp.HIGHS, verbose=False, time_limit=float(time_limit),
                           mip_rel_gap=MIP_REL_GAP, mip_abs_gap=1e-9, **options)
            else:
                params = {"limits/time": float(time_limit), "limits/gap": MIP_REL_GAP,
                          "limits/absgap": 1e-9, **options}
                prob.solve(solver=cp.SCIP, verbose=False, scip_params=params)
    except (cp.SolverError, KeyError, ValueError) as e:
        return MilpOutcome("error", math.nan, math.nan, math.inf, False, time.perf_counter() - t0, str(e))
    wall = time.perf_counter() - t0
    st = prob.status
    if st in (cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE):
        return MilpOutcome("infeasible", math.nan, math.nan, math.inf, False, wall)
    if solver == "highs":
        info = prob.solver_stats.extra_stats
        has = st in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE, cp.USER_LIMIT) and int(info.primal_solution_status) == 2
        obj = float(info.objective_function_value) if has else math.nan
        bound = float(info.mip_dual_bound)
        if sense == "max":  # cvxpy hands HiGHS the minimisation of -objective
            obj, bound = -obj, -bound
        gap = _rel_gap(obj, bound) if has else math.inf
        if st == cp.OPTIMAL and has:
            status = "optimal" if gap <= MIP_REL_GAP * (1 + 1e-9) else "gap_limit"
        elif st == cp.USER_LIMIT:
            status = "time_limit"
        else:
            status = "error"
        return MilpOutcome(status, obj, bound, gap, has, wall, str(st))
    model = prob.solver_stats.extra_stats["model"]
    scip_status = prob.solver_stats.extra_stats["scip_status"]
    has = model.getNSols() > 0
    obj = float(model.getPrimalbound()) if has else math.nan
    bound = float(model.getDualbound())
    if sense == "max":
        obj, bound = -obj, -bound
    gap = _rel_gap(obj, bound) if has else math.inf
    if scip_status == "optimal" and has:
        status = "optimal" if gap <= MIP_REL_GAP * (1 + 1e-9) else "gap_limit"
    elif scip_status == "timelimit":
        status = "time_limit"
    elif scip_status == "infeasible":
        status = "infeasible"
    else:
        status = "error"
    return MilpOutcome(status, obj, bound, gap, has, wall, scip_status)
