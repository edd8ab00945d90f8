"""Tension planner (paper eq. 10-12): batched JAX interior point, exact log Phi, reference solver.

`solve_tensions` is the pure-JAX planner (jit/vmap, float32/float64); `solve_tensions_reference`
solves one instance with scipy/HiGHS/Clarabel for tests and second opinions; `wrench_feasible` /
`boom_wrench_feasible` are the planner's phase 1 (feasibility with margin) on their own.
"""

from rbmc.plan.tension.log_phi import inverse_mills as inverse_mills
from rbmc.plan.tension.log_phi import log_ndtr as log_ndtr
from rbmc.plan.tension.log_phi import log_ndtr_derivatives as log_ndtr_derivatives
from rbmc.plan.tension.reference import solve_tensions_reference as solve_tensions_reference
from rbmc.plan.tension.reference import wrench_margin_reference as wrench_margin_reference
from rbmc.plan.tension.solver import TensionPlan as TensionPlan
from rbmc.plan.tension.solver import TensionStatus as TensionStatus
from rbmc.plan.tension.solver import boom_wrench_feasible as boom_wrench_feasible
from rbmc.plan.tension.solver import solve_tensions as solve_tensions
from rbmc.plan.tension.solver import wrench_feasible as wrench_feasible

__all__ = [
    "TensionPlan",
    "TensionStatus",
    "boom_wrench_feasible",
    "inverse_mills",
    "log_ndtr",
    "log_ndtr_derivatives",
    "solve_tensions",
    "solve_tensions_reference",
    "wrench_feasible",
    "wrench_margin_reference",
]
