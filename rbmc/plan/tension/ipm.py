"""Reduced-space primal-dual interior point for ONE tension-planning instance (vmapped by the caller).

Problem (scaled: tensions and wrenches divided by T = max upper, so every tolerance is relative):

    minimise   f(x) = -sum_{attached i} log Phi((mu_i - x_i) / sigma_i)
    subject to A x = b                      (cables: A = G, 6 rows; booms: A = G[:3], 3 rows)
               0 <= x_i <= u_i              (attached i; detached booms have upper 0)
               |c - C x|_2 <= s             (booms only: the net shoulder moment, C = G[3:])

The equality is eliminated once per instance: a column-pivoted Householder QR of A^T gives the
min-norm solution x0 and an orthonormal basis N (n, K), K = n - p, of the rest of the null space,
so x = x0 + N z with z in R^K (K = 2 for 8 cables, 5 for 8 booms). Detached booms have zero
columns, so e_i lies in the null space; their coordinate gets the decoupled term x_i^2 / 2, whose
optimum is x_i = 0 and whose Hessian keeps the reduced Newton matrix positive definite. Every
Newton system is then K x K (K + 1 in phase 1) and dense SPD; it is factored by an unrolled
Cholesky, so that vmapped instances become fused elementwise kernels (no LAPACK calls, no host
round-trips) and the equality holds to rounding at every iterate.

The torque ball is the concave constraint h = a - |tau|^2 / a >= 0 (a = s, or s - kap m in
phase 1), tau = tau0 - E z: -log h is the standard second-order-cone barrier up to log a, so
the method treats it like any smooth inequality (exact gradient and Hessian, exact step-to-
boundary root), with no Nesterov-Todd scaling, whose directions lose digits at the optimum.

Phase 1 maximises a uniform margin m of the bounds (m <= x_i <= u_i - m, |tau| <= s - kap m,
m <= 1) from a strictly feasible start; phase 2 minimises f from phase 1's strictly interior
point. Both are Mehrotra predictor-corrector iterations on the perturbed KKT conditions; for a
convex problem the final complementarity sum bounds the objective's suboptimality.
"""

from __future__ import annotations

import contextlib
from typing import NamedTuple

import jax
import jax.numpy as jnp

from rbmc.plan.tension.log_phi import mills_and_xplus
from rbmc.wrench.spd import cholesky_solve


Y_STEP = 1.0  # largest change of any (mu_i - x_i) / sigma_i in one phase-2 step


# ----------------------------------------------------------------------------------------------
# Products of the tiny per-instance vectors and matrices. Under vmap a `dot` of an 8 x 2 matrix
# becomes a batched GEMM of tiny matrices: on the CPU that is a library call per instance, so
# there they are traced as elementwise products summed over the small axis, which fuse with
# their neighbours into the iteration's loops (measured, 2-core CPU, float32, one thread, chunk
# 64: 5.75e4 -> 8.9e4 cable and 1.7e4 -> 2.9e4 boom solves/s). On a GPU XLA already handles the
# dots well and the multiply-and-sum ran 0.88-0.98x (one H100, batches 1e5 and 1e6, same call),
# so accelerators keep `dot`. Nor does the summed form pay in a loop over many lanes on the CPU:
# the physics rollouts' planner (one instance, vmapped over 1000 trials) ran at 4.7e4 body-steps/s
# with it against 9.5e4 with `dot` (results/bench/sim-cfd6c60.json against sim.json, 2 idle cores,
# one sitting). So it is
# traced only inside `narrow_lanes()`, which the solver enters for its loops of at most 64 lanes
# (refilled lanes, blocks of CPU_CHUNK), and only on the CPU. Chosen when traced.

_NARROW = [False]


@contextlib.contextmanager
def narrow_lanes():
    """Trace the products below as multiply-and-sum (on the CPU) while inside."""
    before = _NARROW[0]
    _NARROW[0] = True
    try:
        yield
    finally:
        _NARROW[0] = before


def _summed() -> bool:
    return _NARROW[0] and jax.default_backend() == "cpu"


def mv(M, z):
    """M z for M (p, q), z (q,)."""
    return jnp.sum(M * z[None, :], axis=1) if _summed() else M @ z


def tmv(M, y):
    """M^T y for M (p, q), y (p,)."""
    return jnp.sum(M * y[:, None], axis=0) if _summed() else M.T @ y


