"""Batched JAX tension planner: paper eq. 10-12, solved by a two-phase primal-dual interior point.

Problem, for one instance (eq. 10-12; cables have no tau, booms add the shoulder moment tau):

    maximise   sum_{i attached} log Phi((mu_i - t_i) / sigma_i)                       (10)
    subject to 0 <= t_i <= upper_i        (upper = t_max q; upper_i = 0: boom i detached) (11)
               G t + [0; tau] = w,  |tau|_2 <= shoulder                               (12)

Phase 1 (feasibility with margin) solves the LP / SOCP

    margin = max m  s.t.  G_eq t = w_eq,  m <= t_i <= upper_i - m (attached i),
                          |w_tau - G_tau t|_2 <= shoulder (1 - m / (2 T)) (booms),  m <= T,

with T = max upper (1 N if nothing is attached): the largest uniform slack, N, of the tension
bounds (the torque ball shrinks in proportion, so that its slack never vanishes at the optimum,
which would put the optimum on the cone's apex); margin < 0 means infeasible and -margin is the
smallest uniform violation. For
booms, eq. 12's torque rows are absorbed by tau, so G_eq = G[:3] (force rows) and
tau = w_tau - G_tau t; for cables G_eq = G. Phase 2 maximises eq. 10 from phase 1's strictly
interior point. Both phases are a Mehrotra predictor-corrector primal-dual method whose Newton
system is reduced, by the diagonal (phase 1: arrowhead) structure of the box barrier and a
Woodbury step for the torque cone, to one small dense SPD system of size p + 4 (p = 6 cables,
3 booms), factored by an unrolled Cholesky so that vmapped instances become fused elementwise
kernels. The torque ball is the second-order cone v = (a, tau) in Q, a = shoulder (1 - m / (2T)),
handled with Nesterov-Todd scaling (the cone's v is affine in t, so the only nonlinearity left
is the objective's, whose exact Hessian is diagonal). Everything is written for ONE instance; `solve_tensions`
vmaps it.
"""

from __future__ import annotations

import dataclasses
import enum
from typing import NamedTuple

import jax
import jax.numpy as jnp
import jax.scipy.linalg
import numpy as np

from rbmc.plan.tension.log_phi import log_ndtr, mills_and_xplus


_REFINE = 1  # iterative-refinement steps per Newton solve


class TensionStatus(enum.IntEnum):
    """Per-instance outcome of the tension planner (stored as int32 in `TensionPlan.status`)."""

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


@dataclasses.dataclass(frozen=True)
class TensionPlan:
    """Result of the tension planner; every field has the batch shape `...` of the inputs first."""

    t: jax.Array
    """Tensions, N, (..., n_booms). Optimal when `feasible`. Otherwise the phase-1 point: it
    reproduces the equality part of w (projected onto what the attached booms can produce) and
    violates the bounds by at most -margin; never use it without checking `feasible`."""
    tau: jax.Array
    """Net shoulder moment of the booms, Nm, world frame, (..., 3): tau = w_torque - G_torque t,
    |tau| <= shoulder when feasible. Zeros for cables."""
    log_p: jax.Array
    """Exact objective sum_{attached i} log Phi((mu_i - t_i)/sigma_i) at `t`, (...). It is
    log P(no attached grasp fails) under independent Gaussian strengths. Finite always."""
    feasible: jax.Array
    """bool (...): a strictly feasible tension vector exists (margin > 0)."""
    margin: jax.Array
    """Largest uniform slack of the tension bounds (phase 1, see `wrench_feasible`), N, (...):
    > 0 iff feasible. When w is outside the span of the attached booms it is min(m, -|r|_2),
    r the residual of the wrench equality (scaled by 1 / max upper)."""
    status: jax.Array
    """`TensionStatus` code, int32 (...)."""
    kkt_residual: jax.Array
    """Max-norm of the scaled (tensions / max upper) KKT residual and barrier parameter of the
    final phase, dimensionless (...)."""
    iterations: jax.Array
    """Interior-point iterations used, phase 1 + phase 2, int32 (...)."""


jax.tree_util.register_dataclass(
    TensionPlan,
    data_fields=["t", "tau", "log_p", "feasible", "margin", "status", "kkt_residual", "iterations"],
    meta_fields=[],
)


class _Tol(NamedTuple):
    mu: float  # barrier parameter (scaled complementarity per constraint)
    mu_cone: float  # same with the torque cone: NT-scaled directions lose digits below this
    res: float  # dual residual, relative to 1 + |grad phi|
    rp: float  # equality residual, scaled wrench units (N / max upper)
    span: float  # w outside the span of the attached booms
    reg: float  # Cholesky pivot floor / Schur regularisation, relative
    prox: float  # static primal regularisation of the Newton matrix (scaled units)
    accept: float  # final scaled KKT residual accepted as converged
    ball: float  # |tau| within this relative distance of the shoulder bound: ball active


def _tolerances(dtype) -> _Tol:
    if dtype == jnp.float64:
        return _Tol(mu=1e-11, mu_cone=1e-10, res=1e-10, rp=1e-12, span=1e-10, reg=1e-15, prox=1e-12, accept=1e-9, ball=1e-6)
    # float32: resolution of a 30 N tension is ~4e-6 N; ask for what float32 can certify.
    return _Tol(mu=1e-6, mu_cone=1e-6, res=2e-5, rp=1e-5, span=3e-3, reg=1e-7, prox=1e-5, accept=1e-4, ball=1e-3)


