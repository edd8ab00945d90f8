"""The stance MILP as sparse matrices, solved by HiGHS (highspy) or SCIP (pyscipopt) directly.

Used by ``formulation="fast"``: the same model as eq. (3)-(9) but with one scale kappa for all
(pose, direction) pairs when the task polytope is symmetric (every -E_k is also a direction; then
0 lies in every admissible interval and min_k max{s : w + s E_k in Z} = max{s : w + s E_k in Z
for all k}), and with a warm-start incumbent (from the local search) handed to the solver, which
the cvxpy interface cannot do. Talking to the solvers directly also gives the true status, dual
bound and gap.

Columns: x (n_pairs, binary), T (n_poses * n_basis * n_pairs), kappa (1 or n_poses * n_basis),
and the epigraph variable z when kappa is per (pose, direction).
"""

from __future__ import annotations

import dataclasses
import math
import time

import numpy as np
import scipy.sparse as sp

from rbmc.plan.stance.problem import StanceProblem
from rbmc.plan.stance.solve import MIP_REL_GAP, MilpOutcome, _rel_gap, quiet


@dataclasses.dataclass(frozen=True)
class SparseMilp:
    """maximise cost @ v s.t. row_lo <= A v <= row_hi, col_lo <= v <= col_hi, v[:n_int] integer."""

    cost: np.ndarray
    a: sp.csc_matrix
    row_lo: np.ndarray
    row_hi: np.ndarray
    col_lo: np.ndarray
    col_hi: np.ndarray
    n_int: int
    n_pairs: int


def build_milp(prob: StanceProblem, *, shared_kappa: bool | None = None) -> SparseMilp:
    """Sparse matrices of the stance MILP (see module docstring)."""
    if shared_kappa is None:
        shared_kappa = prob.symmetric
    P, K, n = prob.n_poses, prob.directions.shape[0], prob.n_pairs
    pk = P * K
    nk = 1 if shared_kappa else pk
    i_t, i_k = n, n + pk * n
    ncol = i_k + nk + (0 if shared_kappa else 1)
    rows, cols, vals, lo, hi = [], [], [], [], []
    r = 0
    # (4) each boom to exactly one site
    rows.append(prob.boom_of)
    cols.append(np.arange(n))
    vals.append(np.ones(n))
    lo.append(np.ones(prob.n_booms))
    hi.append(np.ones(prob.n_booms))
    r += prob.n_booms
    # (5) each site at most one boom (only sites that have a pair)
    used_sites, site_row = np.unique(prob.site_of, return_inverse=True)
    rows.append(r + site_row)
    cols.append(np.arange(n))
    vals.append(np.ones(n))
    lo.append(np.full(used_sites.size, -np.inf))
    hi.append(np.ones(used_sites.size))
    r += used_sites.size
    # (8) T_pk,e - u_e x_e <= 0
    idx = np.arange(pk * n)
    rows += [r + idx, r + idx]
    cols += [i_t + idx, np.tile(np.arange(n), pk)]
    vals += [np.ones(pk * n), -np.tile(prob.upper, pk)]
    lo.append(np.full(pk * n, -np.inf))
    hi.append(np.zeros(pk * n))
    r += pk * n
    # (9) G_p T_pk - kappa E_k = w_p
    for p in range(P):
        for k in range(K):
            q = p * K + k
            rows.append(r + 6 * q + np.repeat(np.arange(6), n))
            cols.append(i_t + q * n + np.tile(np.arange(n), 6))
            vals.append(prob.g[p].reshape(-1))
            rows.append(r + 6 * q + np.arange(6))
            cols.append(np.full(6, i_k + (0 if shared_kappa else q)))
            vals.append(-prob.directions[k])
            lo.append(prob.wrenches[p])
            hi.append(prob.wrenches[p])
    r += 6 * pk
    if not shared_kappa:  # z <= kappa_pk
        z = i_k + nk
        idx = np.arange(pk)
        rows += [r + idx, r + idx]
        cols += [np.full(pk, z), i_k + idx]
        vals += [np.ones(pk), -np.ones(pk)]
        lo.append(np.full(pk, -np.inf))
        hi.append(np.zeros(pk))
        r += pk
    a = sp.csc_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(r, ncol))
    cost = np.zeros(ncol)
    cost[-1] = 1.0
    col_lo = np.zeros(ncol)
    col_hi = np.full(ncol, np.inf)
    col_hi[:n] = 1.0
    return SparseMilp(cost, a, np.concatenate(lo), np.concatenate(hi), col_lo, col_hi, n, n)