def vdot(a, b):
    """a . b for vectors a, b (k,)."""
    return jnp.sum(a * b) if _summed() else jnp.dot(a, b)


def gram(M, w=None):
    """M^T diag(w) M for M (p, q), w (p,) (None: M^T M): (q, q)."""
    if _summed():
        Mw = M if w is None else w[:, None] * M
        if M.dtype != jnp.float64:
            return jnp.sum(M[:, :, None] * Mw[:, None, :], axis=0)
        # float64: a sum of outer products row by row, not a reduce over the row axis. XLA's CPU
        # backend hands that reduce of (lanes, p, q, q) products to YNNPACK, whose calls are the
        # slowest kernels of a boom iteration in both dtypes (10-24 us per launch, against 1-2 us
        # for the average kernel: results/bench/tension-profile-cpu-before.json). Summed by rows,
        # float64 booms ran 1.1-1.2x against 09c48c3 (batches 1e4-1e6, two threads, one run:
        # results/bench/tension.json, where the unchanged float32 programs measured 0.68-1.1x, the
        # machine's spread). float32 booms summed by rows ran 0.87-0.93x (interleaved runs, batch
        # 1e5, ad hoc), so float32 keeps the reduce.
        out = M[0][:, None] * Mw[0][None, :]
        for i in range(1, M.shape[0]):
            out = out + M[i][:, None] * Mw[i][None, :]
        return out
    return M.T @ M if w is None else (M.T * w[None, :]) @ M


class Tol(NamedTuple):
    gap1: float  # phase-1 complementarity sum (scaled margin units) at convergence
    gap2: float  # phase-2 complementarity sum (log-probability units): bounds suboptimality
    res: float  # dual residual, relative to 1 + |grad f|
    span: float  # |A x0 - b| above this (relative): w outside the span of the attached booms
    rank: float  # |R_jj| below this (relative): rank-deficient equality rows
    floor: float  # Cholesky pivot floor, relative to the largest diagonal entry
    cert: float  # NEAR_OPTIMAL: certified bound (`gap_bound`) on the log-probability gap
    eq: float  # NEAR_OPTIMAL: max |A x - b| / (1 + max |b|) (scaled), the equality to rounding


def tolerances(dtype) -> Tol:
    if dtype == jnp.float64:
        return Tol(gap1=1e-11, gap2=1e-10, res=2e-9, span=1e-12, rank=1e-10, floor=1e-15,
                   cert=1e-8, eq=1e-12)
    # float32: resolution of a 30 N tension is ~4e-6 N; ask for what float32 can certify. The
    # NEAR_OPTIMAL bound 1e-3 is what float32 OPTIMAL plans themselves certify by `gap_bound`
    # (measured on the benchmark's instances: up to 4e-4; their true gap to float64 <= 7e-5).
    return Tol(gap1=5e-5, gap2=5e-5, res=2e-4, span=3e-3, rank=1e-5, floor=1e-7, cert=1e-3, eq=1e-5)


# ----------------------------------------------------------------------------------------------
# The equality elimination (the Newton systems are solved by ``rbmc.wrench.spd.cholesky_solve``).


class NullSpace(NamedTuple):
    x0: jax.Array  # (n,) min-norm solution of A x = b, x_i = 0 for detached i (least squares if
    # w is outside the span)
    N: jax.Array  # (n, K) orthonormal columns spanning {x: A x = 0, x_detached = 0}; inactive
    # slots (when that space has fewer than K dimensions) are zero columns
    free: jax.Array  # (K,) 1.0 for the active slots of N, 0.0 for the zero columns
    residual: jax.Array  # () max |A x0 - b|
    complete: jax.Array  # () bool: N spans the whole solution space (False only for degenerate
    # geometry: rank(A restricted to the attached columns) + n_detached < p)


