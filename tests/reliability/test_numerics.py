"""Numerical edge cases of the kernels, property-based: degenerate stances (coplanar or coincident
sites, a site at an attachment point, colinear booms), extreme wrenches and strengths, float32
and float64. No NaN/Inf, flags right, agreement with the LP / reference solver where decided.

Shapes are fixed (8 booms, fixed batch) so each kernel compiles once per dtype."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

jax.config.update("jax_enable_x64", True)

from rbmc.models import cube_corners  # noqa: E402
from rbmc.plan.tension import ipm, solve_tensions, solve_tensions_reference, wrench_margin_reference  # noqa: E402
from rbmc.wrench import contains, default_tol, facets, is_degenerate, signed_distance, unit_wrenches  # noqa: E402
from scipy.optimize import lsq_linear  # noqa: E402

N, B = 8, 8
ATT = cube_corners(1.0)
KINDS = ["random", "coplanar", "coincident", "pairs-coincide", "site-at-attachment", "colinear", "all-parallel"]
COUNT = {"instances": 0}


def _stance(rng, kind):
    """Sites (N, 3) for the body at the origin, identity orientation."""
    theta = rng.uniform(0, 2 * np.pi, N)
    x = rng.uniform(-8, 8, N)
    sites = np.stack([x, 10 * np.sin(theta), -10 * np.cos(theta)], 1)
    if kind == "coplanar":
        sites[:, 2] = -10.0  # every site on the floor plane z = -10
    elif kind == "coincident":
        sites[:] = sites[0]
    elif kind == "pairs-coincide":
        sites[1::2] = sites[0::2]
    elif kind == "site-at-attachment":
        j = rng.integers(N)
        sites[j] = ATT[j]  # zero-length boom: no direction
    elif kind == "colinear":
        # booms 0 and 4 ((+,+,+) and (-,+,+)) on one line along x, as do 1 and 5
        sites[0], sites[4] = ATT[0] + [9.0, 0, 0], ATT[4] - [9.0, 0, 0]
        sites[1], sites[5] = ATT[1] + [5.0, 0, 0], ATT[5] + [7.0, 0, 0]
    elif kind == "all-parallel":
        sites = ATT + np.array([0.0, 0.0, -10.0])
    return sites


def _batch(seed, kinds, scale_w, upper_lo, upper_hi):
    rng = np.random.default_rng(seed)
    G, w, up = [], [], []
    for b in range(B):
        sites = _stance(rng, kinds[b % len(kinds)])
        g, _, _ = unit_wrenches(jnp.asarray(ATT), jnp.asarray(sites), jnp.zeros(3), jnp.array([1.0, 0, 0, 0]))
        g = np.asarray(g)
        u = rng.uniform(upper_lo, upper_hi, N)
        if b % 3 == 0:  # a wrench that is inside by construction ...
        # ... or a random direction at a random scale (often outside)
            ww = g @ (u * rng.uniform(0.05, 0.95, N))
        else:
            ww = rng.normal(size=6) * scale_w * rng.choice([1e-3, 1.0, 10.0])
        G.append(g), w.append(ww), up.append(u)
    return np.stack(G), np.stack(w), np.stack(up)


batches = st.tuples(st.integers(0, 2**31 - 1), st.lists(st.sampled_from(KINDS), min_size=1, max_size=4),
                    st.sampled_from([1.0, 40.0, 1e4]), st.sampled_from([(0.1, 30.0), (1e-6, 1e-3), (1e3, 1e6)]))

_membership = {c: jax.jit(lambda G, u, w, c=c: (lambda f: (contains(f, w), signed_distance(f, w), f))(
    facets(G * u[:, None, :], complete=c))) for c in (False, True)}


# The evaluator's cable check uses complete=False in either dtype; the stance scorer uses
# complete=True (rank-deficient stances) in float64 only.
@pytest.mark.parametrize("dtype, complete", [("float64", False), ("float32", False), ("float64", True)])
@settings(max_examples=12)
@given(batch=batches)
def test_membership_matches_the_lp_on_degenerate_stances(dtype, complete, batch):
    seed, kinds, scale, (lo, hi) = batch
    G, w, up = _batch(seed, kinds, scale, lo, hi)
    dt = jnp.dtype(dtype)
    inside, sd, f = _membership[complete](jnp.asarray(G, dt), jnp.asarray(up, dt), jnp.asarray(w, dt))
    inside, sd = np.asarray(inside), np.asarray(sd)
    valid = np.asarray(f.valid)
    assert np.all(np.isfinite(np.asarray(f.normals))) and not np.any(np.isnan(sd))
    assert np.all(np.isfinite(np.asarray(f.hi)[valid])) and np.all(np.isfinite(np.asarray(f.lo)[valid]))
    # Decided cases only (the documented contract of ``contains``: exact up to default_tol, 64
    # machine epsilons of the wrench-space size): robustly inside by the LP margin (uniform slack
    # of the tension bounds), robustly outside by the Euclidean distance to Z (bounded least squares).
    eps = np.finfo(dtype).eps
    tol = np.asarray(default_tol(f))
    # complete=False is documented for generators spanning R^6 only (rank-deficient ones: all
    # facets invalid, distance +inf); the evaluator ANDs it with the tension planner's phase 1.
    flat = np.asarray(is_degenerate(jnp.asarray(G * up[:, None, :]))) if not complete else np.zeros(B, bool)
    for b in range(B):
        COUNT["instances"] += 1
        if flat[b]:
            continue
        m, _ = wrench_margin_reference(G[b], w[b], up[b])
        dist = np.linalg.norm(G[b] @ lsq_linear(G[b], w[b], bounds=(0, up[b])).x - w[b])
        if m > 1e4 * eps * up[b].max():
            assert inside[b], (b, kinds, m, sd[b])
        elif dist > 4 * tol[b]:
            assert not inside[b], (b, kinds, dist, sd[b], tol[b])


_tension = {}


def _solver(dtype, boom):
    key = (dtype, boom)
    if key not in _tension:
        if boom:
            _tension[key] = jax.jit(lambda G, w, u, mu, s: solve_tensions(G, w, u, mu, s, jnp.asarray(8.0, G.dtype)))
        else:
            _tension[key] = jax.jit(lambda G, w, u, mu, s: solve_tensions(G, w, u, mu, s))
    return _tension[key]


@pytest.mark.parametrize("dtype, boom", [("float64", False), ("float64", True), ("float32", False)])
@settings(max_examples=8)
@given(batch=batches, strength=st.sampled_from([(30.0, 6.0), (1e6, 1.0), (1.0, 1e-3), (0.5, 50.0)]))
def test_tensions_finite_flagged_and_match_the_reference(dtype, boom, batch, strength):
    seed, kinds, scale, (lo, hi) = batch
    G, w, up = _batch(seed, kinds, scale, lo, hi)
    mu = np.full((B, N), strength[0])
    sig = np.full((B, N), strength[1])
    dt = jnp.dtype(dtype)
    plan = _solver(dtype, boom)(*(jnp.asarray(x, dt) for x in (G, w, up, mu, sig)))
    t, log_p, feas, margin = (np.asarray(plan.t), np.asarray(plan.log_p), np.asarray(plan.feasible),
                              np.asarray(plan.margin))
    status = np.asarray(plan.status)
    assert np.all(np.isfinite(t)) and np.all(np.isfinite(log_p)) and np.all(np.isfinite(margin))
    assert np.all(feas == (margin > 0))
    # 5 = DEGENERATE: rank-deficient attached geometry (e.g. coincident booms), w in its span;
    # 6 = NEAR_OPTIMAL: stopped a little above the KKT tolerance, log_p certified within
    # ``tolerances(dtype).cert`` of the optimum by weak duality. Which feasible plans end 0 or 6
    # depends on the CPU's rounding (this case gave a 6 on an AMD EPYC without AVX-512 and 0s
    # on the AVX-512 machine before it), so both are accepted and both are checked below.
    assert np.all(np.isin(status[feas], [0, 3, 5, 6])) and np.all(np.isin(status[~feas], [1, 2, 4, 5]))
    COUNT["undecided"] = COUNT.get("undecided", 0) + int(np.sum(status == 4))
    tol = 1e-6 if dtype == "float64" else 2e-3
    for b in range(B):
        COUNT["instances"] += 1
        ref = solve_tensions_reference(G[b], w[b], up[b], mu[b], sig[b], 8.0 if boom else None)
        T = up[b].max()
        # UNDECIDED (phase 1 out of iterations) is flagged infeasible, a fail-safe non-answer:
        # not compared here.
        if ref.feasible:
            decided = ref.margin > 10 * tol * T * (1 + np.abs(w[b]).max() / T)
        else:  # infeasible or out of span: decided when w is clearly away from what t can produce
            rows = slice(0, 3) if boom else slice(0, 6)
            fit = lsq_linear(G[b][rows], w[b][rows], bounds=(0, up[b])).x
            decided = boom or np.linalg.norm(G[b][rows] @ fit - w[b][rows]) > 10 * tol * (T + np.abs(w[b]).max())
        # DEGENERATE (5: rank-deficient attached geometry, searched over a subspace) is, like
        # UNDECIDED, a flagged non-answer when infeasible; a feasible one is checked below.
        decided = decided and (status[b] != 4) and not (status[b] == 5 and not feas[b])
        if decided:
            assert bool(feas[b]) == bool(ref.feasible), (b, kinds, ref.margin, margin[b], status[b])
        if feas[b]:
            assert np.all(t[b] >= -tol * T) and np.all(t[b] <= up[b] + tol * T)
            rows = slice(0, 3) if boom else slice(0, 6)
            res = np.abs(G[b][rows] @ t[b] - w[b][rows]).max()
            # The planner works in x = t / T in [0, 1]^n (T = max upper) and keeps the equality by
            # construction (x = x0 + N z, N the null space of the equality rows): each x_i carries an
            # absolute rounding error of a few eps, so the residual is bounded by rounding alone,
            # c eps (T sum_i |g_i| + |w|), c = 2 n (a length-n sum's rounding, n per x_i, once for
            # x0's refined solve and once for x0 + N z), w and G read in this dtype. Measured over
            # 400 feasible-or-not instances of these batches per case: at most 0.37 eps (...).
            eps = np.finfo(dtype).eps
            bound = 2 * N * eps * (T * np.linalg.norm(G[b][rows], axis=0).sum() + np.linalg.norm(w[b][rows]))
            assert res <= bound, (b, kinds, status[b], res, bound)
            if boom:
                assert np.linalg.norm(w[b][3:] - G[b][3:] @ t[b]) <= 8.0 * (1 + 1e2 * tol)
            if ref.feasible and decided and status[b] in (0, 6):
                # The interior point is at least as good as SLSQP up to its stopping rule (OPTIMAL:
                # complementarity <= gap2, log-probability units; dual residual <= res relative to
                # 1 + |grad f|, over the scaled box of diameter sqrt(n), with |grad f| ~ 1 + |log_p|)
                # plus the rounding of the n terms of log_p in this dtype. float32: 6e-4 (1 + |log_p|)
                # (it was 0.2 (1 + |log_p|)); measured shortfall at most 3.5e-6 (1 + |log_p|).
                st_tol = ipm.tolerances(jnp.dtype(dtype))
                eps = np.finfo(dtype).eps
                slack = st_tol.gap2 + (np.sqrt(N) * st_tol.res + N * eps) * (1 + abs(ref.log_p))
                if status[b] == 6:  # NEAR_OPTIMAL: its certificate in place of the stopping rule
                    slack = st_tol.cert + N * eps * (1 + abs(ref.log_p))
                assert log_p[b] >= ref.log_p - slack, (b, status[b], log_p[b], ref.log_p, slack)


# Formerly a strict xfail: with bounds of 1e3-1e6 N the float32 cross products of five generators
# (~1e30) overflowed in their norm, every normal became 0 and this wrench, 918 N outside Z, had
# signed distance 0.0 ("inside"); 1e-6 N bounds underflowed the same way. ``facets`` now takes
# the cross products of the unit generators. Checked against the bounded least squares (distance
# to Z) and the float64 signed distance, to the float32 tolerance ``default_tol``.
@pytest.mark.parametrize("complete", [False, True])
@pytest.mark.parametrize("lo, hi, j", [(1e3, 1e6, 4), (1e-6, 1e-3, 4)])
def test_float32_facets_on_a_badly_scaled_stance(complete, lo, hi, j):
    G, w, up = _batch(0, ["random"], 40.0 if lo > 1 else 1e-3, lo, hi)
    dist = np.linalg.norm(G[j] @ lsq_linear(G[j], w[j], bounds=(0, up[j])).x - w[j])
    assert dist > 1e-3 * np.linalg.norm(w[j])  # clearly outside: not a boundary case
    inside, sd, f = _membership[complete](jnp.asarray(G, jnp.float32), jnp.asarray(up, jnp.float32),
                                          jnp.asarray(w, jnp.float32))
    _, sd64, _ = _membership[complete](jnp.asarray(G), jnp.asarray(up), jnp.asarray(w))
    assert not bool(inside[j])
    assert abs(float(sd[j]) - float(sd64[j])) <= float(default_tol(f)[j]), (float(sd[j]), float(sd64[j]))
    assert 0 < -float(sd64[j]) <= dist * (1 + 1e-6)  # outside, the facet violation is at most the distance


# Formerly a strict xfail (the full-space phase 1 returned UNDECIDED here, margin ~ -6e10); the
# reduced-space interior point decides it, and its margin matches the SOCP.
def test_boom_phase1_decides_feasibility_at_large_tension_to_shoulder_ratio():
    G, w, up = _batch(0, ["random"], 1.0, 1e3, 1e6)
    mu, sig = np.full(N, 30.0), np.full(N, 6.0)
    ref = solve_tensions_reference(G[0], w[0], up[0], mu, sig, 8.0)
    assert ref.feasible and ref.margin > 1e-2 * up[0].max()
    plan = _solver("float64", True)(*(jnp.asarray(x) for x in (G, w, up, np.tile(mu, (B, 1)), np.tile(sig, (B, 1)))))
    assert int(plan.status[0]) != 4 and bool(plan.feasible[0])
    np.testing.assert_allclose(float(plan.margin[0]), ref.margin, rtol=1e-6)


@pytest.mark.slow
def test_short_rollout_batch_with_detached_booms_and_broken_grasps_stays_finite():
    """One 0.5 s physics batch of the seed-0 optimal stance: (0) nominal, (1) three booms detached
    at the start, (2) every grasp 10 sigma weak (all fail at once), (3) a site at 1e-3 m strength
    margin. No NaN anywhere; flags consistent; the nominal trial is held."""
    import math
    import os

    from rbmc.models import Cave, Robot, hold_task
    from rbmc.sim import PhysicsOutcome, PhysicsOptions, make_sim_model, make_trials, rollout_batch

    cave = Cave.load(os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "data",
                                  "original-seed0-20-sites.json"))
    robot = Robot()
    opts = PhysicsOptions(duration=0.5, settle_time=0.1)
    model = make_sim_model(robot, cave, dtype=jnp.float64)
    attached = np.ones((4, 8), bool)
    attached[1, [0, 3, 5]] = False
    z = np.zeros((4, 8))
    z[2] = -10.0
    z[3] = -4.0
    trials = make_trials(model, opts, cave, np.array([4, 9, 12, 7, 15, 11, 14, 0]), hold_task(robot, wrench_var=np.zeros(6)),
                         4, jax.random.PRNGKey(0), sample_task=False, attached=attached, strength_z=jnp.asarray(z))
    out = rollout_batch(model, opts, trials).to_numpy()
    for k, v in out.items():
        assert not np.any(np.isnan(v)), k
    assert set(out["outcome"].tolist()) <= {int(o) for o in PhysicsOutcome}
    assert out["outcome"][0] == PhysicsOutcome.HELD and out["n_detached"][0] == 0 and out["infeasible_replans"][0] == 0
    assert np.all(out["detached"][1, [0, 3, 5]])
    assert out["n_detached"][2] >= 1 and np.isfinite(out["first_detach_time"][2])
    assert out["outcome"][2] != PhysicsOutcome.HELD
    assert np.all(np.isfinite(out["peak_tension"])) and np.all(out["peak_tension"] <= robot.t_max * (1 + 1e-6))
    assert math.isfinite(float(out["peak_position_error"].max()))
