"""Tension planner (rbmc.plan.tension) against independent references.

References: mpmath for log Phi and its derivatives; HiGHS (LP) / Clarabel (SOCP) for the
feasibility margin; SLSQP on the exact objective for eq. 10-12 (`solve_tensions_reference`).
The JAX side always runs as one jitted, batched call (12 boom columns, shorter stances padded
with detached booms, which also exercises the upper = 0 path).
"""

import json
import os

import jax
import jax.numpy as jnp
import mpmath
import numpy as np
import pytest

jax.config.update("jax_enable_x64", True)

from rbmc.plan.tension import (  # noqa: E402
    TensionPlan,
    TensionStatus,
    boom_wrench_feasible,
    log_ndtr,
    log_ndtr_derivatives,
    solve_tensions,
    solve_tensions_reference,
    wrench_feasible,
    wrench_margin_reference,
)

from scipy.spatial.transform import Rotation  # noqa: E402

# ---- Random instances. Random tension-planner instances for tests/plan/test_tension.py (seeded numpy, no JAX).
# 
# Geometry: the 1 m cube body (corners (+-0.5)^3; extra attachment points on its faces for more
# than 8 booms), a random pose in the cave, grasp sites on the radius-10 cylinder wall (half of the
# instances) or along random directions (the other half). Wrenches are made feasible by
# construction (w = G t + [0; tau] with t strictly inside the box), then pushed towards or past
# the boundary by the caller for near-infeasible cases.

CORNERS = np.array([[sx, sy, sz] for sx in (0.5, -0.5) for sy in (0.5, -0.5) for sz in (0.5, -0.5)])
N_PAD = 12


def attachment_points(rng, n):
    pts = CORNERS[rng.permutation(8)][: min(n, 8)]
    if n > 8:
        extra = rng.uniform(-0.5, 0.5, size=(n - 8, 3))
        face = rng.integers(0, 3, size=n - 8)
        extra[np.arange(n - 8), face] = rng.choice([-0.5, 0.5], size=n - 8)
        pts = np.concatenate([pts, extra])
    return pts


def wrench_basis(rng, n, cylinder: bool):
    """G (6, n) for a random pose: columns [d_i; r_i x d_i], world frame."""
    R = Rotation.random(random_state=rng).as_matrix()
    p = np.array([rng.uniform(-10, 10), *rng.uniform(-4, 4, size=2)])
    r = attachment_points(rng, n) @ R.T  # attachment minus body origin, world frame
    if cylinder:
        ang = rng.uniform(0, 2 * np.pi, size=n)
        sites = np.stack([p[0] + rng.uniform(-15, 15, size=n), 10 * np.cos(ang), 10 * np.sin(ang)], 1)
        d = sites - (p + r)
    else:
        d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return np.concatenate([d.T, np.cross(r, d).T], axis=0)


def instances(seed: int, count: int, boom: bool, n_detached_max: int = 0):
    """dict of stacked arrays padded to N_PAD booms (padding = detached, upper 0)."""
    rng = np.random.default_rng(seed)
    out = {k: [] for k in ("G", "w", "upper", "mu", "sigma", "shoulder", "n")}
    for k in range(count):
        n = int(rng.integers(6, 13))
        G = wrench_basis(rng, n, cylinder=(k % 2 == 0))
        upper = 30.0 * rng.uniform(0.3, 1.0, size=n)
        n_det = int(rng.integers(0, n_detached_max + 1)) if n_detached_max else 0
        if n_det:
            upper[rng.choice(n, size=n_det, replace=False)] = 0.0
        n_att = int(np.sum(upper > 0))
        shoulder = 1.0 * n_att
        t_in = upper * rng.uniform(0.05, 0.95, size=n)
        w = G @ t_in
        if boom:
            tau = rng.normal(size=3)
            w[3:] += tau / np.linalg.norm(tau) * shoulder * rng.uniform(0, 0.9)
        pad = N_PAD - n
        out["G"].append(np.pad(G, ((0, 0), (0, pad))))
        out["w"].append(w)
        out["upper"].append(np.pad(upper, (0, pad)))
        out["mu"].append(np.pad(rng.uniform(15, 45, size=n), (0, pad), constant_values=30.0))
        out["sigma"].append(np.pad(rng.uniform(2, 10, size=n), (0, pad), constant_values=6.0))
        out["shoulder"].append(shoulder)
        out["n"].append(n)
    return {k: np.asarray(v) for k, v in out.items()}