def null_space(A, b, act, rank_tol):
    """Solution space of A x = b, x_detached = 0, by a column-pivoted Householder QR.

    A: (p, n) equality rows, n >= p; b: (p,); act: (n,) 1.0 attached, 0.0 detached. The pinning
    rows e_i (detached i) are appended to A, so that fewer than p attached booms, w in their
    span, is solved exactly too. Pivoting takes the largest remaining column first, so rank-
    deficient steps (norm <= rank_tol) come last and their Q columns span the null space; the
    last K = n - p columns of Q hold it whenever it has at most K dimensions (always, unless
    the attached geometry itself is degenerate: `complete` False).
    """
    p, n = A.shape
    dtype = A.dtype
    M = jnp.concatenate([A.T, jnp.diag(1.0 - act)], axis=1)  # (n, p + n) = A_ext^T
    rhs = jnp.concatenate([b, jnp.zeros((n,), dtype)])
    c = p + n
    Q = jnp.eye(n, dtype=dtype)
    rows = jnp.arange(n)
    cols = jnp.arange(c)
    used = jnp.zeros((c,), bool)
    tiny = jnp.finfo(dtype).tiny
    scale = jnp.max(jnp.sum(M * M, axis=0))
    piv, ok = [], []
    for j in range(n):
        norms = jnp.sum(jnp.where((rows >= j)[:, None], M * M, 0.0), axis=0)
        k = jnp.argmax(jnp.where(used, -1.0, norms))
        e = (cols == k).astype(dtype)
        used = used | (cols == k)
        good = norms[k] > rank_tol * rank_tol * scale + tiny
        x = jnp.where(rows >= j, M @ e, 0.0)
        nx = jnp.sqrt(jnp.sum(x * x))
        alpha = -jnp.where(x[j] >= 0, 1.0, -1.0) * nx
        v = x - alpha * (rows == j).astype(dtype)
        nv = jnp.sqrt(jnp.sum(v * v))
        v = jnp.where(good & (nv > tiny), v / jnp.where(nv > tiny, nv, 1.0), 0.0)
        M = M - 2.0 * jnp.outer(v, v @ M)
        Q = Q - 2.0 * jnp.outer(Q @ v, v)
        piv.append(e)
        ok.append(good)
    # R[:r, :r]^T y = rhs[pivots] by forward substitution (R[i, k] = M[i, pivot_k]); deficient
    # pivots get y_k = 0. One step of iterative refinement keeps A x0 = b to rounding for
    # ill-conditioned attached geometry.
    R = [M @ e for e in piv]

    def solve(r):
        y = []
        for k in range(n):
            acc = jnp.dot(r, piv[k]) - sum((R[k][i] * y[i] for i in range(k)), jnp.zeros((), dtype))
            y.append(jnp.where(ok[k], acc / jnp.where(ok[k], R[k][k], 1.0), 0.0))
        return Q @ jnp.stack(y)

    x0 = solve(rhs)
    x0 = x0 + solve(rhs - jnp.concatenate([A @ x0, (1.0 - act) * x0]))
    okv = jnp.stack(ok)
    free = (~okv[p:]).astype(dtype)
    residual = jnp.max(jnp.abs(A @ x0 - b))
    return NullSpace(x0=x0 * act, N=Q[:, p:] * free[None, :], free=free, residual=residual,
                     complete=jnp.all(okv[:p]))


def ball_step(a, tau, da, dtau):
    """Largest al in (0, inf] with (a, tau) + al (da, dtau) in the cone a >= |tau|, for a > |tau|:
    the smallest positive root of q(al) = (a + al da)^2 - |tau + al dtau|^2, without cancellation."""
    q0 = a * a - vdot(tau, tau)
    q1 = a * da - vdot(tau, dtau)
    q2 = da * da - vdot(dtau, dtau)
    disc = q1 * q1 - q0 * q2
    den = -q1 + jnp.sqrt(jnp.maximum(disc, 0.0))
    hit = ((q2 < 0) | ((q1 < 0) & (disc >= 0))) & (den > 0)
    return jnp.where(hit, q0 / jnp.where(den > 0, den, 1.0), jnp.inf)


# ----------------------------------------------------------------------------------------------
# The interior point.


class Problem(NamedTuple):
    """One scaled instance in reduced coordinates (see module doc)."""

    x0: jax.Array  # (n,)
    N: jax.Array  # (n, K)
    u: jax.Array  # (n,) upper bounds (0 detached)
    act: jax.Array  # (n,) 1.0 attached, 0.0 detached
    mu: jax.Array  # (n,) scaled mean strengths
    sig: jax.Array  # (n,) scaled stdevs
    tau0: jax.Array  # (3,) torque at z = 0 (booms)
    E: jax.Array  # (3, K): tau = tau0 - E z
    free: jax.Array  # (K,) 1.0 active null-space slots, 0.0 unused (zero columns of N)
    s: jax.Array  # () ball radius (booms)
    kap: jax.Array  # () phase-1 shrink of the ball per unit margin
    fs: jax.Array  # () phase-2 objective weight (1 / its gradient scale when that is < 1)