# Small products, one place to tune them: on XLA:CPU a batched dot_general is ~4x faster than
# broadcast-multiply-and-reduce for these shapes (measured, batch 2e4, (6, 12) blocks).


def _mv(A, x):
    """A @ x for a small (k, n) A."""
    return A @ x


def _mtv(A, y):
    """A.T @ y for a small (k, n) A."""
    return y @ A


def _dot(x, y):
    return jnp.dot(x, y)


def _gram(B, dinv):
    """B diag(dinv) B^T."""
    return (B * dinv[None, :]) @ B.T


# ----------------------------------------------------------------------------------------------
# Small dense linear algebra (K <= 7).


def _cholesky(M, rel_floor):
    """Cholesky factor of M + rel_floor diag(M) (+ tiny): the floor keeps a rank-deficient Schur
    complement (w outside the span, degenerate vertex) finite and regularised rather than NaN."""
    tiny = jnp.finfo(M.dtype).tiny
    Mr = M + jnp.diag(rel_floor * jnp.abs(jnp.diagonal(M)) + tiny)
    return jnp.linalg.cholesky(Mr)


def _chol_solve(L, b):
    return jax.scipy.linalg.cho_solve((L, True), b)


# ----------------------------------------------------------------------------------------------
# One instance.


class _Data(NamedTuple):
    """Scaled data of one instance (tensions / T, wrenches / T)."""

    A: jax.Array  # (p, n) equality rows of G, detached columns zeroed
    b: jax.Array  # (p,)
    Gt: jax.Array  # (3, n) torque rows (booms), detached columns zeroed
    wt: jax.Array  # (3,)
    u: jax.Array  # (n,) upper bounds, 0 when detached
    act: jax.Array  # (n,) attached mask (float 0/1)
    s: jax.Array  # () shoulder moment bound (booms)
    mu: jax.Array  # (n,) scaled means
    sig: jax.Array  # (n,) scaled stdevs
    m_cap: jax.Array  # () cap on the phase-1 margin
    kap: jax.Array  # () torque-ball slack per unit margin (booms): a = s - kap m


class _State(NamedTuple):
    t: jax.Array
    m: jax.Array
    ll: jax.Array  # duals of t - m >= 0
    lu: jax.Array  # duals of u - t - m >= 0
    lc: jax.Array  # dual of m_cap - m >= 0 (phase 1)
    z: jax.Array  # (4,) dual of the torque cone v = (a, tau) in Q (booms)
    y: jax.Array  # equality multipliers
    it: jax.Array
    done: jax.Array
    kkt: jax.Array
    best_t: jax.Array  # iterate with the smallest KKT residual so far (returned at the end)
    best_m: jax.Array
    best_kkt: jax.Array  # its convergence score (see residuals)
    best_res: jax.Array  # its KKT residual


def _objective_terms(d: _Data, t, phase1: bool):
    """Gradient and Hessian diagonal of phi(t) = -sum log Phi (phase 2) w.r.t. scaled t."""
    if phase1:
        z = jnp.zeros_like(t)
        return z, z
    x = (d.mu - t) / d.sig
    d1, xplus = mills_and_xplus(x)
    d2 = -d1 * xplus
    return d.act * d1 / d.sig, -d.act * d2 / (d.sig * d.sig)


def _slacks(d: _Data, t, m, boom: bool):
    """Box slacks (masked to 1 for detached booms), cap slack and the cone point v = (a, tau)."""
    sl = jnp.where(d.act > 0, t - m, 1.0)
    su = jnp.where(d.act > 0, d.u - t - m, 1.0)
    sc = d.m_cap - m
    v = jnp.concatenate([(d.s - d.kap * m)[None], d.wt - _mv(d.Gt, t)]) if boom else None
    return sl, su, sc, v


# Second-order cone Q = {(x0, x1): x0 >= |x1|} in R^4, Jordan-algebra helpers and the
# Nesterov-Todd scaling (Vandenberghe, "The CVXOPT linear and quadratic cone program solvers").
_J = np.array([1.0, -1.0, -1.0, -1.0])


def _jdet(x):
    return x[0] * x[0] - _dot(x[1:], x[1:])


def _jprod(x, y):
    return jnp.concatenate([_dot(x, y)[None], x[0] * y[1:] + y[0] * x[1:]])


def _arw_solve(lam, c):
    """xi with lam o xi = c."""
    det = _jdet(lam)
    xi0 = (lam[0] * c[0] - _dot(lam[1:], c[1:])) / det
    return jnp.concatenate([xi0[None], (c[1:] - lam[1:] * xi0) / lam[0]])


def _nt_scaling(v, z):
    """(W, W^-1, W^2, lambda = W z = W^-1 v) for v, z in int Q; W symmetric."""
    tiny = jnp.finfo(v.dtype).tiny
    vn = jnp.sqrt(jnp.maximum(_jdet(v), tiny))
    zn = jnp.sqrt(jnp.maximum(_jdet(z), tiny))
    vb, zb = v / vn, z / zn
    gam = jnp.sqrt(jnp.maximum((1.0 + _dot(zb, vb)) / 2.0, tiny))
    Jv = jnp.asarray(_J, v.dtype)
    wb = (vb + Jv * zb) / (2.0 * gam)
    eta = jnp.sqrt(vn / zn)
    vv = (wb + jnp.eye(4, dtype=v.dtype)[0]) / jnp.sqrt(2.0 * (wb[0] + 1.0))
    Jm = jnp.diag(jnp.asarray(_J, v.dtype))
    W = eta * (2.0 * jnp.outer(vv, vv) - Jm)
    Jvv = Jv * vv
    Winv = (2.0 * jnp.outer(Jvv, Jvv) - Jm) / eta
    W2 = eta * eta * (2.0 * jnp.outer(wb, wb) - Jm)
    return W, Winv, W2, _mv(W, z)