DATA = os.path.join(os.path.dirname(__file__), "..", "data")

# Named tolerances, with the reason for each.
OBJ_TOL_CABLE = 1e-8  # the goal; IPM and SLSQP both reach ~1e-12 on the exact objective
OBJ_TOL_BOOM = 1e-8  # same for booms (the torque ball is a smooth barrier constraint)
MAX_ITER_OBJ_TOL = {False: 1e-2, True: 1e-2}  # budget-capped plans (cables, booms): feasible,
# objective within this of the optimum
MAX_ITER_SHARE = {False: 0.02, True: 0.05}  # share of budget-capped plans (measured 0.9 %, 3 %:
# slivers with margins ~1e-5 N, where the dual residual stalls at rounding level)
CONSTRAINT_TOL = 1e-9
CONSTRAINT_TOL_CAPPED = 2e-8  # equality residual of a budget-capped plan (rank-deficient rows)  # N / Nm: equality residual and bound violations of a feasible plan
FLAG_BAND = 1e-7  # N: feasibility flags must agree with the LP/SOCP wherever |margin| > band
F32_TOL = 1e-4  # float32 log_p vs float64 where the float64 margin exceeds F32_MARGIN ...
F32_SHARE = 0.97  # ... for this share of instances (measured 98.6-98.9 %; the float32 interior
# point freezes at rounding on the rest, worst 5e-3: short of the goal, see the note)
F32_MARGIN = 1e-2  # N: below this, float32 (eps * 30 N * cond) cannot decide feasibility


def _jit_solve(boom):
    if boom:
        return jax.jit(lambda G, w, u, m, s, sh: solve_tensions(G, w, u, m, s, sh))
    return jax.jit(lambda G, w, u, m, s: solve_tensions(G, w, u, m, s))


def _args(c, boom, dtype=jnp.float64):
    a = [jnp.asarray(c[k], dtype) for k in ("G", "w", "upper", "mu", "sigma")]
    return a + ([jnp.asarray(c["shoulder"], dtype)] if boom else [])


def _push_to_boundary(c, boom, seed):
    """Near-infeasible wrenches: w0 + kappa (1 -+ eps) dir, kappa found by bisection on the JAX
    margin (concave in w, positive at w0); half just inside, a few just outside the boundary."""
    rng = np.random.default_rng(seed)
    k = len(c["w"])
    d = rng.normal(size=(k, 6))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    d[:, :3] *= 30.0
    d[:, 3:] *= 10.0
    sh = c["shoulder"] if boom else None
    feas = jax.jit(lambda G, w, u, s: wrench_feasible(G, w, u, s) if boom else wrench_feasible(G, w, u))
    lo, hi = np.zeros(k), np.full(k, 4.0)
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        ok = np.asarray(feas(c["G"], c["w"] + mid[:, None] * d, c["upper"], sh if boom else 0.0)[0])
        lo, hi = np.where(ok, mid, lo), np.where(ok, hi, mid)
    eps = 10.0 ** rng.uniform(-6, -2, size=k)
    sign = np.where(rng.uniform(size=k) < 0.8, -1.0, 1.0)
    out = dict(c)
    out["w"] = c["w"] + (lo * (1 + sign * eps))[:, None] * d
    return out