class State(NamedTuple):
    v: jax.Array  # (K,) phase 2, (K + 1,) phase 1: [z, m]
    ll: jax.Array  # (n,) duals of x - m >= 0
    lu: jax.Array  # (n,) duals of u - x - m >= 0
    lc: jax.Array  # () dual of 1 - m >= 0 (phase 1)
    lb: jax.Array  # () dual of the ball h >= 0 (booms)
    it: jax.Array  # () int32 iterations
    done: jax.Array  # () bool converged (or frozen)
    converged: jax.Array  # () bool
    kkt: jax.Array  # () final scaled KKT measure


def _split(v, K, phase1):
    return (v[:K], v[K]) if phase1 else (v, jnp.zeros((), v.dtype))


def terms(d: Problem, v, *, phase1: bool, boom: bool):
    """Slacks, objective derivatives and the ball's value / derivatives at v."""
    K = d.N.shape[1]
    z, m = _split(v, K, phase1)
    x = d.x0 + mv(d.N, z)
    attached = d.act > 0
    sl = jnp.where(attached, x - m, 1.0)
    su = jnp.where(attached, d.u - x - m, 1.0)
    sc = 1.0 - m
    if phase1:
        gx = hx = jnp.zeros_like(x)
    else:
        y = (d.mu - x) / d.sig
        lam, xplus = mills_and_xplus(y)
        gx = d.fs * d.act * lam / d.sig
        hx = d.fs * d.act * lam * xplus / (d.sig * d.sig)
    out = dict(x=x, m=m, sl=sl, su=su, sc=sc, gx=gx, hx=hx)
    if boom:
        tau = d.tau0 - mv(d.E, z)
        a = d.s - d.kap * m if phase1 else d.s
        tt = vdot(tau, tau)
        h = a - tt / a
        Et = tmv(d.E, tau)
        gz = 2.0 * Et / a  # dh/dz
        Hzz = 2.0 * gram(d.E) / a  # d2(-h)/dz2
        if phase1:
            gm = -d.kap * (1.0 + tt / (a * a))
            Hzm = -2.0 * d.kap * Et / (a * a)
            Hmm = 2.0 * d.kap * d.kap * tt / (a * a * a)
            gh = jnp.concatenate([gz, gm[None]])
            Hh = jnp.block([[Hzz, Hzm[:, None]], [Hzm[None, :], Hmm[None, None]]])
        else:
            gh, Hh = gz, Hzz
        out.update(tau=tau, a=a, h=h, gh=gh, Hh=Hh)
    return out


def _grad_f(d: Problem, T, *, phase1: bool):
    g = tmv(d.N, T["gx"])
    return jnp.concatenate([g, -jnp.ones((1,), g.dtype)]) if phase1 else g


def _dual_residual(d: Problem, st: State, T, *, phase1: bool, boom: bool):
    r = tmv(d.N, T["gx"] - d.act * (st.ll - st.lu))
    if phase1:
        rm = -1.0 + jnp.sum(d.act * (st.ll + st.lu)) + st.lc
        r = jnp.concatenate([r, rm[None]])
    if boom:
        r = r - st.lb * T["gh"]
    return r


def _comp(d: Problem, st: State, T, *, phase1: bool, boom: bool):
    c = jnp.sum(d.act * (T["sl"] * st.ll + T["su"] * st.lu))
    if phase1:
        c = c + T["sc"] * st.lc
    if boom:
        c = c + T["h"] * st.lb
    return c


def barrier_count(d: Problem, *, phase1: bool, boom: bool):
    nu = 2.0 * jnp.sum(d.act) + (1.0 if phase1 else 0.0) + (1.0 if boom else 0.0)
    return jnp.maximum(nu, 1.0)


