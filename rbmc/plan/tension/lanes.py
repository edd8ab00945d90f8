"""The interior-point iteration of `rbmc.plan.tension.ipm`, unrolled: for the one-kernel GPU loop.

The same Mehrotra predictor-corrector step as `ipm.step` (the same formulas, in the same order
where it matters: see `ipm`'s module doc for the method), written on the unrolled form of an
instance: every vector is a Python list of its entries and every matrix a list of rows, each
entry an array of the batch shape. All arithmetic is then elementwise on the batch (no dot
products, reductions over the boom axis, stacks or slices), which is what a Pallas kernel needs:
`rbmc.plan.tension.fused` runs this step on blocks of instances held in registers, the whole
loop in one GPU kernel.

Why two forms of one step: under XLA the array form is the faster one. Measured (this project's
2-core CPU, float32, batch 4096, one thread): the unrolled form under XLA compiles 2.5-3.7x
longer (18.6 vs 7.5 s cables, 32.1 vs 8.6 s booms) and runs cables at 0.62x; on an H200 under XLA
it compiles 5x longer at the same throughput (XLA fuses it, but not into one kernel). So XLA keeps
`ipm.step`, and tests/plan/test_tension_fused.py holds the two steps to the same iterates.

The objective's erfcx is `log_phi.erfcx_poly` (Cephes' single-precision erfc polynomials), as
a kernel cannot hold jax's coefficient arrays: this form is for float32.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from rbmc.plan.tension.ipm import Y_STEP, Problem, State, Tol, running
from rbmc.plan.tension.log_phi import erfcx_poly, mills_and_xplus
from rbmc.wrench.spd import cholesky_apply, cholesky_factor


def _vec(a):
    return [a[..., i] for i in range(a.shape[-1])]


def _mat(a):
    return [[a[..., i, k] for k in range(a.shape[-1])] for i in range(a.shape[-2])]


def _stack(v, like):
    if not v:
        return jnp.zeros(jnp.shape(like) + (0,), jnp.result_type(like))
    return jnp.stack(v, axis=-1)


def _sum(v, zero):
    out = zero
    for a in v:
        out = out + a
    return out


def _dot(a, b, zero):
    return _sum([x * y for x, y in zip(a, b)], zero)


def _max(v, initial):
    out = initial
    for a in v:
        out = jnp.maximum(out, a)
    return out


def _min(v, initial):
    out = initial
    for a in v:
        out = jnp.minimum(out, a)
    return out


def _all(v):
    out = jnp.asarray(True)
    for a in v:
        out = out & a
    return out


def _matvec(M, z, zero):
    """M z for M given by rows (len(M) x len(z))."""
    return [_dot(row, z, zero) for row in M]


def _rmatvec(M, y, K: int, zero):
    """M^T y for M given by rows (len(y) x K)."""
    return [_sum([M[i][k] * y[i] for i in range(len(y))], zero) for k in range(K)]


_PROBLEM_RANKS = Problem(x0=1, N=2, u=1, act=1, mu=1, sig=1, tau0=1, E=2, free=1, s=0, kap=0, fs=0)
_STATE_RANKS = State(v=1, ll=1, lu=1, lc=0, lb=0, it=0, done=0, converged=0, kkt=0)
_SPLIT = {0: lambda a: a, 1: _vec, 2: _mat}


def unroll(x):
    """The unrolled form of a `Problem` or `State` in array form (any leading batch axes)."""
    ranks = _PROBLEM_RANKS if isinstance(x, Problem) else _STATE_RANKS
    return type(x)(*[_SPLIT[r](a) for r, a in zip(ranks, x)])


def roll_state(st: State) -> State:
    """The array form of an unrolled `State`."""
    like = st.lc
    return st._replace(v=_stack(st.v, like), ll=_stack(st.ll, like), lu=_stack(st.lu, like))


def _K(d: Problem) -> int:
    return len(d.free)


def _terms(d: Problem, v, *, phase1: bool, boom: bool, objective: bool = True):
    """Slacks, objective derivatives and the ball's value / derivatives at v (unrolled d and v)."""
    K = _K(d)
    zero = jnp.zeros_like(d.s)
    z, m = (v[:K], v[K]) if phase1 else (v, zero)
    x = [x0 + _dot(row, z, zero) for x0, row in zip(d.x0, d.N)]
    attached = [a > 0 for a in d.act]
    sl = [jnp.where(at, xi - m, 1.0) for at, xi in zip(attached, x)]
    su = [jnp.where(at, ui - xi - m, 1.0) for at, ui, xi in zip(attached, d.u, x)]
    sc = 1.0 - m
    out = dict(x=x, m=m, sl=sl, su=su, sc=sc)
    if objective:
        if phase1:
            gx = hx = [zero for _ in x]
        else:
            gx, hx = [], []
            for xi, mi, si, ai in zip(x, d.mu, d.sig, d.act):
                lam, xplus = mills_and_xplus((mi - xi) / si, erfcx=erfcx_poly)
                gx.append(d.fs * ai * lam / si)
                hx.append(d.fs * ai * lam * xplus / (si * si))
        out.update(gx=gx, hx=hx)
    if boom:
        tau = [t0 - e for t0, e in zip(d.tau0, _matvec(d.E, z, zero))]
        a = d.s - d.kap * m if phase1 else d.s
        tt = _dot(tau, tau, zero)
        h = a - tt / a
        out.update(tau=tau, a=a, h=h)
        if objective:
            Et = _rmatvec(d.E, tau, K, zero)  # E^T tau
            gz = [2.0 * e / a for e in Et]  # dh/dz
            # d2(-h)/dz2 = 2 E^T E / a, lower triangle
            Hzz = [[2.0 * _sum([d.E[r][k] * d.E[r][l] for r in range(3)], zero) / a for l in range(k + 1)]
                   for k in range(K)]
            if phase1:
                gm = -d.kap * (1.0 + tt / (a * a))
                Hzm = [-2.0 * d.kap * e / (a * a) for e in Et]
                Hmm = 2.0 * d.kap * d.kap * tt / (a * a * a)
                gh = gz + [gm]
                Hh = Hzz + [Hzm + [Hmm]]
            else:
                gh, Hh = gz, Hzz
            out.update(gh=gh, Hh=Hh)
    return out