def _cases(boom, count, seed):
    c = instances(seed, count, boom, n_detached_max=2)
    near = _push_to_boundary({k: v[::5] for k, v in c.items()}, boom, seed + 100)
    c["w"][::5] = near["w"]
    return c


@pytest.fixture(scope="module", params=[False, True], ids=["cables", "booms"])
def solved(request):
    boom = request.param
    count = 1500 if not boom else 500  # 2000 reference instances in all (see module doc)
    c = _cases(boom, count, seed=1 + boom)
    plan = jax.device_get(_jit_solve(boom)(*_args(c, boom)))
    refs = [solve_tensions_reference(c["G"][i], c["w"][i], c["upper"][i], c["mu"][i],
                                     c["sigma"][i], c["shoulder"][i] if boom else None)
            for i in range(count)]
    return boom, c, plan, refs


def _span_residual(c, boom):
    """Distance of w's equality part from the span of the attached booms' columns, N."""
    out = []
    for G, w, u in zip(c["G"], c["w"], c["upper"]):
        A = (G[:3] if boom else G)[:, u > 0]
        b = w[:3] if boom else w
        x = np.linalg.lstsq(A, b, rcond=None)[0]
        out.append(np.max(np.abs(A @ x - b)))
    return np.array(out)


@pytest.mark.slow
def test_feasibility_flags_match_lp_outside_band(solved):
    boom, c, plan, refs = solved
    m_ref = np.array([r.margin for r in refs])
    decided = np.abs(m_ref) > FLAG_BAND
    # With fewer attached booms than equality rows, w just off their span is decided by each
    # solver's own equality tolerance (HiGHS: 1e-7), so that band is excluded too.
    res = _span_residual(c, boom)
    decided &= ~((res > 1e-11) & (res < 1e-6))
    assert decided.mean() > 0.9  # the band must not swallow the near-infeasible cases
    np.testing.assert_array_equal(plan.feasible[decided], m_ref[decided] > 0)
    assert (~plan.feasible).sum() >= 10  # infeasible cases are really exercised


def test_objective_matches_reference(solved):
    boom, c, plan, refs = solved
    tol = OBJ_TOL_BOOM if boom else OBJ_TOL_CABLE
    lr = np.array([r.log_p for r in refs])
    ref_ok = np.array([r.feasible and r.status == TensionStatus.OPTIMAL for r in refs])
    both = ref_ok & plan.feasible
    assert both.sum() > 0.8 * len(refs)
    opt = plan.status == TensionStatus.OPTIMAL
    err = plan.log_p[both & opt] - lr[both & opt]
    # Never worse than the reference by more than tol. SLSQP occasionally reports success a
    # little short of the optimum (the JAX point is then better, and feasible: see the
    # constraint test), so the other side is only required for 99% of the instances.
    assert np.all(err >= -tol), f"worst {err.min():.3g}"
    assert np.mean(err <= tol) >= 0.99, f"worst {err.max():.3g}"
    # Instances that hit the iteration budget are labelled MAX_ITERATIONS, never OPTIMAL; they
    # are rare (slivers of polytopes, margin ~1e-5 N) and still close to the optimum.
    capped = both & (plan.status == TensionStatus.MAX_ITERATIONS)
    assert capped.mean() < MAX_ITER_SHARE[boom]
    capped_err = np.abs(plan.log_p[capped] - lr[capped])
    assert np.all(capped_err < MAX_ITER_OBJ_TOL[boom]), f"worst {capped_err.max():.3g}"
    # Certified plans (NEAR_OPTIMAL): within the certified 1e-8 of the reference's optimum.
    near = both & (plan.status == TensionStatus.NEAR_OPTIMAL)
    assert np.all(plan.log_p[near] - lr[near] >= -tol)
    assert np.all(np.isin(plan.status[plan.feasible], [TensionStatus.OPTIMAL, TensionStatus.NEAR_OPTIMAL,
                                                       TensionStatus.MAX_ITERATIONS]))