def _measures(d: Problem, st: State, T, *, phase1: bool, boom: bool, tol: Tol):
    """(complementarity sum, scaled KKT measure: <= 1 means converged)."""
    gap_tol = tol.gap1 if phase1 else tol.gap2
    gf = _grad_f(d, T, phase1=phase1)
    rd = jnp.max(jnp.abs(_dual_residual(d, st, T, phase1=phase1, boom=boom)), initial=0.0)
    # Relative to the largest term of the sum (rounding of N^T (g - l_l + l_u) with large
    # multipliers, e.g. nearly parallel active bounds of a sliver, is that large).
    scale = jnp.maximum(jnp.max(jnp.abs(gf), initial=0.0),
                        jnp.maximum(jnp.max(st.ll), jnp.max(st.lu)))
    if boom:
        scale = jnp.maximum(scale, st.lb * jnp.max(jnp.abs(T["gh"]), initial=0.0))
    rd = rd / (1.0 + scale)
    comp = _comp(d, st, T, phase1=phase1, boom=boom)
    kkt = jnp.maximum(rd / tol.res, comp / gap_tol)
    kkt = jnp.where(jnp.isfinite(kkt), kkt, jnp.inf)
    return comp, kkt


def running(st: State, max_iter: int):
    """() bool: the instance still iterates (the loop condition of `interior_point`)."""
    return (st.it < max_iter) & ~st.done


def finish(d: Problem, st: State, *, phase1: bool, boom: bool, tol: Tol) -> State:
    """Final KKT measure and convergence flag of a stopped iterate."""
    T = terms(d, st.v, phase1=phase1, boom=boom)
    _, kkt = _measures(d, st, T, phase1=phase1, boom=boom, tol=tol)
    return st._replace(converged=kkt <= 1.0, kkt=kkt)


def masked_step(d: Problem, st: State, *, phase1: bool, boom: bool, tol: Tol, max_iter: int) -> State:
    """`step` where the instance is `running`, else st unchanged."""
    new = step(d, st, phase1=phase1, boom=boom, tol=tol)
    go = running(st, max_iter)
    return jax.tree_util.tree_map(lambda a, b: jnp.where(go, a, b), new, st)


def interior_point(d: Problem, st: State, *, phase1: bool, boom: bool, max_iter: int, tol: Tol) -> State:
    """Mehrotra predictor-corrector from the strictly feasible `st` (see module doc): `step`
    until converged, frozen or `max_iter` iterations, then `finish`."""
    st = jax.lax.while_loop(lambda s: running(s, max_iter), lambda s: step(d, s, phase1=phase1, boom=boom, tol=tol), st)
    return finish(d, st, phase1=phase1, boom=boom, tol=tol)