def _grad_f(d: Problem, T, *, phase1: bool):
    zero = jnp.zeros_like(d.s)
    g = _rmatvec(d.N, T["gx"], _K(d), zero)
    return g + [-jnp.ones_like(zero)] if phase1 else g


def _dual_residual(d: Problem, st: State, T, *, phase1: bool, boom: bool):
    zero = jnp.zeros_like(d.s)
    y = [g - a * (l - u) for g, a, l, u in zip(T["gx"], d.act, st.ll, st.lu)]
    r = _rmatvec(d.N, y, _K(d), zero)
    if phase1:
        rm = -1.0 + _sum([a * (l + u) for a, l, u in zip(d.act, st.ll, st.lu)], zero) + st.lc
        r = r + [rm]
    if boom:
        r = [ri - st.lb * g for ri, g in zip(r, T["gh"])]
    return r


def _comp(d: Problem, st: State, T, *, phase1: bool, boom: bool):
    zero = jnp.zeros_like(d.s)
    c = _sum([a * (sl * l + su * u) for a, sl, l, su, u in zip(d.act, T["sl"], st.ll, T["su"], st.lu)], zero)
    if phase1:
        c = c + T["sc"] * st.lc
    if boom:
        c = c + T["h"] * st.lb
    return c


def _barrier_count(d: Problem, *, phase1: bool, boom: bool):
    nu = 2.0 * _sum(d.act, jnp.zeros_like(d.s)) + (1.0 if phase1 else 0.0) + (1.0 if boom else 0.0)
    return jnp.maximum(nu, 1.0)