def solve_highs(m: SparseMilp, time_limit: float, *, start_x: np.ndarray | None = None,
                options: dict | None = None) -> tuple[MilpOutcome, np.ndarray | None]:
    """Solve with highspy; returns (outcome, x (n_pairs,) or None)."""
    import highspy

    lp = highspy.HighsLp()
    ncol, nrow = m.a.shape[1], m.a.shape[0]
    lp.num_col_, lp.num_row_ = ncol, nrow
    lp.col_cost_ = -m.cost  # HiGHS minimises
    lp.col_lower_, lp.col_upper_ = m.col_lo, m.col_hi
    lp.row_lower_, lp.row_upper_ = m.row_lo, m.row_hi
    lp.a_matrix_.format_ = highspy.MatrixFormat.kColwise
    lp.a_matrix_.start_, lp.a_matrix_.index_, lp.a_matrix_.value_ = m.a.indptr, m.a.indices, m.a.data
    lp.a_matrix_.num_col_, lp.a_matrix_.num_row_ = ncol, nrow
    lp.integrality_ = [highspy.HighsVarType.kInteger] * m.n_int + [highspy.HighsVarType.kContinuous] * (ncol - m.n_int)
    t0 = time.perf_counter()
    with quiet():
        h = highspy.Highs()
        h.setOptionValue("output_flag", False)
        h.setOptionValue("time_limit", float(time_limit))
        h.setOptionValue("mip_rel_gap", MIP_REL_GAP)
        h.setOptionValue("mip_abs_gap", 1e-9)
        for k, v in (options or {}).items():
            h.setOptionValue(k, v)
        h.passModel(lp)
        if start_x is not None:  # a partial start (the integers): HiGHS completes the rest
            idx = np.arange(m.n_int, dtype=np.int32)
            h.setSolution(int(m.n_int), idx, np.asarray(start_x, float))
        h.run()
        status = h.getModelStatus()
        info = h.getInfo()
        values = np.array(h.getSolution().col_value) if info.primal_solution_status == 2 else None
    wall = time.perf_counter() - t0
    name = h.modelStatusToString(status).lower()
    if "infeasible" in name:
        return MilpOutcome("infeasible", math.nan, math.nan, math.inf, False, wall, name), None
    has = values is not None
    obj = -float(info.objective_function_value) if has else math.nan
    bound = -float(info.mip_dual_bound)
    gap = _rel_gap(obj, bound) if has else math.inf
    if name == "optimal" and has:
        st = "optimal" if gap <= MIP_REL_GAP * (1 + 1e-9) else "gap_limit"
    elif "time" in name:
        st = "time_limit"
    else:
        st = "error"
    x = values[: m.n_pairs] if has else None
    return MilpOutcome(st, obj, bound, gap, has, wall, name), x


def solve_scip(m: SparseMilp, time_limit: float, *, start_x: np.ndarray | None = None,
               options: dict | None = None) -> tuple[MilpOutcome, np.ndarray | None]:
    """Solve with pyscipopt; returns (outcome, x (n_pairs,) or None)."""
    from pyscipopt import Model, quicksum

    model = Model()
    model.hideOutput(True)
    ncol = m.a.shape[1]
    v = [model.addVar(vtype="B" if c < m.n_int else "C", lb=float(m.col_lo[c]),
                      ub=None if not np.isfinite(m.col_hi[c]) else float(m.col_hi[c])) for c in range(ncol)]
    a = m.a.tocsr()
    for r in range(a.shape[0]):
        s, e = a.indptr[r], a.indptr[r + 1]
        expr = quicksum(float(val) * v[int(c)] for c, val in zip(a.indices[s:e], a.data[s:e]))
        lo, hi = m.row_lo[r], m.row_hi[r]
        if lo == hi:
            model.addCons(expr == float(lo))
        else:
            if np.isfinite(hi):
                model.addCons(expr <= float(hi))
            if np.isfinite(lo):
                model.addCons(expr >= float(lo))
    model.setObjective(quicksum(float(m.cost[c]) * v[c] for c in np.flatnonzero(m.cost)), "maximize")
    model.setParams({"limits/time": float(time_limit), "limits/gap": MIP_REL_GAP, "limits/absgap": 1e-9,
                     **(options or {})})
    if start_x is not None:
        sol = model.createPartialSol()
        for c in range(m.n_int):
            model.setSolVal(sol, v[c], float(start_x[c]))
        model.addSol(sol)
    t0 = time.perf_counter()
    with quiet():
        model.optimize()
    wall = time.perf_counter() - t0
    st = model.getStatus()
    if st == "infeasible":
        return MilpOutcome("infeasible", math.nan, math.nan, math.inf, False, wall, st), None
    has = model.getNSols() > 0
    obj = float(model.getPrimalbound()) if has else math.nan
    bound = float(model.getDualbound())
    gap = _rel_gap(obj, bound) if has else math.inf
    if st == "optimal" and has:
        status = "optimal" if gap <= MIP_REL_GAP * (1 + 1e-9) else "gap_limit"
    elif st == "timelimit":
        status = "time_limit"
    else:
        status = "error"
    x = None
    if has:
        best = model.getBestSol()
        x = np.array([model.getSolVal(best, v[c]) for c in range(m.n_int)])
    return MilpOutcome(status, obj, bound, gap, has, wall, st), x