def step(d: Problem, st: State, *, phase1: bool, boom: bool, tol: Tol) -> State:
    """One predictor-corrector iteration of ONE instance (a converged or frozen one is left as it is,
    apart from its flags)."""
    K = d.N.shape[1]
    dtype = d.u.dtype
    nu = barrier_count(d, phase1=phase1, boom=boom)
    attached = d.act > 0

    def measures(st, T):
        return _measures(d, st, T, phase1=phase1, boom=boom, tol=tol)

    def _step(st: State) -> State:
        T = terms(d, st.v, phase1=phase1, boom=boom)
        comp, kkt = measures(st, T)
        conv = kkt <= 1.0
        mu = comp / nu
        sl, su, sc = T["sl"], T["su"], T["sc"]
        wl = d.act * st.ll / sl
        wu = d.act * st.lu / su
        Dx = T["hx"] + wl + wu
        H = gram(d.N, Dx) + jnp.diag(1.0 - d.free)  # unused slots: dz = 0
        if phase1:
            wc = st.lc / sc
            hzm = tmv(d.N, wu - wl)
            hmm = jnp.sum(wl + wu) + wc
            H = jnp.block([[H, hzm[:, None]], [hzm[None, :], hmm[None, None]]])
        if boom:
            h = T["h"]
            H = H + st.lb * T["Hh"] + (st.lb / h) * jnp.outer(T["gh"], T["gh"])
        gf = _grad_f(d, T, phase1=phase1)

        def rhs(sigma_mu, cl, cu, cc, cb):
            pl = d.act * (sigma_mu - cl) / sl
            pu = d.act * (sigma_mu - cu) / su
            r = tmv(d.N, pl - pu)
            if phase1:
                pc = (sigma_mu - cc) / sc
                r = jnp.concatenate([r, (-jnp.sum(pl + pu) - pc)[None]])
            else:
                pc = jnp.zeros((), dtype)
            pb = (sigma_mu - cb) / T["h"] if boom else jnp.zeros((), dtype)
            if boom:
                r = r + pb * T["gh"]
            return -gf + r, pl, pu, pc, pb

        def directions(dv, pl, pu, pc, pb):
            dz, dm = _split(dv, K, phase1)
            dx = mv(d.N, dz)
            dsl = dx - dm
            dsu = -dx - dm
            dll = d.act * (pl - st.ll - wl * dsl)
            dlu = d.act * (pu - st.lu - wu * dsu)
            dsc = -dm
            dlc = (pc - st.lc - (st.lc / sc) * dsc) if phase1 else jnp.zeros((), dtype)
            if boom:
                dh = vdot(T["gh"], dv)
                dlb = pb - st.lb - (st.lb / T["h"]) * dh
                dtau = -mv(d.E, dz)
                da = -d.kap * dm if phase1 else jnp.zeros((), dtype)
            else:
                dh = dlb = da = jnp.zeros((), dtype)
                dtau = jnp.zeros((3,), dtype)
            return dict(dsl=dsl, dsu=dsu, dll=dll, dlu=dlu, dsc=dsc, dlc=dlc, dh=dh, dlb=dlb,
                        dtau=dtau, da=da)

        def ratio(s, ds, mask):
            ok = (ds < 0) & mask
            return jnp.min(jnp.where(ok, -s / jnp.where(ok, ds, -1.0), jnp.inf), initial=jnp.inf)

        def max_step(D):
            ap = jnp.minimum(ratio(sl, D["dsl"], attached), ratio(su, D["dsu"], attached))
            ad = jnp.minimum(ratio(st.ll, D["dll"], attached), ratio(st.lu, D["dlu"], attached))
            if phase1:
                ap = jnp.minimum(ap, ratio(sc, D["dsc"], True))
                ad = jnp.minimum(ad, ratio(st.lc, D["dlc"], True))
            if boom:
                ap = jnp.minimum(ap, ball_step(T["a"], T["tau"], D["da"], D["dtau"]))
                ad = jnp.minimum(ad, ratio(st.lb, D["dlb"], True))
            return jnp.minimum(ap, ad)

        zero = jnp.zeros((), dtype)
        zn = jnp.zeros_like(sl)
        # Predictor (affine scaling) and corrector share one factorisation (two right-hand sides
        # solved together).
        r_aff, pl, pu, pc, pb = rhs(zero, zn, zn, zero, zero)
        dv_aff = cholesky_solve(H, r_aff[:, None], tol.floor)[:, 0]
        Da = directions(dv_aff, pl, pu, pc, pb)
        al = jnp.minimum(1.0, max_step(Da))
        comp_aff = jnp.sum(d.act * ((sl + al * Da["dsl"]) * (st.ll + al * Da["dll"])
                                    + (su + al * Da["dsu"]) * (st.lu + al * Da["dlu"])))
        if phase1:
            comp_aff = comp_aff + (sc + al * Da["dsc"]) * (st.lc + al * Da["dlc"])
        if boom:
            comp_aff = comp_aff + (T["h"] + al * Da["dh"]) * (st.lb + al * Da["dlb"])
        sigma = jnp.clip((jnp.maximum(comp_aff, 0.0) / jnp.maximum(comp, jnp.finfo(dtype).tiny)) ** 3, 0.0, 1.0)
        r_cor, pl, pu, pc, pb = rhs(sigma * mu, Da["dsl"] * Da["dll"], Da["dsu"] * Da["dlu"],
                                    Da["dsc"] * Da["dlc"], Da["dh"] * Da["dlb"])
        dv = cholesky_solve(H, r_cor[:, None], tol.floor)[:, 0]
        D = directions(dv, pl, pu, pc, pb)
        al = jnp.minimum(1.0, 0.99 * max_step(D))
        if not phase1:
            # Damping of the nonlinear phase 2: Newton's quadratic model of log Phi is poor over
            # long steps (they cycle, measured), so cap the change of every argument
            # (mu_i - x_i) / sigma_i. (An Armijo backtrack on the primal barrier merit was
            # measured too: the primal-dual direction is often not a descent direction for it
            # far from the central path, and it jammed more instances than it saved.)
            dz, _ = _split(dv, K, phase1)
            dx = mv(d.N, dz)
            dy = jnp.max(jnp.abs(d.act * dx / d.sig))
            al = jnp.minimum(al, Y_STEP / jnp.maximum(dy, jnp.finfo(dtype).tiny))
        v_new = st.v + al * dv
        # Rounding can put a slack on the boundary when a step is ~eps from it: such an
        # instance is frozen at its last (strictly interior) iterate.
        Tn = terms(d, v_new, phase1=phase1, boom=boom)
        interior = jnp.all(Tn["sl"] > 0) & jnp.all(Tn["su"] > 0)
        if phase1:
            interior = interior & (Tn["sc"] > 0)
        if boom:
            interior = interior & (Tn["h"] > 0)
        finite = jnp.isfinite(al) & jnp.all(jnp.isfinite(dv)) & interior
        move = ~conv & finite
        upd = lambda x, dx: jnp.where(move, x + al * dx, x)  # noqa: E731 (0 * NaN is NaN)
        return State(
            v=upd(st.v, dv), ll=upd(st.ll, D["dll"]), lu=upd(st.lu, D["dlu"]),
            lc=upd(st.lc, D["dlc"]), lb=upd(st.lb, D["dlb"]),
            it=st.it + jnp.where(conv, 0, 1).astype(jnp.int32),
            done=~move, converged=conv, kkt=kkt)

    return _step(st)