def _cone_step(x, dx):
    """Largest al in (0, inf] with x + al dx in Q, for x in int Q: smallest positive root of
    q(al) = det(x + al dx), written to avoid cancellation."""
    q0 = _jdet(x)
    q1 = x[0] * dx[0] - _dot(x[1:], dx[1:])
    q2 = _jdet(dx)
    disc = q1 * q1 - q0 * q2
    den = -q1 + jnp.sqrt(jnp.maximum(disc, 0.0))
    hit = ((q2 < 0) | ((q1 < 0) & (disc >= 0))) & (den > 0)
    return jnp.where(hit, q0 / jnp.where(den > 0, den, 1.0), jnp.inf)


def _ipm(d: _Data, st: _State, *, phase1: bool, boom: bool, max_iter: int, tol: _Tol):
    """Mehrotra predictor-corrector on min phi s.t. bounds, cone, A t = b (see module doc)."""
    n = d.u.shape[0]
    p = d.A.shape[0]
    dtype = d.u.dtype
    nu = 2.0 * jnp.sum(d.act) + (1.0 if phase1 else 0.0) + (1.0 if boom else 0.0)
    nu = jnp.maximum(nu, 1.0)
    one = jnp.ones((), dtype)
    e0 = jnp.eye(4, dtype=dtype)[0]
    kq = 4 if boom else 0
    # Cone rows of B = [L; A]: v = (s - kap m, wt - Gt t) = L x + const.
    if boom:
        L_t = jnp.concatenate([jnp.zeros((1, n), dtype), -d.Gt], axis=0)  # (4, n)
        L_m = jnp.concatenate([-d.kap[None], jnp.zeros((3,), dtype)])  # (4,)
    else:
        B_t0 = d.A
        B_m0 = jnp.zeros((p,), dtype)

    def residuals(st):
        sl, su, sc, v = _slacks(d, st.t, st.m, boom)
        g, hd = _objective_terms(d, st.t, phase1)
        rt = g - d.act * st.ll + d.act * st.lu - _mtv(d.A, st.y)
        rm = -one + jnp.sum(d.act * (st.ll + st.lu)) + st.lc if phase1 else None
        if boom:
            rt = rt - _mtv(L_t, st.z)
            if phase1:
                rm = rm - _dot(L_m, st.z)
        rp = _mv(d.A, st.t) - d.b
        comp = jnp.sum(d.act * (sl * st.ll + su * st.lu))
        if phase1:
            comp = comp + sc * st.lc
        if boom:
            comp = comp + _dot(v, st.z)
        mu = comp / nu
        gscale = 1.0 + jnp.max(jnp.abs(g))
        rd = jnp.max(jnp.abs(rt)) / gscale
        if phase1:
            rd = jnp.maximum(rd, jnp.abs(rm))
        rpn = jnp.max(jnp.abs(rp))  # scaled wrench units (tensions / T)
        kkt = jnp.maximum(jnp.maximum(rd, rpn), mu)
        tmu = tol.mu_cone if boom else tol.mu
        done = (mu <= tmu) & (rd <= tol.res) & (rpn <= tol.rp)
        # Score for the best-iterate guard and the final label: <= 1 means converged, with the
        # dual residual allowed up to `accept` (rank-deficient equality rows, e.g. w exactly in
        # the span of 5 cables, stall just above `res`).
        score = jnp.maximum(jnp.maximum(rd / tol.accept, rpn / tol.rp), mu / tmu)
        score = jnp.where(jnp.isnan(score), jnp.inf, score)  # a NaN state is never "best"
        kkt = jnp.where(jnp.isnan(kkt), jnp.inf, kkt)
        return dict(sl=sl, su=su, sc=sc, v=v, g=g, hd=hd, rp=rp, mu=mu, kkt=kkt, done=done,
                    score=score)

    def step(st: _State) -> _State:
        R = residuals(st)
        sl, su, sc, v = R["sl"], R["su"], R["sc"], R["v"]
        wl = d.act * st.ll / sl
        wu = d.act * st.lu / su
        # Static primal regularisation (as in Clarabel): bounds the pivots D from below so that
        # the Woodbury/Schur elimination stays accurate when tensions are free (D -> 0, phase 1);
        # the exactly computed residuals correct the slightly perturbed direction.
        D = R["hd"] + wl + wu + (tol.prox if boom else 0.0)
        D = jnp.where(d.act > 0, D, 1.0)  # detached: t_i is pinned at 0 (zero columns)
        Dinv = 1.0 / D
        if phase1:
            wc = st.lc / sc
            c = wu - wl  # t-m coupling of the box barrier (arrowhead)
            e = Dinv * c
            # d_mm - c^T D^-1 c = sum (4 wl wu + delta (wl + wu)) / (wl + wu + delta) + wc, written
            # without cancellation (phase 1 has no objective Hessian; delta = prox).
            dl = tol.prox if boom else 0.0
            ssch = jnp.sum(d.act * (4.0 * wl * wu + dl * (wl + wu))
                           / jnp.where(d.act > 0, wl + wu + dl, 1.0)) + wc
            ssch = jnp.maximum(ssch, jnp.finfo(dtype).tiny)
        # Schur complement M = B H0^-1 B^T + blockdiag(I, 0) of the reduced KKT system, with
        # B = [W^-1 L; A]: the cone enters H as (W^-1 L)^T (W^-1 L), eliminated by Woodbury in
        # these scaled rows (forming W^2 or W^-2 instead loses the cone's small eigenvalues).
        if boom:
            W, Winv, W2, lam = _nt_scaling(v, st.z)
            B_t = jnp.concatenate([jnp.sum(Winv[:, :, None] * L_t[None, :, :], axis=1), d.A], axis=0)
            B_m = jnp.concatenate([_mv(Winv, L_m), jnp.zeros((p,), dtype)])
        else:
            B_t, B_m = B_t0, B_m0
        M = _gram(B_t, Dinv)
        if phase1:
            vv = _mv(B_t, e) - B_m
            M = M + jnp.outer(vv, vv) / ssch
        if boom:
            M = M.at[:4, :4].add(jnp.eye(4, dtype=dtype))
        Lc = _cholesky(M, tol.reg)

        def h0_solve(rt, rm):
            if phase1:
                xm = (rm - _dot(e, rt)) / ssch
                return Dinv * rt - e * xm, xm
            return Dinv * rt, None

        def kkt_solve(rt, rm, rp):
            # Solves H dx - A^T dy = -r, A dx = -rp through M (H = H0 + L^T W^-2 L).
            ht, hm = h0_solve(rt, rm)
            rhs = -(_mv(B_t, ht) + (B_m * hm if phase1 else 0.0))
            rhs = rhs.at[kq:].add(rp)
            zz = _chol_solve(Lc, rhs)
            bt = _mtv(B_t, zz)
            bm = _dot(B_m, zz) if phase1 else None
            dt, dm = h0_solve(-rt - bt, (-rm - bm) if phase1 else None)
            return dt, dm, -zz[kq:]

        def kkt_apply(dt, dm, dy):
            # (H dx - A^T dy, its m-row, A dx) with the exact H.
            Dex = jnp.where(d.act > 0, R["hd"] + wl + wu, 1.0)
            ht = Dex * dt - _mtv(d.A, dy)
            hm = None
            if phase1:
                ht = ht + c * dm
                hm = _dot(c, dt) + (jnp.sum(d.act * (wl + wu)) + wc) * dm
            if boom:
                q = _mv(B_t[:4], dt) + (B_m[:4] * dm if phase1 else 0.0)
                ht = ht + _mtv(B_t[:4], q)
                if phase1:
                    hm = hm + _dot(B_m[:4], q)
            return ht, hm, _mv(d.A, dt)

        def newton(sigma_mu, corr_l, corr_u, corr_c, corr_z):
            # Orthant: lambda + dlambda = (sigma mu - corr)/s - (lambda/s) ds; cone (NT):
            # W^-1 dv + W dz = xi, lam o xi = sigma mu e - lam o lam - corr.
            pl = d.act * (sigma_mu - corr_l) / sl
            pu = d.act * (sigma_mu - corr_u) / su
            rt = R["g"] - _mtv(d.A, st.y) - pl + pu
            rm = None
            if phase1:
                pc = (sigma_mu - corr_c) / sc
                rm = -one + jnp.sum(pl + pu) + pc
            if boom:
                xi = _arw_solve(lam, sigma_mu * e0 - _jprod(lam, lam) - corr_z)
                zt = st.z + _mv(Winv, xi)
                rt = rt - _mtv(L_t, zt)
                if phase1:
                    rm = rm - _dot(L_m, zt)
            dt, dm, dy = kkt_solve(rt, rm, R["rp"])
            # Iterative refinement against the exact (unregularised) operator: the reduced
            # system loses digits as the box weights spread over 1e+-12 near the optimum, and
            # the equality residual must stay at rounding level.
            for _ in range(_REFINE):
                et, em, ep = kkt_apply(dt, dm, dy)
                ct, cm, cy = kkt_solve(rt + et, (rm + em) if phase1 else None, R["rp"] + ep)
                dt, dm, dy = dt + ct, (dm + cm) if phase1 else dm, dy + cy
            dt = d.act * dt
            if dm is None:
                dm = jnp.zeros((), dtype)
            dsl = dt - dm
            dsu = -dt - dm
            dll = d.act * ((sigma_mu - corr_l) / sl - st.ll - wl * dsl)
            dlu = d.act * ((sigma_mu - corr_u) / su - st.lu - wu * dsu)
            if phase1:
                dsc = -dm
                dlc = (sigma_mu - corr_c) / sc - st.lc - wc * dsc
            else:
                dsc = dlc = jnp.zeros((), dtype)
            if boom:
                dv = _mv(L_t, dt) + L_m * dm
                dz = _mv(Winv, xi - _mv(Winv, dv))
            else:
                dv = dz = jnp.zeros((4,), dtype)
            return dt, dm, dy, dsl, dsu, dsc, dv, dll, dlu, dlc, dz

        def max_step(dsl, dsu, dsc, dv, dll, dlu, dlc, dz):
            big = jnp.asarray(jnp.inf, dtype)

            def ratio(s, ds, mask):
                ok = (ds < 0) & mask
                return jnp.min(jnp.where(ok, -s / jnp.where(ok, ds, -1.0), big), initial=big)

            actb = d.act > 0
            ap = jnp.minimum(ratio(sl, dsl, actb), ratio(su, dsu, actb))
            ad = jnp.minimum(ratio(st.ll, dll, actb), ratio(st.lu, dlu, actb))
            if phase1:
                ap = jnp.minimum(ap, ratio(sc, dsc, True))
                ad = jnp.minimum(ad, ratio(st.lc, dlc, True))
            if boom:
                ap = jnp.minimum(ap, _cone_step(v, dv))
                ad = jnp.minimum(ad, _cone_step(st.z, dz))
            return ap, ad

        # Predictor (affine scaling).
        z0 = jnp.zeros((n,), dtype)
        zs = jnp.zeros((), dtype)
        z4 = jnp.zeros((4,), dtype)
        dt, dm, dy, dsl, dsu, dsc, dv, dll, dlu, dlc, dz = newton(zs, z0, z0, zs, z4)
        ap, ad = max_step(dsl, dsu, dsc, dv, dll, dlu, dlc, dz)
        al = jnp.minimum(1.0, jnp.minimum(ap, ad))
        comp_aff = jnp.sum(d.act * ((sl + al * dsl) * (st.ll + al * dll)
                                    + (su + al * dsu) * (st.lu + al * dlu)))
        if phase1:
            comp_aff = comp_aff + (sc + al * dsc) * (st.lc + al * dlc)
        if boom:
            comp_aff = comp_aff + _dot(v + al * dv, st.z + al * dz)
            corr_z = _jprod(_mv(Winv, dv), _mv(W, dz))
        else:
            corr_z = z4
        mu = R["mu"]
        sigma = jnp.clip((jnp.maximum(comp_aff, 0.0) / nu / mu) ** 3, 0.0, 1.0)
        # Corrector: Mehrotra's second-order term for every complementarity pair.
        dt, dm, dy, dsl, dsu, dsc, dv, dll, dlu, dlc, dz = newton(
            sigma * mu, dsl * dll, dsu * dlu, dsc * dlc, corr_z)
        ap, ad = max_step(dsl, dsu, dsc, dv, dll, dlu, dlc, dz)
        al = jnp.minimum(1.0, 0.99 * jnp.minimum(ap, ad))
        finite = jnp.isfinite(al) & jnp.all(jnp.isfinite(dt)) & jnp.all(jnp.isfinite(dy))
        finite = finite & jnp.isfinite(dm) & jnp.all(jnp.isfinite(dz))
        # Rounding can still put a slack on the boundary when the step is ~1e-16 from it: such an
        # instance is frozen where it is (its last iterate is strictly interior).
        nsl, nsu, nsc, nv = _slacks(d, st.t + al * dt, st.m + al * dm, boom)
        interior = jnp.all((nsl > 0) & (nsu > 0)) & (nsc > 0)
        if boom:
            nz = st.z + al * dz
            interior = interior & (_jdet(nv) > 0) & (nv[0] > 0) & (_jdet(nz) > 0) & (nz[0] > 0)
        finite = finite & interior
        al = jnp.where(R["done"] | ~finite, 0.0, al)
        # Guard against the late loss of accuracy of ill-conditioned Newton systems: remember the
        # best iterate (primal point; slacks are exact functions of it, so it stays feasible).
        better = R["score"] < st.best_kkt
        return _State(
            t=st.t + al * dt,
            m=st.m + al * dm,
            ll=st.ll + al * dll,
            lu=st.lu + al * dlu,
            lc=st.lc + al * dlc,
            z=st.z + al * dz,
            y=st.y + al * dy,
            it=st.it + jnp.where(R["done"], 0, 1).astype(jnp.int32),
            done=R["done"] | ~finite,
            kkt=R["kkt"],
            best_t=jnp.where(better, st.t, st.best_t),
            best_m=jnp.where(better, st.m, st.best_m),
            best_kkt=jnp.where(better, R["score"], st.best_kkt),
            best_res=jnp.where(better, R["kkt"], st.best_res),
        )

    def cond(st):
        return (st.it < max_iter) & ~st.done

    st = jax.lax.while_loop(cond, step, st)
    R = residuals(st)
    better = R["score"] < st.best_kkt
    t = jnp.where(better, st.t, st.best_t)
    m = jnp.where(better, st.m, st.best_m)
    score = jnp.where(better, R["score"], st.best_kkt)
    kkt = jnp.where(better, R["kkt"], st.best_res)
    kkt = jnp.where(jnp.isfinite(kkt), kkt, jnp.finfo(dtype).max)
    # Final label: converged if the best iterate's scaled KKT residual is below `accept` (rank-
    # deficient equality rows, e.g. w exactly in the span of 5 cables, stall just above `res`).
    done = R["done"] | (score <= 1.0)
    return st._replace(t=t, m=m, done=done, kkt=kkt)