def test_feasible_plans_satisfy_constraints(solved):
    boom, c, plan, refs = solved
    f = plan.feasible
    G, w, u, t = c["G"][f], c["w"][f], c["upper"][f], plan.t[f]
    wrench = np.einsum("bij,bj->bi", G, t)
    if boom:
        wrench[:, 3:] += plan.tau[f]
        assert np.all(np.linalg.norm(plan.tau[f], axis=1) <= c["shoulder"][f] + CONSTRAINT_TOL)
    opt = np.isin(plan.status[f], [TensionStatus.OPTIMAL, TensionStatus.NEAR_OPTIMAL])
    res = np.max(np.abs(wrench - w), axis=1)
    assert np.max(res[opt]) <= CONSTRAINT_TOL
    assert np.max(res, initial=0.0) <= CONSTRAINT_TOL_CAPPED
    assert np.all(t >= -CONSTRAINT_TOL) and np.all(t <= u + CONSTRAINT_TOL)
    assert np.all(t[u == 0] == 0)  # detached booms carry nothing


def test_no_nan_or_inf_anywhere(solved):
    boom, c, plan, refs = solved
    for name, x in vars(plan).items():
        assert np.all(np.isfinite(x)), name


def test_float32_matches_float64(solved):
    boom, c, plan, refs = solved
    p32 = jax.device_get(_jit_solve(boom)(*_args(c, boom, jnp.float32)))
    assert p32.t.dtype == np.float32
    clear = plan.feasible & (plan.margin > F32_MARGIN)
    assert np.mean(p32.feasible[clear]) >= F32_SHARE
    both = clear & p32.feasible
    assert np.mean(np.abs(p32.log_p[both] - plan.log_p[both]) <= F32_TOL) >= F32_SHARE
    # float32 NEAR_OPTIMAL plans: within their certified 1e-3 (plus float32 rounding of the
    # inputs and of log_p) of the float64 optimum.
    near = both & (p32.status == TensionStatus.NEAR_OPTIMAL) & (plan.status == TensionStatus.OPTIMAL)
    assert near.sum() > 0
    assert np.all(plan.log_p[near] - p32.log_p[near] <= 1e-3 + 1e-4)
    print("float32 statuses", np.bincount(p32.status, minlength=7), "of", len(p32.status))
    clearly_infeasible = plan.margin < -F32_MARGIN
    assert not np.any(p32.feasible[clearly_infeasible])
    for name, x in vars(p32).items():
        assert np.all(np.isfinite(x)), name


def _seed0_stance():
    with open(os.path.join(DATA, "original-seed0-20-sites.json")) as f:
        sites = np.array([s["position"] for s in json.load(f)])
    asg = [4, 9, 12, 7, 15, 11, 14, 0]
    d = sites[asg] - CORNERS  # boom i at corner i, body at the origin, identity orientation
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return np.concatenate([d.T, np.cross(CORNERS, d).T], axis=0)


def test_check_value_seed0_cave():
    G = _seed0_stance()
    w = np.array([0.0, 0.0, 37.1, 0.0, 0.0, 0.0])  # 10 kg on Mars
    plan = jax.jit(lambda G, w: solve_tensions(G, w, 30.0, 30.0, 6.0))(G, w)
    assert int(plan.status) == TensionStatus.OPTIMAL
    assert abs(float(plan.log_p) - (-0.02309)) < 5e-6  # the check value (5 digits)
    ref = solve_tensions_reference(G, w, 30.0, 30.0, 6.0)
    assert abs(float(plan.log_p) - ref.log_p) < OBJ_TOL_CABLE
    # The original code's t (quadratic log_normcdf approximation) is feasible but worse under the
    # exact objective: our optimum must beat it.
    t_orig = np.array([13.26, 0, 13.54, 10.52, 7.62, 17.08, 0, 11.43])
    assert np.max(np.abs(G @ t_orig - w)) < 0.05  # same stance and wrench (2-digit t)
    assert float(plan.log_p) > float(jnp.sum(log_ndtr((30.0 - t_orig) / 6.0)))