def gap_bound(d: Problem, st: State, *, boom: bool):
    """Certified bound on the phase-2 suboptimality f(x) - f* of the iterate st (f scaled by d.fs).

    Weak duality with repaired multipliers: the dual residual r = N^T (grad f - ll + lu) -
    lb grad h (reduced coordinates) is absorbed by Delta = N r (N^T N = I on the active slots),
    ll' - lu' = ll - lu + Delta, each Delta_i taken first off the multiplier it lowers (never
    below 0), the rest added to the other one. Then (x, ll', lu', lb) is dual feasible with zero
    dual residual, so for every feasible x*, by convexity of f and concavity of h,
        f(x) - f* <= ll'^T sl + lu'^T su + lb h.
    Rounding of r (n eps times the largest term of its sum) is covered by adding that much
    times |u|_2 (|z* - z|_2 = |x* - x|_2 <= |u|_2). Returns (bound (), interior () bool:
    strictly feasible iterate, nonnegative multipliers); the bound is +inf where not interior.
    """
    dtype = d.u.dtype
    eps = jnp.finfo(dtype).eps
    T = terms(d, st.v, phase1=False, boom=boom)
    sl, su = T["sl"], T["su"]
    r = _dual_residual(d, st, T, phase1=False, boom=boom)
    delta = d.act * mv(d.N, r)
    pos = jnp.maximum(delta, 0.0)  # raise ll - lu: lower lu first, then raise ll
    neg = jnp.maximum(-delta, 0.0)  # lower ll - lu: lower ll first, then raise lu
    lu_cut = jnp.minimum(st.lu, pos)
    ll_cut = jnp.minimum(st.ll, neg)
    ll2 = st.ll - ll_cut + (pos - lu_cut)
    lu2 = st.lu - lu_cut + (neg - ll_cut)
    comp = jnp.sum(d.act * (sl * ll2 + su * lu2)) + (T["h"] * st.lb if boom else 0.0)
    scale = jnp.maximum(jnp.max(jnp.abs(T["gx"])), jnp.maximum(jnp.max(st.ll), jnp.max(st.lu)))
    if boom:
        scale = jnp.maximum(scale, st.lb * jnp.max(jnp.abs(T["gh"]), initial=0.0))
    n = d.u.shape[0]
    diam = jnp.sqrt(jnp.sum(d.act * d.u * d.u))
    bound = comp + 4.0 * n * eps * scale * diam
    attached = d.act > 0
    interior = (jnp.all(jnp.where(attached, sl, 1.0) > 0) & jnp.all(jnp.where(attached, su, 1.0) > 0)
                & jnp.all(st.ll >= 0) & jnp.all(st.lu >= 0))
    if boom:
        interior = interior & (T["h"] > 0) & (st.lb >= 0)
    ok = interior & jnp.isfinite(bound)
    return jnp.where(ok, bound, jnp.inf), ok


def initial_duals(d: Problem, v, mu0, *, phase1: bool, boom: bool):
    """Duals on the central path of v for barrier parameter mu0: lambda_j = mu0 / c_j."""
    T = terms(d, v, phase1=phase1, boom=boom)
    ll = d.act * mu0 / T["sl"]
    lu = d.act * mu0 / T["su"]
    lc = mu0 / T["sc"] if phase1 else jnp.zeros((), v.dtype)
    lb = mu0 / T["h"] if boom else jnp.zeros((), v.dtype)
    return ll, lu, lc, lb