def _init_duals(d: _Data, t, m, mu0, *, phase1: bool, boom: bool):
    sl, su, sc, v = _slacks(d, t, m, boom)
    ll = d.act * mu0 / sl
    lu = d.act * mu0 / su
    lc = mu0 / sc if phase1 else jnp.zeros_like(m)
    # Cone dual on the central path of v when v is interior: z = mu0 v^-1 = mu0 J v / det(v);
    # phase 2 may start with v on the boundary to rounding, then z = mu0 e / v0 (interior).
    if boom:
        det = _jdet(v)
        inner = det > 1e-6 * v[0] * v[0]
        z = jnp.where(inner, mu0 * jnp.asarray(_J, v.dtype) * v / jnp.where(inner, det, 1.0),
                      mu0 * jnp.eye(4, dtype=v.dtype)[0] / v[0])
    else:
        z = jnp.zeros((4,), t.dtype)
    return ll, lu, lc, z


def _solve_one(G, w, upper, mu, sigma, shoulder, *, boom: bool, max_iter: tuple[int, int],
               phase2: bool = True):
    dtype = G.dtype
    tol = _tolerances(dtype)
    n = G.shape[-1]
    act_b = upper > 0
    act = act_b.astype(dtype)
    # Scale tensions by T = max upper so that all tolerances are dimensionless.
    umax = jnp.max(jnp.where(act_b, upper, 0.0))
    T = jnp.where(umax > 0, umax, 1.0)
    Ga = G * act[None, :]
    u = act * upper / T
    if boom:
        A, b = Ga[:3], w[:3] / T
        Gt, wt = Ga[3:], w[3:] / T
        s = shoulder / T
    else:
        A, b = Ga, w / T
        Gt, wt = jnp.zeros((3, n), dtype), jnp.zeros((3,), dtype)
        s = jnp.zeros((), dtype)
    # Phase-1 margin m <= max upper (never binding while a boom is attached: m <= upper_i / 2).
    # The torque ball shrinks by kap m = (s / 2) m (scaled): its slack stays >= s / 2, so the
    # phase-1 optimum never sits on the cone's apex (where the Newton system is singular), and
    # m0 very negative is always a strictly feasible start.
    m_cap = jnp.ones((), dtype)
    s = jnp.maximum(s, jnp.sqrt(jnp.finfo(dtype).eps)) if boom else s  # shoulder 0: see docs
    d = _Data(A=A, b=b, Gt=Gt, wt=wt, u=u, act=act, s=s, mu=mu / T, sig=sigma / T, m_cap=m_cap,
              kap=s / 2)
    p = A.shape[0]

    # Starting point: the point of {A t = b} nearest the box centre (regularised normal equations,
    # two refinement steps). Its residual tells whether w is in the span of the attached booms.
    AAt = _gram(A, jnp.ones((n,), dtype))
    reg = (jnp.trace(AAt) / p + jnp.finfo(dtype).tiny) * (1e-12 if dtype == jnp.float64 else 1e-6)
    AAr = AAt + reg * jnp.eye(p, dtype=dtype)
    Lc = _cholesky(AAr, tol.reg)
    t0 = u / 2
    for _ in range(3):
        t0 = t0 + _mtv(A, _chol_solve(Lc, b - _mv(A, t0)))
    r0 = b - _mv(A, t0)
    in_span = jnp.max(jnp.abs(r0)) <= tol.span * (1.0 + jnp.max(jnp.abs(b)))
    d1 = d._replace(b=_mv(A, t0))  # consistent right-hand side for phase 1

    sl, su, sc, v = _slacks(d1, t0, jnp.zeros((), dtype), boom)
    big = jnp.asarray(jnp.finfo(dtype).max / 4, dtype)
    smin = jnp.minimum(jnp.min(jnp.where(act_b, sl, big)), jnp.min(jnp.where(act_b, su, big)))
    if boom:
        smin = jnp.minimum(smin, (s - jnp.sqrt(_dot(v[1:], v[1:]))) / d.kap)
    m0 = jnp.minimum(smin, m_cap - 1.0) - 1.0
    sl, su, sc, v = _slacks(d1, t0, m0, boom)
    inv_sum = jnp.sum(act / sl) + jnp.sum(act / su) + 1.0 / sc
    if boom:
        inv_sum = inv_sum + d.kap * v[0] / _jdet(v)
    mu0 = 1.0 / inv_sum  # makes the m-row of the dual residual vanish at the start
    ll, lu, lc, z = _init_duals(d1, t0, m0, mu0, phase1=True, boom=boom)
    zi = jnp.zeros((), jnp.int32)
    st1 = _State(t=t0, m=m0, ll=ll, lu=lu, lc=lc, z=z, y=jnp.zeros((p,), dtype), it=zi,
                 done=jnp.zeros((), bool), kkt=jnp.zeros((), dtype), best_t=t0, best_m=m0,
                 best_kkt=jnp.asarray(jnp.inf, dtype), best_res=jnp.asarray(jnp.inf, dtype))
    st1 = _ipm(d1, st1, phase1=True, boom=boom, max_iter=max_iter[0], tol=tol)
    m1 = st1.m
    feasible = in_span & (m1 > 0)
    margin = jnp.where(in_span, m1, jnp.minimum(m1, -jnp.sqrt(_dot(r0, r0)))) * T
    t1 = st1.t

    if not phase2:
        return feasible, margin

    # Phase 2 from phase 1's strictly interior point. Infeasible instances run on a dummy,
    # trivially feasible copy (box centre, torque-free) so that the batch never sees NaN; their
    # result is discarded below.
    tc = u / 2
    d2 = d._replace(
        b=jnp.where(feasible, d.b, _mv(A, tc)),
        wt=jnp.where(feasible, d.wt, _mv(Gt, tc)),
        s=jnp.where(feasible, d.s, jnp.maximum(d.s, 1.0)),
    )
    t2 = jnp.where(feasible, t1, tc)
    zero = jnp.zeros((), dtype)
    g, _ = _objective_terms(d2, t2, False)
    sl, su, _, _ = _slacks(d2, t2, zero, boom)
    smean = (jnp.sum(act * (sl + su)) / jnp.maximum(2 * jnp.sum(act), 1.0))
    mu0 = 0.1 * (1.0 + jnp.max(jnp.abs(g))) * jnp.maximum(smean, jnp.finfo(dtype).eps)
    ll, lu, lc, z = _init_duals(d2, t2, zero, mu0, phase1=False, boom=boom)
    st2 = _State(t=t2, m=zero, ll=ll, lu=lu, lc=lc, z=z, y=jnp.zeros((p,), dtype), it=zi,
                 done=jnp.zeros((), bool), kkt=zero, best_t=t2, best_m=zero,
                 best_kkt=jnp.asarray(jnp.inf, dtype), best_res=jnp.asarray(jnp.inf, dtype))
    st2 = _ipm(d2, st2, phase1=False, boom=boom, max_iter=max_iter[1], tol=tol)
    t_opt, done2, kkt2, it2 = st2.t, st2.done, st2.kkt, st2.it

    if boom:
        # Polish. The NT-scaled cone directions lose digits close to the optimum (objective
        # ~1e-7 off in float64), so fix the torque at phase 2's value -- projected onto the
        # ball's surface when the ball is active, which leaves only a second-order error (the
        # torque multiplier is normal to the ball) -- and re-solve the remaining cable-type
        # problem, whose diagonal Newton systems are accurate to rounding. Kept only if it
        # converged and is not worse.
        tau_h = d2.wt - _mv(Gt, t_opt)
        nt = jnp.sqrt(_dot(tau_h, tau_h))
        on_ball = nt > d2.s * (1.0 - tol.ball)
        tau_h = jnp.where(on_ball, tau_h * (d2.s / jnp.maximum(nt, jnp.finfo(dtype).tiny)), tau_h)
        d3 = d2._replace(A=Ga, b=jnp.concatenate([d2.b, d2.wt - tau_h]))
        ll, lu, lc, z = _init_duals(d3, t_opt, zero, mu0, phase1=False, boom=False)
        st3 = _State(t=t_opt, m=zero, ll=ll, lu=lu, lc=lc, z=z, y=jnp.zeros((6,), dtype), it=zi,
                     done=jnp.zeros((), bool), kkt=zero, best_t=t_opt, best_m=zero,
                     best_kkt=jnp.asarray(jnp.inf, dtype), best_res=jnp.asarray(jnp.inf, dtype))
        st3 = _ipm(d3, st3, phase1=False, boom=False, max_iter=max_iter[1], tol=tol)
        phi = lambda t: -jnp.sum(act * log_ndtr((d.mu - t) / d.sig))  # noqa: E731
        use3 = st3.done & (phi(st3.t) <= phi(t_opt) + 1e-12 * (1.0 + jnp.abs(phi(t_opt))))
        t_opt = jnp.where(use3, st3.t, t_opt)
        done2 = done2 | use3
        kkt2 = jnp.where(use3, st3.kkt, kkt2)
        it2 = it2 + st3.it

    t = jnp.where(feasible, t_opt, t1) * act * T
    tau_out = (w[3:] - _mv(G[3:], t)) if boom else jnp.zeros((3,), dtype)
    x = (mu - t) / sigma
    log_p = jnp.sum(act * log_ndtr(x))
    status = jnp.where(
        ~in_span, TensionStatus.OUT_OF_SPAN,
        jnp.where(feasible,
                  jnp.where(done2, TensionStatus.OPTIMAL, TensionStatus.MAX_ITERATIONS),
                  jnp.where(st1.done, TensionStatus.INFEASIBLE, TensionStatus.UNDECIDED)),
    ).astype(jnp.int32)
    kkt = jnp.where(feasible, kkt2, st1.kkt)
    iters = st1.it + jnp.where(feasible, it2, 0)
    return TensionPlan(t=t, tau=tau_out, log_p=log_p, feasible=feasible, margin=margin,
                       status=status, kkt_residual=kkt, iterations=iters.astype(jnp.int32))