def test_boom_feasibility_margin_matches_socp():
    c = instances(7, 60, True, n_detached_max=3)
    feas, margin = jax.jit(boom_wrench_feasible)(c["G"], c["w"], c["upper"], c["shoulder"])
    ref = np.array([wrench_margin_reference(c["G"][i], c["w"][i], c["upper"][i],
                                            c["shoulder"][i])[0] for i in range(60)])
    np.testing.assert_array_equal(np.asarray(feas), ref > 0)
    # margin itself: to the 1e-7 N band of the feasibility flags
    np.testing.assert_allclose(np.asarray(margin), ref, atol=1e-7)


@pytest.mark.parametrize("boom", [False, True])
def test_after_grasp_failures_fewer_than_six_booms(boom):
    # 8-boom stances with 3-7 booms detached: cables are then out of span (w generic), booms
    # usually infeasible; flags must match the reference and nothing may be NaN.
    c = instances(11, 40, boom)
    rng = np.random.default_rng(5)
    for i in range(40):
        n_att = np.flatnonzero(c["upper"][i] > 0)
        c["upper"][i, rng.choice(n_att, size=min(len(n_att) - 1, 3 + i % 5), replace=False)] = 0.0
    plan = jax.device_get(_jit_solve(boom)(*_args(c, boom)))
    sh = c["shoulder"] if boom else [None] * 40
    for i in range(40):
        m_ref = wrench_margin_reference(c["G"][i], c["w"][i], c["upper"][i], sh[i])[0]
        if abs(m_ref) > FLAG_BAND:
            assert bool(plan.feasible[i]) == (m_ref > 0), i
    if not boom:  # fewer than 6 attached cables: w (generic) is outside their span
        few = (c["upper"] > 0).sum(axis=1) < 6
        assert few.sum() > 10 and np.all(plan.status[few] == TensionStatus.OUT_OF_SPAN)
    assert np.all(plan.t[c["upper"] == 0] == 0)
    for name, x in vars(plan).items():
        assert np.all(np.isfinite(x)), name


