"""Reference tension solver: one instance at a time, float64, exact objective (tests, 2nd opinion).

Independent of the JAX interior point on purpose:
- feasibility with margin (same definition as `wrench_feasible`): an LP solved by HiGHS
  (scipy.optimize.linprog) for cables, an SOCP solved by Clarabel through a DPP cvxpy problem
  (built once per n_booms) for booms;
- eq. 10-12 with the *exact* objective sum log Phi (scipy.special.log_ndtr, gradient from the
  Mills ratio): SLSQP (an active-set quasi-Newton SQP), seeded from the strictly interior
  max-margin point. cvxpy's log_normcdf is only a quadratic approximation, and log Phi is not
  exponential-cone representable, so no conic formulation of eq. 10 is exact.
"""

from __future__ import annotations

import functools
import math
import warnings

import numpy as np
import scipy.optimize
import scipy.special

from rbmc.errors import InputError
from rbmc.plan.tension.solver import TensionPlan, TensionStatus


def _mills(x):
    x = np.asarray(x, np.float64)
    out = np.empty_like(x)
    neg = x < 0
    out[neg] = math.sqrt(2.0 / math.pi) / scipy.special.erfcx(-x[neg] / math.sqrt(2.0))
    xp = x[~neg]
    out[~neg] = np.exp(-0.5 * xp * xp - 0.5 * math.log(2 * math.pi) - scipy.special.log_ndtr(xp))
    return out


def _check(G, w, upper, mu, sigma, shoulder):
    G = np.asarray(G, np.float64)
    if G.ndim != 2 or G.shape[0] != 6:
        raise InputError(f"G: expected shape (6, n_booms) (one instance), got {G.shape}")
    n = G.shape[1]
    w = np.asarray(w, np.float64)
    if w.shape != (6,):
        raise InputError(f"w: expected shape (6,), got {w.shape}")
    out = []
    for name, x in (("upper", upper), ("mu", mu), ("sigma", sigma)):
        x = np.broadcast_to(np.asarray(x, np.float64), (n,)).copy()
        out.append(x)
    upper, mu, sigma = out
    if np.any(upper < 0):
        raise InputError("upper: must be >= 0 (0 marks a detached boom)")
    if np.any(sigma <= 0):
        raise InputError("sigma: must be > 0")
    if shoulder is not None:
        shoulder = float(shoulder)
        if shoulder < 0:
            raise InputError("shoulder: must be >= 0")
    return G, w, upper, mu, sigma, shoulder


@functools.lru_cache(maxsize=None)
def _boom_margin_problem(n: int):
    import cvxpy as cp

    P = dict(Gf=cp.Parameter((3, n)), Gt=cp.Parameter((3, n)), wf=cp.Parameter(3),
             wt=cp.Parameter(3), u=cp.Parameter(n, nonneg=True), act=cp.Parameter(n, nonneg=True),
             s=cp.Parameter(nonneg=True), kap=cp.Parameter(nonneg=True), cap=cp.Parameter())
    t, m = cp.Variable(n), cp.Variable()
    cons = [P["Gf"] @ t == P["wf"], t >= cp.multiply(P["act"], m),
            t <= P["u"] - cp.multiply(P["act"], m),
            cp.norm(P["wt"] - P["Gt"] @ t) <= P["s"] - P["kap"] * m, m <= P["cap"]]
    prob = cp.Problem(cp.Maximize(m), cons)
    assert prob.is_dcp(dpp=True)
    return prob, P, t, m