# ----------------------------------------------------------------------------------------------
# Batched public entry points.


def _is_concrete(x) -> bool:
    return not isinstance(x, jax.core.Tracer)


def _prepare(G, w, upper, mu, sigma, shoulder, need_objective: bool):
    args = [G, w, upper] + ([mu, sigma] if need_objective else []) + (
        [] if shoulder is None else [shoulder])
    dtype = jnp.result_type(*[jnp.asarray(a) for a in args], 1.0)
    if not jnp.issubdtype(dtype, jnp.floating):
        dtype = jnp.result_type(float)
    G = jnp.asarray(G, dtype)
    w = jnp.asarray(w, dtype)
    if G.ndim < 2 or G.shape[-2] != 6 or G.shape[-1] < 1:
        raise ValueError(f"G: expected shape (..., 6, n_booms) with n_booms >= 1, got {G.shape}")
    if w.ndim < 1 or w.shape[-1] != 6:
        raise ValueError(f"w: expected shape (..., 6), got {w.shape}")
    n = G.shape[-1]

    def vec(name, x):
        x = jnp.asarray(x, dtype)
        if x.ndim >= 1 and x.shape[-1] not in (1, n):
            raise ValueError(f"{name}: expected shape (..., {n}) or a scalar, got {x.shape}")
        return x

    upper = vec("upper", upper)
    mu = vec("mu", mu if need_objective else 0.0)
    sigma = vec("sigma", sigma if need_objective else 1.0)
    boom = shoulder is not None
    sh = jnp.asarray(shoulder if boom else 0.0, dtype)
    checks = [("G", G, None), ("w", w, None), ("upper", upper, "nonneg"), ("mu", mu, None),
              ("sigma", sigma, "pos"), ("shoulder", sh, "nonneg")]
    for name, x, kind in checks:
        if not _is_concrete(x):
            continue
        xv = np.asarray(x)
        if not np.all(np.isfinite(xv)):
            raise ValueError(f"{name}: must be finite (no NaN or Inf)")
        if kind == "nonneg" and np.any(xv < 0):
            raise ValueError(f"{name}: must be >= 0 (0 marks a detached boom), got min {xv.min()}")
        if kind == "pos" and np.any(xv <= 0):
            raise ValueError(f"{name}: must be > 0, got min {xv.min()}")
    try:
        batch = jnp.broadcast_shapes(G.shape[:-2], w.shape[:-1], upper.shape[:-1],
                                     mu.shape[:-1], sigma.shape[:-1], sh.shape)
    except ValueError:
        raise ValueError(
            f"batch shapes do not broadcast: G {G.shape}, w {w.shape}, upper {upper.shape}, "
            f"mu {mu.shape}, sigma {sigma.shape}, shoulder {sh.shape}") from None
    B = int(np.prod(batch)) if batch else 1
    G = jnp.broadcast_to(G, batch + (6, n)).reshape(B, 6, n)
    w = jnp.broadcast_to(w, batch + (6,)).reshape(B, 6)
    upper = jnp.broadcast_to(upper, batch + (n,)).reshape(B, n)
    mu = jnp.broadcast_to(mu, batch + (n,)).reshape(B, n)
    sigma = jnp.broadcast_to(sigma, batch + (n,)).reshape(B, n)
    sh = jnp.broadcast_to(sh, batch).reshape(B)
    return G, w, upper, mu, sigma, sh, boom, batch