def _measures(d: Problem, st: State, T, *, phase1: bool, boom: bool, tol: Tol):
    """(complementarity sum, scaled KKT measure: <= 1 means converged)."""
    zero = jnp.zeros_like(d.s)
    gap_tol = tol.gap1 if phase1 else tol.gap2
    gf = _grad_f(d, T, phase1=phase1)
    rd = _max([jnp.abs(r) for r in _dual_residual(d, st, T, phase1=phase1, boom=boom)], zero)
    # Relative to the largest term of the sum (rounding of N^T (g - l_l + l_u) with large
    # multipliers, e.g. nearly parallel active bounds of a sliver, is that large).
    scale = jnp.maximum(_max([jnp.abs(g) for g in gf], zero),
                        jnp.maximum(_max(st.ll[1:], st.ll[0]), _max(st.lu[1:], st.lu[0])))
    if boom:
        scale = jnp.maximum(scale, st.lb * _max([jnp.abs(g) for g in T["gh"]], zero))
    rd = rd / (1.0 + scale)
    comp = _comp(d, st, T, phase1=phase1, boom=boom)
    kkt = jnp.maximum(rd / tol.res, comp / gap_tol)
    kkt = jnp.where(jnp.isfinite(kkt), kkt, jnp.inf)
    return comp, kkt


def _ball_step(a, tau, da, dtau, zero):
    """Largest al in (0, inf] with (a, tau) + al (da, dtau) in the cone a >= |tau|, for a > |tau|:
    the smallest positive root of q(al) = (a + al da)^2 - |tau + al dtau|^2, without cancellation
    (tau, dtau: lists of 3 entries)."""
    q0 = a * a - _dot(tau, tau, zero)
    q1 = a * da - _dot(tau, dtau, zero)
    q2 = da * da - _dot(dtau, dtau, zero)
    disc = q1 * q1 - q0 * q2
    den = -q1 + jnp.sqrt(jnp.maximum(disc, 0.0))
    hit = ((q2 < 0) | ((q1 < 0) & (disc >= 0))) & (den > 0)
    return jnp.where(hit, q0 / jnp.where(den > 0, den, 1.0), jnp.inf)


def finish(d: Problem, st: State, *, phase1: bool, boom: bool, tol: Tol) -> State:
    """Final KKT measure and convergence flag of a stopped iterate (unrolled d and st)."""
    T = _terms(d, st.v, phase1=phase1, boom=boom)
    _, kkt = _measures(d, st, T, phase1=phase1, boom=boom, tol=tol)
    return st._replace(converged=kkt <= 1.0, kkt=kkt)


def masked_step(d: Problem, st: State, *, phase1: bool, boom: bool, tol: Tol, max_iter: int) -> State:
    """`step` where the instance is `running`, else st unchanged (unrolled d and st)."""
    go = running(st, max_iter)
    new = step(d, st, phase1=phase1, boom=boom, tol=tol)
    return jax.tree_util.tree_map(lambda a, b: jnp.where(go, a, b), new, st)