@pytest.mark.slow
@pytest.mark.parametrize("dtype", [jnp.float32, jnp.float64])
def test_extreme_mu_sigma_stay_finite(dtype):
    c = instances(3, 8, True)
    rng = np.random.default_rng(0)
    mus = [-1e3, 1e-3, 1e4]
    sigmas = [1e-6, 1e3]
    G, w, u, sh = (np.repeat(c[k], 6, axis=0) for k in ("G", "w", "upper", "shoulder"))
    mu = np.array([[mus[j % 3]] * 12 for j in range(48)]) * rng.uniform(0.5, 1.5, size=(48, 12))
    sigma = np.array([[sigmas[(j // 3) % 2]] * 12 for j in range(48)])
    for boom in (False, True):
        args = [jnp.asarray(x, dtype) for x in (G, w, u, mu, sigma)]
        args += [jnp.asarray(sh, dtype)] if boom else []
        plan = jax.device_get(_jit_solve(boom)(*args))
        for name, x in vars(plan).items():
            assert np.all(np.isfinite(x)), (boom, name)


def test_log_ndtr_and_derivatives_match_mpmath():
    mpmath.mp.dps = 40
    # mpmath at 40 digits is itself inaccurate beyond |x| ~ 1e4 (ncdf ~ exp(-5e7)).
    xs = np.concatenate([-np.logspace(-3, 4, 40), [0.0], np.logspace(-3, 1.5, 20)])
    v, d1, d2 = (np.asarray(a) for a in log_ndtr_derivatives(jnp.asarray(xs)))
    for x, a, b, c in zip(xs, v, d1, d2):
        X = mpmath.mpf(float(x))
        lv = mpmath.log(mpmath.ncdf(X)) if x < 0 else mpmath.log1p(-mpmath.ncdf(-X))
        l1 = mpmath.npdf(X) / mpmath.ncdf(X)
        l2 = -l1 * (X + l1)
        # 1e-13 relative: the value comes from jax's log_ndtr series, derivatives from erfcx
        # and the continued fraction; both far better than the Newton method needs.
        assert abs(a - float(lv)) <= 1e-13 * abs(float(lv)) + 1e-300, x
        assert abs(b - float(l1)) <= 1e-13 * abs(float(l1)) + 1e-300, x
        assert abs(c - float(l2)) <= 1e-12 * abs(float(l2)) + 1e-300, x
    # autodiff through the custom JVPs gives the same stable second derivative
    h = jax.vmap(jax.grad(jax.grad(log_ndtr)))(jnp.asarray(xs))
    np.testing.assert_allclose(np.asarray(h), d2, rtol=1e-12, atol=1e-300)
    for dt in (jnp.float32, jnp.float64):
        out = log_ndtr_derivatives(jnp.asarray([-1e18, -1e6, -40.0, 0.0, 40.0], dt))
        assert all(np.all(np.isfinite(np.asarray(o))) for o in out)


@pytest.mark.parametrize("dtype, rtol", [(jnp.float64, 1e-13), (jnp.float32, 1e-6)])
def test_log_ndtr_dense_far_tail_matches_scipy(dtype, rtol):
    # Regression: jax's erfcx returns 0 on narrow bands (float64 26.54-26.64, float32 9.19-9.42),
    # which made log Phi -inf near x = -37.6; a dense grid over the tail catches any such band.
    import scipy.special

    x = -np.linspace(0.0, 300.0, 600001)
    got = np.asarray(log_ndtr(jnp.asarray(x, dtype)), np.float64)
    ref = scipy.special.log_ndtr(x)
    assert np.all(np.isfinite(got))
    assert np.max(np.abs(got - ref) / np.maximum(np.abs(ref), 1e-30)) <= rtol


def test_batch_shapes_scalars_and_pytree():
    G = _seed0_stance()
    Gb = np.broadcast_to(G, (2, 3, 6, 8))
    w = np.array([0.0, 0.0, 37.1, 0.0, 0.0, 0.0])
    plan = jax.jit(lambda G: solve_tensions(G, w, 30.0, 30.0, 6.0, shoulder=8.0))(Gb)
    assert plan.t.shape == (2, 3, 8) and plan.tau.shape == (2, 3, 3)
    for name in ("log_p", "feasible", "margin", "status", "kkt_residual", "iterations"):
        assert getattr(plan, name).shape == (2, 3), name
    leaves, tree = jax.tree_util.tree_flatten(plan)
    assert len(leaves) == 8 and isinstance(jax.tree_util.tree_unflatten(tree, leaves), TensionPlan)
    # an outer vmap composes with the batched wrapper and agrees with the batched call
    one = jax.jit(jax.vmap(lambda G: solve_tensions(G, w, 30.0, 30.0, 6.0, shoulder=8.0)))(Gb[0])
    np.testing.assert_allclose(np.asarray(one.t), np.asarray(plan.t[0]), atol=1e-9)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(G=np.zeros((5, 8))), "G"),
        (dict(w=np.zeros(5)), "w"),
        (dict(upper=-np.ones(8)), "upper"),
        (dict(sigma=np.zeros(8)), "sigma"),
        (dict(mu=np.ones(7)), "mu"),
        (dict(shoulder=-1.0), "shoulder"),
        (dict(w=np.full(6, np.nan)), "w"),
    ],
)
def test_bad_host_input_raises(kwargs, match):
    args = dict(G=_seed0_stance(), w=np.zeros(6), upper=30.0, mu=30.0, sigma=6.0, shoulder=None)
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        solve_tensions(**args)