def solve_tensions(G, w, upper, mu, sigma, shoulder=None, *, max_iter_phase1: int = 40,
                   max_iter_phase2: int = 60) -> TensionPlan:
    """Tensions maximising P(no grasp fails) for a fixed stance: paper eq. 10-12, batched.

    Main arguments (batch axes `...` broadcast; all world frame, SI units):
        G: (..., 6, n_booms) wrench basis; column i is [d_i; r_i x d_i], d_i the unit vector
            from boom i's attachment point to its grasp site, r_i = attachment - body origin.
            (The w_i of eq. 12 is t_i G[:, i].)
        w: (..., 6) w_des of eq. 12: the wrench (force N; torque about the body origin Nm) the
            booms must apply to the body.
        upper: (..., n_booms) or scalar, t_max * q of eq. 11, N. 0 marks a detached boom (after a
            grasp failure): its tension is pinned at 0 and it drops out of eq. 10.
        mu, sigma: (..., n_booms) or scalar, mean and stdev of each grasp's pull strength along
            its actual pull direction, N (from the site's limit surface; sigma > 0). The original
            code's fallback constants are mu = t_max and sigma = t_max / 5 for every boom.
        shoulder: None for cables; for booms (...) or scalar, the bound on |tau|_2, Nm: n_attached
            times the per-boom shoulder moment (the paper's aggregate boom model), computed by
            the caller.

    Other arguments:
        max_iter_phase1, max_iter_phase2: fixed interior-point budgets (per-instance masks stop
            converged instances; the batch runs until all are done or the budget is spent).

    Returns:
        `TensionPlan` with batch shape `...` (see its field docs). Infeasible instances are
        flagged (`feasible=False`, status INFEASIBLE / OUT_OF_SPAN / UNDECIDED) and carry the
        phase-1 least-violation point, never a silently wrong optimum.

    dtype follows the inputs (float32 or float64; the library never enables x64). Pure JAX:
    jit- and vmap-compatible; call it under `jax.jit`. Concrete bad input raises ValueError
    naming the argument; traced input is not value-checked.
    """
    G, w, upper, mu, sigma, sh, boom, batch = _prepare(G, w, upper, mu, sigma, shoulder, True)

    def one(G, w, upper, mu, sigma, sh):
        return _solve_one(G, w, upper, mu, sigma, sh, boom=boom,
                          max_iter=(max_iter_phase1, max_iter_phase2))

    plan = jax.vmap(one)(G, w, upper, mu, sigma, sh)
    return jax.tree_util.tree_map(lambda x: x.reshape(batch + x.shape[1:]), plan)