def step(d: Problem, st: State, *, phase1: bool, boom: bool, tol: Tol) -> State:
    """One predictor-corrector iteration (unrolled d and st, any batch shape; elementwise on
    the batch). A converged or frozen instance is left as it is, apart from its flags."""
    K = _K(d)
    n = len(d.u)
    zero = jnp.zeros_like(d.s)
    dtype = jnp.result_type(zero)
    nu = _barrier_count(d, phase1=phase1, boom=boom)
    attached = [a > 0 for a in d.act]

    T = _terms(d, st.v, phase1=phase1, boom=boom)
    comp, kkt = _measures(d, st, T, phase1=phase1, boom=boom, tol=tol)
    conv = kkt <= 1.0
    mu = comp / nu
    sl, su, sc = T["sl"], T["su"], T["sc"]
    wl = [a * l / s for a, l, s in zip(d.act, st.ll, sl)]
    wu = [a * l / s for a, l, s in zip(d.act, st.lu, su)]
    Dx = [h + a + b for h, a, b in zip(T["hx"], wl, wu)]
    # H = N^T diag(Dx) N + diag(1 - free) (unused slots: dz = 0), lower triangle
    H = [[_sum([d.N[i][k] * Dx[i] * d.N[i][l] for i in range(n)], zero) for l in range(k + 1)] for k in range(K)]
    for k in range(K):
        H[k][k] = H[k][k] + (1.0 - d.free[k])
    if phase1:
        wc = st.lc / sc
        hzm = _rmatvec(d.N, [b - a for a, b in zip(wl, wu)], K, zero)
        hmm = _sum([a + b for a, b in zip(wl, wu)], zero) + wc
        H = H + [hzm + [hmm]]
    if boom:
        h = T["h"]
        gh = T["gh"]
        H = [[H[k][l] + st.lb * T["Hh"][k][l] + (st.lb / h) * gh[k] * gh[l] for l in range(k + 1)]
             for k in range(len(H))]
    gf = _grad_f(d, T, phase1=phase1)

    def rhs(sigma_mu, cl, cu, cc, cb):
        pl = [a * (sigma_mu - c) / s for a, c, s in zip(d.act, cl, sl)]
        pu = [a * (sigma_mu - c) / s for a, c, s in zip(d.act, cu, su)]
        r = _rmatvec(d.N, [a - b for a, b in zip(pl, pu)], K, zero)
        if phase1:
            pc = (sigma_mu - cc) / sc
            r = r + [-_sum([a + b for a, b in zip(pl, pu)], zero) - pc]
        else:
            pc = zero
        pb = (sigma_mu - cb) / T["h"] if boom else zero
        if boom:
            r = [ri + pb * g for ri, g in zip(r, T["gh"])]
        return [-g + ri for g, ri in zip(gf, r)], pl, pu, pc, pb

    def directions(dv, pl, pu, pc, pb):
        dz, dm = (dv[:K], dv[K]) if phase1 else (dv, zero)
        dx = _matvec(d.N, dz, zero)
        dsl = [e - dm for e in dx]
        dsu = [-e - dm for e in dx]
        dll = [a * (p - l - w * s) for a, p, l, w, s in zip(d.act, pl, st.ll, wl, dsl)]
        dlu = [a * (p - l - w * s) for a, p, l, w, s in zip(d.act, pu, st.lu, wu, dsu)]
        dsc = -dm
        dlc = (pc - st.lc - (st.lc / sc) * dsc) if phase1 else zero
        if boom:
            dh = _dot(T["gh"], dv, zero)
            dlb = pb - st.lb - (st.lb / T["h"]) * dh
            dtau = [-e for e in _matvec(d.E, dz, zero)]
            da = -d.kap * dm if phase1 else zero
        else:
            dh = dlb = da = zero
            dtau = [zero] * 3
        return dict(dx=dx, dsl=dsl, dsu=dsu, dll=dll, dlu=dlu, dsc=dsc, dlc=dlc, dh=dh, dlb=dlb,
                    dtau=dtau, da=da)

    inf = jnp.full_like(zero, jnp.inf)

    def ratio(s, ds, mask):
        out = inf
        for si, di, mi in zip(s, ds, mask):
            ok = (di < 0) & mi
            out = jnp.minimum(out, jnp.where(ok, -si / jnp.where(ok, di, -1.0), jnp.inf))
        return out

    def max_step(D):
        ap = jnp.minimum(ratio(sl, D["dsl"], attached), ratio(su, D["dsu"], attached))
        ad = jnp.minimum(ratio(st.ll, D["dll"], attached), ratio(st.lu, D["dlu"], attached))
        if phase1:
            ap = jnp.minimum(ap, ratio([sc], [D["dsc"]], [True]))
            ad = jnp.minimum(ad, ratio([st.lc], [D["dlc"]], [True]))
        if boom:
            ap = jnp.minimum(ap, _ball_step(T["a"], T["tau"], D["da"], D["dtau"], zero))
            ad = jnp.minimum(ad, ratio([st.lb], [D["dlb"]], [True]))
        return jnp.minimum(ap, ad)

    zn = [zero] * n
    # Predictor (affine scaling) and corrector share one factorisation.
    L = cholesky_factor(H, tol.floor)
    r_aff, pl, pu, pc, pb = rhs(zero, zn, zn, zero, zero)
    dv_aff = cholesky_apply(L, r_aff)
    Da = directions(dv_aff, pl, pu, pc, pb)
    al = jnp.minimum(1.0, max_step(Da))
    comp_aff = _sum([a * ((s1 + al * d1) * (l1 + al * e1) + (s2 + al * d2) * (l2 + al * e2))
                     for a, s1, d1, l1, e1, s2, d2, l2, e2 in zip(d.act, sl, Da["dsl"], st.ll, Da["dll"],
                                                                   su, Da["dsu"], st.lu, Da["dlu"])], zero)
    if phase1:
        comp_aff = comp_aff + (sc + al * Da["dsc"]) * (st.lc + al * Da["dlc"])
    if boom:
        comp_aff = comp_aff + (T["h"] + al * Da["dh"]) * (st.lb + al * Da["dlb"])
    sigma = jnp.clip((jnp.maximum(comp_aff, 0.0) / jnp.maximum(comp, jnp.finfo(dtype).tiny)) ** 3, 0.0, 1.0)
    r_cor, pl, pu, pc, pb = rhs(sigma * mu, [a * b for a, b in zip(Da["dsl"], Da["dll"])],
                                [a * b for a, b in zip(Da["dsu"], Da["dlu"])],
                                Da["dsc"] * Da["dlc"], Da["dh"] * Da["dlb"])
    dv = cholesky_apply(L, r_cor)
    D = directions(dv, pl, pu, pc, pb)
    al = jnp.minimum(1.0, 0.99 * max_step(D))
    if not phase1:
        # Damping of the nonlinear phase 2: Newton's quadratic model of log Phi is poor over
        # long steps (they cycle, measured), so cap the change of every argument
        # (mu_i - x_i) / sigma_i. (An Armijo backtrack on the primal barrier merit was
        # measured too: the primal-dual direction is often not a descent direction for it
        # far from the central path, and it jammed more instances than it saved.)
        dy = _max([jnp.abs(a * e / s) for a, e, s in zip(d.act, D["dx"], d.sig)], zero)
        al = jnp.minimum(al, Y_STEP / jnp.maximum(dy, jnp.finfo(dtype).tiny))
    v_new = [a + al * b for a, b in zip(st.v, dv)]
    # Rounding can put a slack on the boundary when a step is ~eps from it: such an
    # instance is frozen at its last (strictly interior) iterate.
    Tn = _terms(d, v_new, phase1=phase1, boom=boom, objective=False)
    interior = _all([s > 0 for s in Tn["sl"]]) & _all([s > 0 for s in Tn["su"]])
    if phase1:
        interior = interior & (Tn["sc"] > 0)
    if boom:
        interior = interior & (Tn["h"] > 0)
    finite = jnp.isfinite(al) & _all([jnp.isfinite(e) for e in dv]) & interior
    move = ~conv & finite

    def upd(x, dx):
        return jnp.where(move, x + al * dx, x)  # (0 * NaN is NaN)

    return State(
        v=[upd(a, b) for a, b in zip(st.v, dv)], ll=[upd(a, b) for a, b in zip(st.ll, D["dll"])],
        lu=[upd(a, b) for a, b in zip(st.lu, D["dlu"])], lc=upd(st.lc, D["dlc"]), lb=upd(st.lb, D["dlb"]),
        it=st.it + jnp.where(conv, 0, 1).astype(jnp.int32), done=~move, converged=conv, kkt=kkt)
