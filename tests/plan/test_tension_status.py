"""The certified NEAR_OPTIMAL status of the tension planner, against independent optima.

References: an analytic optimum (a symmetric instance whose optimum splits every wrench row
evenly between two identical cables) and `solve_tensions_reference` (SLSQP) on random stances.
Stalls are constructed by cutting phase 2's iteration budget, so that plans stop short of the
KKT tolerance at every stage of convergence; the certificate must hold for each of them.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rbmc.errors import InputError

jax.config.update("jax_enable_x64", True)

from rbmc.mc.kernels import worst_status  # noqa: E402
from rbmc.plan.tension import TensionStatus, log_ndtr, solve_tensions, solve_tensions_reference  # noqa: E402
from rbmc.plan.tension.ipm import tolerances  # noqa: E402

from tests.plan.test_tension import instances  # noqa: E402

CERTIFIED = {jnp.float64: 1e-8, jnp.float32: 1e-3}  # the documented NEAR_OPTIMAL bounds
F32_ROUNDING = 1e-5  # float32 rounding of the inputs and of log_p itself (log_p ~ -1)


def test_documented_bounds_are_the_solver_tolerances():
    for dt, bound in CERTIFIED.items():
        assert tolerances(dt).cert == bound


def _symmetric_instance():
    """12 cables, G = [I6, I6]: t_i + t_{i+6} = w_i. Same mu, sigma everywhere, so by symmetry
    and strict concavity the optimum is t_i = t_{i+6} = w_i / 2."""
    G = np.concatenate([np.eye(6), np.eye(6)], axis=1)
    w = np.array([20.0, 30.0, 12.0, 41.0, 7.0, 25.0])
    t_opt = np.concatenate([w, w]) / 2
    return G, w, float(np.sum(log_ndtr((28.0 - t_opt) / 5.0)))


@pytest.mark.parametrize("dtype", [jnp.float64, jnp.float32])
def test_truncated_phase2_on_an_analytic_optimum(dtype):
    G, w, opt = _symmetric_instance()
    seen = set()
    # The budget is traced (one compiled program): it only enters the loop condition.
    solve = jax.jit(lambda G, w, k: solve_tensions(G, w, 30.0, 28.0, 5.0, max_iter_phase2=k))
    for k in range(1, 15):
        plan = solve(jnp.asarray(G, dtype), jnp.asarray(w, dtype), k)
        status = int(plan.status)
        seen.add(status)
        assert status in (TensionStatus.OPTIMAL, TensionStatus.NEAR_OPTIMAL, TensionStatus.MAX_ITERATIONS)
        gap = opt - float(plan.log_p)
        slack = F32_ROUNDING if dtype == jnp.float32 else 1e-12
        if status in (TensionStatus.OPTIMAL, TensionStatus.NEAR_OPTIMAL):
            assert gap <= CERTIFIED[dtype] + slack, (k, gap)
        assert gap >= -slack  # never above the optimum
    assert TensionStatus.NEAR_OPTIMAL in seen and TensionStatus.MAX_ITERATIONS in seen


@pytest.mark.parametrize("boom", [False, True], ids=["cables", "booms"])
def test_certificate_holds_for_budget_capped_plans(boom):
    count = 60
    c = instances(21 + boom, count, boom, n_detached_max=2)
    refs = [solve_tensions_reference(c["G"][i], c["w"][i], c["upper"][i], c["mu"][i], c["sigma"][i],
                                     c["shoulder"][i] if boom else None) for i in range(count)]
    lr = np.array([r.log_p for r in refs])
    ok = np.array([r.feasible and r.status == TensionStatus.OPTIMAL for r in refs])
    n_near = 0
    for dtype in (jnp.float64, jnp.float32):
        args = [jnp.asarray(c[k], dtype) for k in ("G", "w", "upper", "mu", "sigma")]
        sh = jnp.asarray(c["shoulder"], dtype) if boom else None
        solve = jax.jit(lambda G, w, u, m, s, sh, k: solve_tensions(G, w, u, m, s, sh, max_iter_phase2=k))
        for k in (2, 4, 6, 8, 11):
            plan = jax.device_get(solve(*args, sh, k))
            near = ok & (plan.status == TensionStatus.NEAR_OPTIMAL)
            n_near += int(near.sum())
            slack = F32_ROUNDING if dtype == jnp.float32 else 1e-12
            # SLSQP may stop a little short of the optimum, which only loosens this check.
            assert np.all(lr[near] - plan.log_p[near] <= CERTIFIED[dtype] + slack), (dtype, k)
            assert np.all(plan.feasible[plan.status == TensionStatus.NEAR_OPTIMAL])
    assert n_near >= 20


def test_worst_status_ranks_near_optimal_just_above_optimal():
    S = TensionStatus
    steps = jnp.asarray([[S.OPTIMAL, S.OPTIMAL], [S.OPTIMAL, S.NEAR_OPTIMAL], [S.NEAR_OPTIMAL, S.MAX_ITERATIONS],
                         [S.INFEASIBLE, S.NEAR_OPTIMAL], [S.NEAR_OPTIMAL, S.NEAR_OPTIMAL], [S.DEGENERATE, S.UNDECIDED]])
    assert np.asarray(worst_status(steps)).tolist() == [S.OPTIMAL, S.NEAR_OPTIMAL, S.MAX_ITERATIONS, S.INFEASIBLE,
                                                        S.NEAR_OPTIMAL, S.DEGENERATE]


@pytest.mark.parametrize("boom", [False, True], ids=["cables", "booms"])
def test_compaction_gives_the_uncompacted_plans(boom, monkeypatch):
    # Small stages, so that a 600-instance batch is re-packed into 600, 75 and 16 lanes.
    from rbmc.plan.tension import solver

    monkeypatch.setattr(solver, "COMPACT_MIN_LANES", 16)
    assert solver._stage_sizes(600) == [600, 75, 16]
    c = instances(31 + boom, 600, boom, n_detached_max=2)
    args = [jnp.asarray(c[k]) for k in ("G", "w", "upper", "mu", "sigma")]
    sh = jnp.asarray(c["shoulder"]) if boom else None
    plans = [jax.device_get(jax.jit(lambda G, w, u, m, s, sh: solve_tensions(
        G, w, u, m, s, sh, chunk_size=None, compact=flag))(*args, sh)) for flag in (False, True)]
    a, b = plans
    np.testing.assert_array_equal(a.feasible, b.feasible)
    f = a.feasible
    assert np.max(np.abs(a.log_p[f] - b.log_p[f])) <= 1e-8
    # Every instance takes the same iterations; only rounding (other lane counts, other XLA
    # kernels) may move an instance across its convergence test, between the three phase-2 labels.
    same = a.status == b.status
    assert np.mean(same) >= 0.99
    short = [TensionStatus.OPTIMAL, TensionStatus.NEAR_OPTIMAL, TensionStatus.MAX_ITERATIONS]
    assert np.all(np.isin(a.status[~same], short) & np.isin(b.status[~same], short))
    np.testing.assert_allclose(b.margin, a.margin, atol=1e-9)


def _assert_same_plans(a, b):
    """Plans of one batch by two schedules agree: same feasibility and margins, iterations equal on
    >= 99 % (within 2 where both converged: a plan that freezes short of the tolerance,
    MAX_ITERATIONS in both, may stop a few iterations apart, its last steps being rounding-sized),
    log_p to 1e-8 where both are OPTIMAL, statuses equal on >= 99 % and otherwise only among
    OPTIMAL / NEAR_OPTIMAL / MAX_ITERATIONS. Returns the both-OPTIMAL mask."""
    np.testing.assert_array_equal(a.feasible, b.feasible)
    assert np.mean(a.iterations == b.iterations) >= 0.99
    both = a.feasible & (a.status == TensionStatus.OPTIMAL) & (b.status == TensionStatus.OPTIMAL)
    assert np.max(np.abs(a.iterations - b.iterations)[both]) <= 2
    assert np.mean(both) >= 0.9
    assert np.max(np.abs(a.log_p[both] - b.log_p[both])) <= 1e-8
    np.testing.assert_allclose(b.margin, a.margin, atol=1e-9)
    same = a.status == b.status
    assert np.mean(same) >= 0.99
    short = [TensionStatus.OPTIMAL, TensionStatus.NEAR_OPTIMAL, TensionStatus.MAX_ITERATIONS]
    assert np.all(np.isin(a.status[~same], short) & np.isin(b.status[~same], short))
    return both


def _assert_not_beaten_by_reference(c, plan, boom, count=40):
    """Independently: up to ``count`` OPTIMAL plans against the reference solver (HiGHS / Clarabel,
    SLSQP), which may stop short of the optimum but never beats an OPTIMAL plan."""
    for i in np.flatnonzero(plan.status == TensionStatus.OPTIMAL)[:count]:
        ref = solve_tensions_reference(c["G"][i], c["w"][i], c["upper"][i], c["mu"][i], c["sigma"][i],
                                       c["shoulder"][i] if boom else None)
        assert ref.feasible and plan.log_p[i] >= ref.log_p - 1e-8, i


@pytest.mark.parametrize("boom", [False, True], ids=["cables", "booms"])
def test_refilled_lanes_give_the_blocked_plans(boom, monkeypatch):
    # The CPU's refilled loop (chunk_size="auto") on 7 lanes over 300 instances, against blocks of
    # 64 (every instance in its own vmapped while-loop): every instance is written out once, after
    # its own iterations (rounding of the other batch shapes may move one across its convergence
    # test, by an iteration). (Until the lane count was read when traced, this test ran 64 lanes:
    # the patched REFILL_LANES was not the loop's default argument.) Then in blocks of 43 instances
    # (REFILL_BLOCK: seven blocks, the last one padded), each through the whole refilled solve.
    from rbmc.plan.tension import solver

    monkeypatch.setattr(solver, "REFILL_LANES", 7)
    c = instances(41 + boom, 300, boom, n_detached_max=2)
    args = [jnp.asarray(c[k]) for k in ("G", "w", "upper", "mu", "sigma")]
    sh = jnp.asarray(c["shoulder"]) if boom else None

    def plan(chunk):
        return jax.device_get(jax.jit(lambda G, w, u, m, s, sh: solve_tensions(
            G, w, u, m, s, sh, chunk_size=chunk))(*args, sh))

    a, b = plan(64), plan("auto")
    assert solver._refill_block(300) is None  # one block: 300 < REFILL_BLOCK
    _assert_same_plans(a, b)
    _assert_not_beaten_by_reference(c, b, boom)
    monkeypatch.setattr(solver, "REFILL_BLOCK", 43)
    assert solver._refill_block(300) == 43 and solver._refill_block(8192) == 43
    blocked = plan("auto")
    _assert_same_plans(a, blocked)
    _assert_not_beaten_by_reference(c, blocked, boom)


def test_accelerator_lane_policy(monkeypatch):
    # Which loop a solve runs is decided when it is traced, from the default backend: on an
    # accelerator refilled lanes only on request (compact="refill"), ceil(B / ACCEL_LANE_SHARE) of
    # them, at least ACCEL_MIN_LANES, and only for batches wider than that; never with compaction or
    # an explicit chunking. The CPU refills REFILL_LANES lanes by default, from REFILL_LANES + 1
    # instances.
    from rbmc.plan.tension import solver

    monkeypatch.setattr(solver.jax, "default_backend", lambda: "gpu")
    assert solver._refill_lanes(1_000_000) == 62_500
    assert solver._refill_lanes(262_144) == 16_384
    assert solver._refill_lanes(4096) == solver.ACCEL_MIN_LANES == 1024
    assert solver._use_refill("refill", "auto", 1025) and not solver._use_refill("refill", "auto", 1024)
    assert not solver._use_refill(False, "auto", 1 << 20) and not solver._use_refill("auto", "auto", 1 << 20)
    assert not solver._use_refill(True, "auto", 1 << 20)
    assert not solver._use_refill("refill", None, 1 << 20) and not solver._use_refill("refill", 4096, 1 << 20)
    assert not solver._use_compaction("refill", "auto", 1 << 20) and solver._use_compaction("auto", "auto", 4096)
    monkeypatch.setattr(solver.jax, "default_backend", lambda: "cpu")
    assert solver._refill_lanes(1_000_000) == solver.REFILL_LANES
    for compact in (False, "auto", "refill"):
        assert solver._use_refill(compact, "auto", solver.REFILL_LANES + 1)
        assert not solver._use_refill(compact, "auto", solver.REFILL_LANES)
    with pytest.raises(InputError, match="compact"):
        solver._use_compaction("yes", "auto", 10)


@pytest.mark.slow
@pytest.mark.parametrize("boom", [False, True])
def test_accelerator_program_refills_to_the_plain_plans(boom, monkeypatch):
    # The program an accelerator builds for compact="refill" (refilled lanes, products as dots),
    # traced here on the CPU: 64 lanes (ACCEL_MIN_LANES lowered) over 600 instances, against one
    # vmapped while-loop over the whole batch (chunk_size=None), what an uncompacted accelerator
    # solve runs; and the phase-1-only check (wrench_feasible) the same way.
    from rbmc.plan.tension import solver, wrench_feasible

    monkeypatch.setattr(solver.jax, "default_backend", lambda: "gpu")
    monkeypatch.setattr(solver, "ACCEL_MIN_LANES", 64)
    c = instances(57 + boom, 600, boom, n_detached_max=2)
    args = [jnp.asarray(c[k]) for k in ("G", "w", "upper", "mu", "sigma")]
    sh = jnp.asarray(c["shoulder"]) if boom else None
    a, b = [jax.device_get(jax.jit(lambda G, w, u, m, s, sh: solve_tensions(
        G, w, u, m, s, sh, chunk_size=chunk, compact=compact))(*args, sh))
        for chunk, compact in ((None, False), ("auto", "refill"))]
    hlo = jax.jit(lambda G, w, u, m, s, sh: solve_tensions(G, w, u, m, s, sh, compact="refill")).lower(*args, sh).as_text()
    assert "scatter" in hlo  # the refilled loop writes finished lanes out; the plain loop has no scatter
    fa, ma = jax.device_get(jax.jit(lambda G, w, u, sh: wrench_feasible(G, w, u, sh, chunk_size=None))(*args[:3], sh))
    fb, mb = jax.device_get(jax.jit(lambda G, w, u, sh: wrench_feasible(G, w, u, sh, compact="refill"))(*args[:3], sh))
    np.testing.assert_array_equal(fa, fb)
    np.testing.assert_allclose(mb, ma, atol=1e-9)
    _assert_same_plans(a, b)
    _assert_not_beaten_by_reference(c, b, boom, count=20)