def wrench_margin_reference(G, w, upper, shoulder=None):
    """(margin, t) of the phase-1 problem of `wrench_feasible` for one instance.

    margin = -inf (and t = None) when the equality part of w is outside the span of the attached
    booms (the LP/SOCP is infeasible).
    """
    G, w, upper, _, _, shoulder = _check(G, w, upper, 0.0, 1.0, shoulder)
    n = G.shape[1]
    act = upper > 0
    cap = upper.max(initial=0.0) if np.any(act) else 1.0  # = T of the JAX solver
    if shoulder is None:
        c = np.zeros(n + 1)
        c[-1] = -1.0
        idx = np.flatnonzero(act)
        A_ub = np.zeros((2 * len(idx), n + 1))
        A_ub[np.arange(len(idx)), idx] = -1.0
        A_ub[len(idx) + np.arange(len(idx)), idx] = 1.0
        A_ub[:, -1] = 1.0
        b_ub = np.concatenate([np.zeros(len(idx)), upper[idx]])
        A_eq = np.concatenate([G * act, np.zeros((6, 1))], axis=1)
        bounds = [(None, None) if a else (0.0, 0.0) for a in act] + [(None, cap)]
        res = scipy.optimize.linprog(c, A_ub=A_ub if len(idx) else None,
                                     b_ub=b_ub if len(idx) else None, A_eq=A_eq, b_eq=w,
                                     bounds=bounds, method="highs")
        if res.status == 2:
            return -math.inf, None
        if res.status != 0:
            raise RuntimeError(f"HiGHS failed on the margin LP: {res.message}")
        return float(res.x[-1]), res.x[:n]
    prob, P, t, m = _boom_margin_problem(n)
    Ga = G * act
    P["Gf"].value, P["Gt"].value = Ga[:3], Ga[3:]
    P["wf"].value, P["wt"].value = w[:3], w[3:]
    P["u"].value, P["act"].value = upper * act, act.astype(np.float64)
    P["s"].value, P["cap"].value = shoulder, cap
    P["kap"].value = shoulder / (2.0 * cap)
    with warnings.catch_warnings():
        # "Solution may be inaccurate" is cvxpy relaying OPTIMAL_INACCURATE, which we accept
        # (its 1e-10 tolerances are far inside the 1e-7 feasibility band the tests use).
        warnings.simplefilter("ignore", UserWarning)
        prob.solve(solver="CLARABEL", tol_gap_abs=1e-10, tol_gap_rel=1e-10, tol_feas=1e-10)
    if prob.status in ("infeasible", "infeasible_inaccurate"):
        return -math.inf, None
    if prob.status not in ("optimal", "optimal_inaccurate"):
        raise RuntimeError(f"Clarabel failed on the boom margin SOCP: {prob.status}")
    return float(m.value), np.asarray(t.value)


def solve_tensions_reference(G, w, upper, mu, sigma, shoulder=None, *, ftol: float = 1e-13,
                             maxiter: int = 1000) -> TensionPlan:
    """Eq. 10-12 for ONE instance (G (6, n), w (6,), upper/mu/sigma (n,) or scalar, shoulder
    None or scalar), float64 numpy; arguments and result fields as in `solve_tensions`.

    `kkt_residual` is the final max |equality residual| (N) and `iterations` SLSQP's count.
    Infeasible instances return the max-margin (least-violation) point, flagged, or zeros when
    w is outside the span of the attached booms.
    """
    G, w, upper, mu, sigma, shoulder = _check(G, w, upper, mu, sigma, shoulder)
    n = G.shape[1]
    act = upper > 0
    boom = shoulder is not None
    margin, t0 = wrench_margin_reference(G, w, upper, shoulder)
    Ga = G * act
    Aeq, beq = (Ga[:3], w[:3]) if boom else (Ga, w)

    def finish(t, feasible, status, nit):
        t = np.where(act, t, 0.0)
        tau = w[3:] - G[3:] @ t if boom else np.zeros(3)
        log_p = float(np.sum(np.where(act, scipy.special.log_ndtr((mu - t) / sigma), 0.0)))
        res = float(np.max(np.abs(Aeq @ t - beq)))
        return TensionPlan(t=t, tau=tau, log_p=log_p, feasible=feasible, margin=margin,
                           status=int(status), kkt_residual=res, iterations=nit)

    if t0 is None:
        return finish(np.zeros(n), False, TensionStatus.OUT_OF_SPAN, 0)
    if margin <= 0:
        return finish(t0, False, TensionStatus.INFEASIBLE, 0)

    # SLSQP's ftol is absolute: a flat objective (every grasp far from its strength, gradient
    # ~1e-6) is scaled to a unit gradient at the start, else it stops short (measured ~1e-7).
    fscale = 1.0 / min(1.0, max(float(np.max(np.abs(act * _mills((mu - t0) / sigma) / sigma))), 1e-12))

    def f(t):
        return -fscale * float(np.sum(act * scipy.special.log_ndtr((mu - t) / sigma)))

    def grad(t):
        return fscale * act * _mills((mu - t) / sigma) / sigma

    cons = [{"type": "eq", "fun": lambda t: Aeq @ t - beq, "jac": lambda t: Aeq}]
    if boom:
        Gt, wt = Ga[3:], w[3:]
        cons.append({"type": "ineq", "fun": lambda t: np.array([shoulder**2 - np.sum((wt - Gt @ t) ** 2)]),
                     "jac": lambda t: (2.0 * Gt.T @ (wt - Gt @ t))[None, :]})
    bounds = [(0.0, float(ui)) for ui in upper]
    res = scipy.optimize.minimize(f, t0, jac=grad, bounds=bounds, constraints=cons,
                                  method="SLSQP", options={"ftol": ftol, "maxiter": maxiter})
    t, nit, success = np.clip(res.x, 0.0, upper), int(res.nit), res.success
    status = TensionStatus.OPTIMAL if success else TensionStatus.MAX_ITERATIONS
    return finish(t, True, status, nit)