def wrench_feasible(G, w, upper, shoulder=None, *, max_iter: int = 40):
    """Phase 1 only: (feasible (...) bool, margin (...) N/Nm) for cables (shoulder None) or booms.

    margin is the largest uniform slack m, N, such that some t with G t + [0; tau] = w satisfies
    m <= t_i <= upper_i - m for every attached boom and, for booms,
    |tau|_2 <= shoulder (1 - m / (2 T)), T = max upper (the ball shrinks in proportion; it is
    never slackened to its apex). margin < 0: infeasible, and -margin is the smallest uniform
    violation of the tension bounds that would make w feasible. w outside the span of the
    attached booms gives min(m, -|residual|_2) < 0. margin <= T. For booms the wrench space is
    the cable zonotope plus a torque ball (not a polytope), so this small convex solve replaces
    the closed-form zonotope test. shoulder = 0 is treated as sqrt(eps) * T (a cone needs an
    interior).
    """
    G, w, upper, _, _, sh, boom, batch = _prepare(G, w, upper, None, None, shoulder, False)
    n = G.shape[-1]
    ones = jnp.ones((n,), G.dtype)

    def one(G, w, upper, sh):
        return _solve_one(G, w, upper, ones, ones, sh, boom=boom, max_iter=(max_iter, 0),
                          phase2=False)

    feasible, margin = jax.vmap(one)(G, w, upper, sh)
    return feasible.reshape(batch), margin.reshape(batch)


def boom_wrench_feasible(G, w, upper, shoulder, *, max_iter: int = 40):
    """Geometric check for booms: `wrench_feasible` with the torque ball |tau| <= shoulder."""
    if shoulder is None:
        raise ValueError("shoulder: required for booms (use wrench_feasible for cables)")
    return wrench_feasible(G, w, upper, shoulder, max_iter=max_iter)
