"""Batched JAX tension planner: paper eq. 10-12, for cables and booms.

Problem, for one instance (eq. 10-12; cables have no tau, booms add the shoulder moment tau):

    maximise   sum_{i attached} log Phi((mu_i - t_i) / sigma_i)                       (10)
    subject to 0 <= t_i <= upper_i        (upper = t_max q; upper_i = 0: boom i detached) (11)
               G t + [0; tau] = w,  |tau|_2 <= shoulder                               (12)

For booms eq. 12's torque rows are absorbed by tau: tau = w_tau - G_tau t, so the equality keeps
the 3 force rows; for cables all 6. Phase 1 (feasibility with margin) solves

    margin = max m  s.t.  G_eq t = w_eq,  m <= t_i <= upper_i - m (attached i),
                          |w_tau - G_tau t|_2 <= shoulder (1 - m / (2 T)) (booms),  m <= T,

with T = max upper (1 N if nothing is attached): the largest uniform slack, N, of the tension
bounds (the torque ball shrinks in proportion, so that the phase-1 optimum never sits on the
cone's apex); margin < 0 means infeasible and -margin is the smallest uniform violation. Phase 2
maximises eq. 10 from phase 1's strictly interior point. Both run in the reduced coordinates of
the equality's null space by the primal-dual interior point of `rbmc.plan.tension.ipm`, written
for ONE instance; `solve_tensions` vmaps it (on the CPU, on refilled lanes: see `chunk_size`).
"""

from __future__ import annotations

import contextlib
import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from rbmc.errors import InputError
from rbmc.plan.tension import ipm
from rbmc.plan.tension.log_phi import log_ndtr
from rbmc.vocab import TensionStatus as TensionStatus
from rbmc.precision import full_precision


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


def _pad_columns(G, upper, mu, sigma, p: int):
    """At least p columns (detached padding), so that the reduced space has K = n - p >= 0."""
    n = G.shape[-1]
    if n >= p:
        return G, upper, mu, sigma, n
    k = p - n
    return (jnp.pad(G, ((0, 0), (0, k))), jnp.pad(upper, (0, k)), jnp.pad(mu, (0, k), constant_values=1.0),
            jnp.pad(sigma, (0, k), constant_values=1.0), n)


def _stage1(G, w, upper, mu, sigma, shoulder, *, boom: bool):
    """Scaling, equality elimination and phase 1's start, for ONE instance: (ctx, d, st1)."""
    dtype = G.dtype
    tol = ipm.tolerances(dtype)
    p = 3 if boom else 6
    G, upper, mu, sigma, n_out = _pad_columns(G, upper, mu, sigma, p)
    n = G.shape[-1]
    attached = upper > 0
    act = attached.astype(dtype)
    # Scale tensions by T = max upper so that all tolerances are dimensionless.
    umax = jnp.max(jnp.where(attached, upper, 0.0))
    T = jnp.where(umax > 0, umax, 1.0)
    Ga = G * act[None, :]
    u = act * upper / T
    A, b = Ga[:p], w[:p] / T
    ns = ipm.null_space(A, b, act, tol.rank)
    in_span = ns.residual <= tol.span * (1.0 + jnp.max(jnp.abs(b)))
    degenerate = ~ns.complete & in_span
    K = ns.N.shape[1]
    zero = jnp.zeros((), dtype)
    if boom:
        # shoulder 0 has no interior: treated as sqrt(eps) T (see wrench_feasible).
        s = jnp.maximum(shoulder / T, jnp.sqrt(jnp.finfo(dtype).eps))
        C = Ga[3:]
        tau0 = w[3:] / T - C @ ns.x0
        E = C @ ns.N
    else:
        s = jnp.ones((), dtype)
        tau0 = jnp.zeros((3,), dtype)
        E = jnp.zeros((3, K), dtype)
    d = ipm.Problem(x0=ns.x0, N=ns.N, u=u, act=act, mu=mu / T, sig=sigma / T, tau0=tau0, E=E,
                    free=ns.free, s=s, kap=s / 2, fs=jnp.ones((), dtype))

    # Phase 1 from z = 0 and a margin far enough below every slack that the start is strictly
    # feasible; mu0 makes the m-row of the dual residual vanish there.
    x = ns.x0
    big = jnp.asarray(jnp.finfo(dtype).max / 4, dtype)
    smin = jnp.minimum(jnp.min(jnp.where(attached, x, big)), jnp.min(jnp.where(attached, u - x, big)))
    if boom:
        smin = jnp.minimum(smin, (s - jnp.sqrt(jnp.dot(tau0, tau0))) / d.kap)
    m0 = jnp.minimum(smin, 0.0) - 1.0
    v0 = jnp.concatenate([jnp.zeros((K,), dtype), m0[None]])
    T0 = ipm.terms(d, v0, phase1=True, boom=boom)
    inv_sum = jnp.sum(act / T0["sl"]) + jnp.sum(act / T0["su"]) + 1.0 / T0["sc"]
    if boom:
        inv_sum = inv_sum + d.kap * (1.0 + jnp.dot(tau0, tau0) / T0["a"] ** 2) / T0["h"]
    mu0 = 1.0 / inv_sum
    ll, lu, lc, lb = ipm.initial_duals(d, v0, mu0, phase1=True, boom=boom)
    zi = jnp.zeros((), jnp.int32)
    f = jnp.zeros((), bool)
    st1 = ipm.State(v=v0, ll=ll, lu=lu, lc=lc, lb=lb, it=zi, done=f, converged=f, kkt=zero)
    ctx = dict(G=G, w=w, mu=mu, sigma=sigma, act=act, T=T, A=A, b=b, ns=ns, in_span=in_span,
               degenerate=degenerate, tau0=tau0, n_out=jnp.zeros((n_out, 0), dtype))
    return ctx, d, st1


def _stage2(ctx, d, st1, *, boom: bool):
    """Phase 1's result and phase 2's start, for ONE instance: (ctx, d2, st2)."""
    dtype = d.u.dtype
    tol = ipm.tolerances(dtype)
    ns, T, in_span, tau0, act = ctx["ns"], ctx["T"], ctx["in_span"], ctx["tau0"], ctx["act"]
    u = d.u
    K = ns.N.shape[1]
    zero = jnp.zeros((), dtype)
    zi = jnp.zeros((), jnp.int32)
    f = jnp.zeros((), bool)
    z1, m1 = st1.v[:K], st1.v[K]
    x1 = ns.x0 + ns.N @ z1
    feasible = in_span & (m1 > 0)
    margin = jnp.where(in_span, m1, jnp.minimum(m1, -ns.residual)) * T

    ctx = dict(ctx, x1=x1, feasible=feasible, margin=margin)

    # Phase 2 from phase 1's strictly interior point. Infeasible instances run on a trivially
    # feasible stand-in (box centre, zero torque) so that the batch never sees NaN; their result
    # is discarded below.
    d2 = d._replace(x0=jnp.where(feasible, ns.x0, u / 2), tau0=jnp.where(feasible, tau0, 0.0))
    z2 = jnp.where(feasible, z1, 0.0)
    # A flat objective (every grasp far from its strength: gradients ~1e-6) is scaled up to a
    # unit gradient, so that the barrier does not outrun it (measured: jamming otherwise); the
    # convergence tolerance then bounds the suboptimality relative to that smaller scale.
    g2 = ipm.terms(d2, z2, phase1=False, boom=boom)["gx"]
    gscale = jnp.max(jnp.abs(ns.N.T @ (act * g2)), initial=0.0)
    floor = 1e-12 if dtype == jnp.float64 else 1e-6
    d2 = d2._replace(fs=jnp.where(gscale > 0, 1.0 / jnp.clip(gscale, floor, 1.0), 1.0))
    T2 = ipm.terms(d2, z2, phase1=False, boom=boom)
    smean = jnp.sum(act * (T2["sl"] + T2["su"])) / jnp.maximum(2 * jnp.sum(act), 1.0)
    mu0 = 0.1 * (1.0 + jnp.max(jnp.abs(T2["gx"]))) * jnp.maximum(smean, jnp.finfo(dtype).eps)
    ll, lu, lc, lb = ipm.initial_duals(d2, z2, mu0, phase1=False, boom=boom)
    st2 = ipm.State(v=z2, ll=ll, lu=lu, lc=lc, lb=lb, it=zi, done=f, converged=f, kkt=zero)
    return ctx, d2, st2


def _stage3(ctx, d2, st1, st2, *, boom: bool) -> TensionPlan:
    """The plan of ONE instance from its finished phases."""
    dtype = d2.u.dtype
    tol = ipm.tolerances(dtype)
    ns, T, in_span, degenerate, act = ctx["ns"], ctx["T"], ctx["in_span"], ctx["degenerate"], ctx["act"]
    G, w, mu, sigma, A, b = ctx["G"], ctx["w"], ctx["mu"], ctx["sigma"], ctx["A"], ctx["b"]
    x1, feasible, margin = ctx["x1"], ctx["feasible"], ctx["margin"]
    n_out = ctx["n_out"].shape[0]
    x2 = d2.x0 + ns.N @ st2.v
    # Plans short of the KKT tolerance (float32 iterates freeze at rounding a little above it)
    # are certified by weak duality when the equality holds to rounding: NEAR_OPTIMAL.
    gap2, _ = ipm.gap_bound(d2, st2, boom=boom)
    eq_res = jnp.max(jnp.abs(A @ x2 - b)) / (1.0 + jnp.max(jnp.abs(b)))
    certified = (gap2 / d2.fs <= tol.cert) & (eq_res <= tol.eq)

    t = (jnp.where(feasible, x2, x1) * act * T)[:n_out]
    Gc, muc, sigc, actc = G[:, :n_out], mu[:n_out], sigma[:n_out], act[:n_out]
    tau_out = (w[3:] - Gc[3:] @ t) if boom else jnp.zeros((3,), dtype)
    log_p = jnp.sum(actc * log_ndtr((muc - t) / sigc))
    status = jnp.where(
        ~in_span, TensionStatus.OUT_OF_SPAN,
        jnp.where(feasible,
                  jnp.where(degenerate, TensionStatus.DEGENERATE,
                            jnp.where(st2.converged, TensionStatus.OPTIMAL,
                                      jnp.where(certified, TensionStatus.NEAR_OPTIMAL,
                                                TensionStatus.MAX_ITERATIONS))),
                  jnp.where(degenerate, TensionStatus.DEGENERATE,
                            jnp.where(st1.converged, TensionStatus.INFEASIBLE, TensionStatus.UNDECIDED))),
    ).astype(jnp.int32)
    kkt = jnp.where(feasible, st2.kkt, st1.kkt)
    iters = st1.it + jnp.where(feasible, st2.it, 0)
    return TensionPlan(t=t, tau=tau_out, log_p=log_p, feasible=feasible, margin=margin,
                       status=status, kkt_residual=kkt, iterations=iters.astype(jnp.int32))


def _solve_one(G, w, upper, mu, sigma, shoulder, *, boom: bool, max_iter: tuple[int, int],
               phase2: bool = True):
    """ONE instance, both phases (vmapped by the callers): a TensionPlan, or (feasible, margin)
    with phase2=False."""
    tol = ipm.tolerances(G.dtype)
    ctx, d, st1 = _stage1(G, w, upper, mu, sigma, shoulder, boom=boom)
    st1 = ipm.interior_point(d, st1, phase1=True, boom=boom, max_iter=max_iter[0], tol=tol)
    ctx, d2, st2 = _stage2(ctx, d, st1, boom=boom)
    if not phase2:
        return ctx["feasible"], ctx["margin"]
    st2 = ipm.interior_point(d2, st2, phase1=False, boom=boom, max_iter=max_iter[1], tol=tol)
    return _stage3(ctx, d2, st1, st2, boom=boom)


# ----------------------------------------------------------------------------------------------
# Batched public entry points.


def _is_concrete(x) -> bool:
    return not isinstance(x, jax.core.Tracer)


#: Allowed magnitudes of concrete inputs (lo, hi), so that squares and products stay far from
#: float overflow: G's torque rows are lever arms (m), w and mu N/Nm, sigma N, shoulder Nm.
INPUT_RANGES = {"G": (-1e6, 1e6), "w": (-1e15, 1e15), "upper": (0.0, 1e9), "mu": (-1e12, 1e12),
                "sigma": (1e-9, 1e12), "shoulder": (0.0, 1e9)}


def _check_range(name: str, xv: np.ndarray) -> None:
    """Finite, and the smallest and largest entry inside ``INPUT_RANGES[name]`` by rbmc's one range
    rule (``rbmc._validate.check_range``; upper and shoulder >= 0: 0 marks a detached boom)."""
    from rbmc._validate import check_range

    if not np.all(np.isfinite(xv)):
        raise InputError(f"{name}: must be finite (no NaN or Inf)")
    lo, hi = INPUT_RANGES[name]
    if xv.size:
        try:
            for worst in (float(xv.min()), float(xv.max())):
                check_range(worst, lo=lo, hi=hi)
        except InputError as e:
            raise InputError(f"{name}: {e}") from None


def _prepare(G, w, upper, mu, sigma, shoulder, need_objective: bool):
    from rbmc._validate import _check_types

    for name, a in (("G", G), ("w", w), ("upper", upper), ("mu", mu), ("sigma", sigma), ("shoulder", shoulder)):
        if a is None or not _is_concrete(a):
            continue
        try:  # booleans and strings are not numbers
            _check_types(name, a)
            xv = np.asarray(a, dtype=np.float64)
        except InputError:
            raise
        except Exception:  # e.g. a list holding tracers: its values are checked where traced
            continue
        _check_range(name, xv)
    args = [G, w, upper] + ([mu, sigma] if need_objective else []) + (
        [] if shoulder is None else [shoulder])
    dtype = jnp.result_type(*[jnp.asarray(a) for a in args], 1.0)
    if not jnp.issubdtype(dtype, jnp.floating):
        dtype = jnp.result_type(float)
    G = jnp.asarray(G, dtype)
    w = jnp.asarray(w, dtype)
    if G.ndim < 2 or G.shape[-2] != 6 or G.shape[-1] < 1:
        raise InputError(f"G: expected shape (..., 6, n_booms) with n_booms >= 1, got {G.shape}")
    if w.ndim < 1 or w.shape[-1] != 6:
        raise InputError(f"w: expected shape (..., 6), got {w.shape}")
    n = G.shape[-1]

    def vec(name, x):
        x = jnp.asarray(x, dtype)
        if x.ndim >= 1 and x.shape[-1] not in (1, n):
            raise InputError(f"{name}: expected shape (..., {n}) or a scalar, got {x.shape}")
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
            raise InputError(f"{name}: must be finite (no NaN or Inf)")
        if kind == "nonneg" and np.any(xv < 0):
            raise InputError(f"{name}: must be >= 0 (0 marks a detached boom), got min {xv.min()}")
        if kind == "pos" and np.any(xv <= 0):
            raise InputError(f"{name}: must be > 0, got min {xv.min()}")
        _check_range(name, xv)
    try:
        batch = jnp.broadcast_shapes(G.shape[:-2], w.shape[:-1], upper.shape[:-1],
                                     mu.shape[:-1], sigma.shape[:-1], sh.shape)
    except ValueError:
        raise InputError(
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


CPU_CHUNK = 64
"""Instances per vmapped block on the CPU (`chunk_size="auto"`): small enough that a block's
arrays stay in cache and its while-loop stops at the block's slowest instance, not the batch's
(measured on 2 cores, batch 2e4: 64 beats 128, 256, 512; whole-batch vmap is 2-3x slower)."""


def _batched(fn, args, chunk_size):
    """vmap `fn` over the leading axis of `args`, in blocks of `chunk_size` (lax.map) if given."""
    B = args[0].shape[0]
    if chunk_size == "auto":
        chunk_size = CPU_CHUNK if jax.default_backend() == "cpu" else None
    if chunk_size is not None and (not isinstance(chunk_size, int) or chunk_size < 1):
        raise InputError(f"chunk_size: expected a positive int, 'auto' or None, got {chunk_size!r}")
    if chunk_size is None or B <= chunk_size:
        return jax.vmap(fn)(*args)  # a loop as wide as the caller's batch: `dot` products
    # Padded to whole blocks (`_in_blocks`), so that one block program is compiled (lax.map's
    # batch_size would compile a second one for the remainder).
    with ipm.narrow_lanes():
        return _in_blocks(jax.vmap(fn), args, chunk_size)


COMPACT_BUDGET = 6
"""Iterations between two re-packings of the unfinished instances (`compact`)."""
COMPACT_SHRINK = 8
"""Each compaction stage holds 1/COMPACT_SHRINK of the previous stage's lanes ..."""
COMPACT_STAGES = 4
"""... in at most this many stages (each compiles its own copy of the iteration) ..."""
COMPACT_MIN_LANES = 256
"""... and never fewer lanes than this."""
COMPACT_MIN_BATCH = 4096
"""`compact="auto"` compacts batches of at least this many instances on accelerators."""


def _stage_sizes(B: int) -> list[int]:
    sizes = [B]
    while len(sizes) < COMPACT_STAGES and sizes[-1] > COMPACT_MIN_LANES:
        sizes.append(max(COMPACT_MIN_LANES, -(-sizes[-1] // COMPACT_SHRINK)))
    return sizes


def _compacted_loop(d, st, *, phase1: bool, boom: bool, tol, max_iter: int):
    """`ipm.interior_point` over a batch (leading axis of d and st) with lane compaction.

    Every instance takes exactly the iterations it takes in the vmapped while-loop (the same
    masked `ipm.step`), but the batch is re-packed every COMPACT_BUDGET iterations: the
    unfinished instances are gathered to the front and only the first W lanes iterate, W
    shrinking stage by stage (`_stage_sizes`) once few enough instances are left. So the work
    follows the number of unfinished instances, not the slowest instance times the batch.
    """
    B = st.it.shape[0]
    tmap = jax.tree_util.tree_map

    step = jax.vmap(lambda d1, s1: ipm.masked_step(d1, s1, phase1=phase1, boom=boom, tol=tol, max_iter=max_iter))
    alive = jax.vmap(lambda s1: ipm.running(s1, max_iter))
    sizes = _stage_sizes(B)
    for j, W in enumerate(sizes):
        rest = sizes[j + 1] if j + 1 < len(sizes) else 0

        def body(st, W=W):
            if W == B:
                return jax.lax.fori_loop(0, COMPACT_BUDGET, lambda i, s: step(d, s), st)
            idx = jnp.argsort(~alive(st), stable=True)[:W]  # unfinished first
            dd, ss = tmap(lambda a: a[idx], d), tmap(lambda a: a[idx], st)
            ss = jax.lax.fori_loop(0, COMPACT_BUDGET, lambda i, s: step(dd, s), ss)
            return tmap(lambda a, b: a.at[idx].set(b), st, ss)

        st = jax.lax.while_loop(lambda s, rest=rest: jnp.sum(alive(s)) > rest, body, st)
    return jax.vmap(lambda d1, s1: ipm.finish(d1, s1, phase1=phase1, boom=boom, tol=tol))(d, st)


REFILL_LANES = 64
"""Lanes of the CPU's refilled loop (`_refill_loop`, `chunk_size="auto"` on the CPU): as many
instances iterate side by side; small enough that their arrays stay in cache (the blocks of
`CPU_CHUNK` were measured fastest at 64 too)."""


ACCEL_LANE_SHARE = 16
"""On an accelerator the refilled loop (`compact="refill"`) has ceil(B / ACCEL_LANE_SHARE) lanes (at
least ACCEL_MIN_LANES), so that the tail (the last instances loaded, which run while most lanes
idle) stays small; each of its iterations is then ~1/16 of the batch wide, and on one H100 such
iterations are launch-bound (results/bench/tension-schedule-h100-*.json)."""
ACCEL_MIN_LANES = 1024


REFILL_BLOCK = 2048
"""On the CPU a batch of more instances than this is solved in blocks of at most this many
(`_in_blocks`, equal blocks: ceil(B / ceil(B / REFILL_BLOCK)) instances each), each block through the
whole refilled solve, so that the set-up and read-out, vmapped over a block, stay in cache: with
the whole batch vmapped they cost as much as a phase's loop. Measured on one core of this
project's 2-core machine (process time, fastest of 5, batch 16,384): float64 cables 22.1 -> 15.8
us per solve, booms 44.6 -> 39.7; float32 11.9 -> 11.3 and 25.1 -> 25.1 (blocks of 1024 and 4096
within those of 2048; an ad-hoc run, not a committed file). The committed comparison, two threads
against the revision without blocks in one run, is results/bench/tension.json."""


def _refill_block(B: int) -> int | None:
    """Instances per block of the CPU's refilled solve of a batch of B (None: one block)."""
    if jax.default_backend() != "cpu" or B <= REFILL_BLOCK:
        return None
    return -(-B // -(-B // REFILL_BLOCK))


def _in_blocks(batch_fn, args, size: int | None):
    """``batch_fn`` (a function of batched arrays, leading axis B) over ``args`` in blocks of
    ``size`` (lax.map; the last block padded with copies of instance 0, dropped), or whole when
    size is None."""
    if size is None:
        return batch_fn(*args)
    B = args[0].shape[0]
    nb = -(-B // size)
    pad = nb * size - B
    blocks = [jnp.concatenate([a, jnp.broadcast_to(a[:1], (pad,) + a.shape[1:])]) if pad else a for a in args]
    blocks = [a.reshape((nb, size) + a.shape[1:]) for a in blocks]
    out = jax.lax.map(lambda a: batch_fn(*a), blocks)
    return jax.tree_util.tree_map(lambda x: x.reshape((nb * size,) + x.shape[2:])[:B], out)


def _refill_lanes(B: int) -> int:
    """Lanes of the refilled loop for a batch of B instances on the default backend."""
    if jax.default_backend() == "cpu":
        return REFILL_LANES
    return max(ACCEL_MIN_LANES, -(-B // ACCEL_LANE_SHARE))


def _use_refill(compact, chunk_size, B: int) -> bool:
    """Refilled lanes (`_refill_loop`) for a batch of B (`chunk_size="auto"` only): with
    `compact="refill"` on any backend, and without compaction on the CPU, whenever the batch has
    more instances than lanes."""
    if chunk_size != "auto" or compact is True:
        return False
    if compact == "refill" or jax.default_backend() == "cpu":
        return B > _refill_lanes(B)
    return False


def _lane_products(B: int):
    """The context the refilled loop of a batch of B is traced in: `ipm.narrow_lanes()` (summed
    products on the CPU) when it has at most CPU_CHUNK lanes."""
    return ipm.narrow_lanes() if _refill_lanes(B) <= CPU_CHUNK else contextlib.nullcontext()


def _refill_loop(d, st, *, phase1: bool, boom: bool, tol, max_iter: int, lanes: int | None = None):
    """`ipm.interior_point` over a batch (leading axis of d and st) on `lanes` lanes that are
    refilled: every iteration steps the lanes' instances (the same masked `ipm.step` as the
    vmapped while-loop, so each instance takes exactly its own iterations), writes each finished
    instance's iterate out and loads the next unstarted instance into its lane. So the work
    follows the instances' mean iteration count, not a block's slowest instance (on the
    benchmark's instances blocks of 64 run 1.7x (cables) and 2.1x (booms) the mean iterations;
    measured, 2-core CPU, float32, one thread, batch 8192, medians of 6 interleaved runs: 8.5e4 ->
    1.0e5 cable and 1.7e4 -> 2.7e4 boom solves/s; refilling every 2 or 3 iterations was no
    better). Every instance's own iterations are as in the vmapped while-loop, to rounding.
    """
    B = st.it.shape[0]
    W = min(_refill_lanes(B) if lanes is None else lanes, B)
    tmap = jax.tree_util.tree_map
    step = jax.vmap(lambda d1, s1: ipm.masked_step(d1, s1, phase1=phase1, boom=boom, tol=tol, max_iter=max_iter))

    def pick(tree, rows):
        return tmap(lambda a: a[rows], tree)

    def put(fresh, old, mask):
        return tmap(lambda a, b: jnp.where(mask.reshape(mask.shape + (1,) * (a.ndim - 1)), a, b), fresh, old)

    def body(c):
        ld, ls, idx, nxt, out = c
        ls = step(ld, ls)
        fin = ~ipm.running(ls, max_iter) & (idx < B)
        out = tmap(lambda o, v: o.at[jnp.where(fin, idx, B)].set(v, mode="drop"), out, ls)
        new = jnp.where(fin, nxt + jnp.cumsum(fin) - 1, idx)
        new = jnp.where(fin & (new >= B), B, new)  # nothing left to load: the lane idles
        rows = jnp.minimum(new, B - 1)
        load = fin & (new < B)
        return put(pick(d, rows), ld, load), put(pick(st, rows), ls, load), new, nxt + jnp.sum(fin), out

    first = jnp.arange(W)
    carry = (pick(d, first), pick(st, first), first, jnp.asarray(W, first.dtype), st)
    out = jax.lax.while_loop(lambda c: jnp.any(c[2] < B), body, carry)[4]
    return jax.vmap(lambda d1, s1: ipm.finish(d1, s1, phase1=phase1, boom=boom, tol=tol))(d, out)


def _solve_whole_batch(G, w, upper, mu, sigma, shoulder, *, boom: bool, max_iter: tuple[int, int], loop,
                       phase2: bool = True):
    """`_solve_one` over a batch (leading axis): the set-up and read-out vmapped over the whole
    batch, each phase's iteration by `loop` (`_compacted_loop` or `_refill_loop`)."""
    tol = ipm.tolerances(G.dtype)
    ctx, d, st1 = jax.vmap(lambda *a: _stage1(*a, boom=boom))(G, w, upper, mu, sigma, shoulder)
    st1 = loop(d, st1, phase1=True, boom=boom, tol=tol, max_iter=max_iter[0])
    ctx, d2, st2 = jax.vmap(lambda c, d1, s1: _stage2(c, d1, s1, boom=boom))(ctx, d, st1)
    if not phase2:
        return ctx["feasible"], ctx["margin"]
    st2 = loop(d2, st2, phase1=False, boom=boom, tol=tol, max_iter=max_iter[1])
    return jax.vmap(lambda c, d1, s1, s2: _stage3(c, d1, s1, s2, boom=boom))(ctx, d2, st1, st2)


def _use_compaction(compact, chunk_size, B: int) -> bool:
    if compact == "auto":
        return jax.default_backend() != "cpu" and chunk_size in ("auto", None) and B >= COMPACT_MIN_BATCH
    if compact == "refill":
        return False
    if not isinstance(compact, bool):
        raise InputError(f"compact: expected True, False, 'auto' or 'refill', got {compact!r}")
    return compact


@full_precision
def solve_tensions(G, w, upper, mu, sigma, shoulder=None, *, max_iter_phase1: int = 40,
                   max_iter_phase2: int = 60, chunk_size="auto", compact="auto") -> TensionPlan:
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
            converged instances; a block runs until all are done or the budget is spent).
        chunk_size: instances per vmapped block: "auto" (default) is the whole batch on
            accelerators and, on the CPU, `REFILL_LANES` lanes that are refilled as their
            instances finish (`_refill_loop`; batches of at most REFILL_LANES: one block; batches
            of more than REFILL_BLOCK in equal blocks of at most that many); None
            is always one vmapped while-loop over the whole batch (it runs to the batch's
            slowest instance); an int forces blocks of that size. Each instance is
            solved on its own, but XLA's rounding differs between block shapes, so results
            agree across chunkings to rounding (labels of instances at the convergence
            threshold may differ).
        compact: lane compaction (`_compacted_loop`: unfinished instances are re-packed every
            COMPACT_BUDGET iterations, so the loop's work follows the unfinished instances, not
            the slowest one): True, False, or "auto" (the default: on accelerators for
            whole-batch solves of at least COMPACT_MIN_BATCH instances; never on the CPU, whose
            refilled lanes already follow the instances' own iterations). Measured on one
            H100, float32, batch 1e6 (results/bench/tension-h100.json, compacted, against
            tension-h100-uncompacted.json): 8.8e6 vs 6.4e6 solves/s for cables (the same status
            counts), 6.6e6 vs 3.4e6 for booms. Every instance takes the same iterations either
            way; results agree to rounding (on the CPU some float32 boom tensions moved by up to
            3.9 N). Overrides `chunk_size`. "refill": refilled lanes on any backend (with
            chunk_size "auto"): REFILL_LANES on the CPU (its default anyway), ceil(B /
            ACCEL_LANE_SHARE), at least ACCEL_MIN_LANES, on an accelerator, whose loop then has
            one copy of the iteration (compaction compiles one per stage) and follows the
            instances' mean iterations plus a tail of one lane width (modelled in
            results/bench/tension-schedule-model.json). Timed on one H100 it loses to compaction
            (batch 262,144: 9.6e6 vs 1.4e7 cable and 4.9e6 vs 8.3e6 boom solves/s; about even
            at 1e6; results/bench/tension-schedule-h100-*.json): there the kernels are short
            and their count per solve sets the pace, and refilled lanes run more, narrower
            iterations. So no default uses it on an accelerator.

    Returns:
        `TensionPlan` with batch shape `...` (see its field docs). Infeasible instances are
        flagged (`feasible=False`, status INFEASIBLE / OUT_OF_SPAN / UNDECIDED) and carry the
        phase-1 least-violation point, never a silently wrong optimum.

    dtype follows the inputs (float32 or float64; the library never enables x64). Pure JAX:
    jit- and vmap-compatible; call it under `jax.jit`. Concrete bad input raises ValueError
    naming the argument; traced input is not value-checked.
    """
    G, w, upper, mu, sigma, sh, boom, batch = _prepare(G, w, upper, mu, sigma, shoulder, True)

    max_iter = (max_iter_phase1, max_iter_phase2)
    if _use_compaction(compact, chunk_size, G.shape[0]):
        plan = _solve_whole_batch(G, w, upper, mu, sigma, sh, boom=boom, max_iter=max_iter, loop=_compacted_loop)
        return jax.tree_util.tree_map(lambda x: x.reshape(batch + x.shape[1:]), plan)
    if _use_refill(compact, chunk_size, G.shape[0]):
        with _lane_products(G.shape[0]):
            plan = _in_blocks(lambda *a: _solve_whole_batch(*a, boom=boom, max_iter=max_iter, loop=_refill_loop),
                              (G, w, upper, mu, sigma, sh), _refill_block(G.shape[0]))
        return jax.tree_util.tree_map(lambda x: x.reshape(batch + x.shape[1:]), plan)

    def one(G, w, upper, mu, sigma, sh):
        return _solve_one(G, w, upper, mu, sigma, sh, boom=boom, max_iter=max_iter)

    plan = _batched(one, (G, w, upper, mu, sigma, sh), chunk_size)
    return jax.tree_util.tree_map(lambda x: x.reshape(batch + x.shape[1:]), plan)


@full_precision
def wrench_feasible(G, w, upper, shoulder=None, *, max_iter: int = 40, chunk_size="auto", compact=False):
    """Phase 1 only: (feasible (...) bool, margin (...) N/Nm) for cables (shoulder None) or booms.

    margin is the largest uniform slack m, N, such that some t with G t + [0; tau] = w satisfies
    m <= t_i <= upper_i - m for every attached boom and, for booms,
    |tau|_2 <= shoulder (1 - m / (2 T)), T = max upper (the ball shrinks in proportion; it is
    never slackened to its apex). margin < 0: infeasible, and -margin is the smallest uniform
    violation of the tension bounds that would make w feasible. w outside the span of the
    attached booms gives min(m, -|residual|_2) < 0. margin <= T. For booms the wrench space is
    the cable zonotope plus a torque ball (not a polytope), so this small convex solve replaces
    the closed-form zonotope test. shoulder = 0 is treated as sqrt(eps) * T (a cone needs an
    interior). chunk_size and compact: as in `solve_tensions`.
    """
    G, w, upper, _, _, sh, boom, batch = _prepare(G, w, upper, None, None, shoulder, False)
    n = G.shape[-1]
    ones = jnp.ones((n,), G.dtype)

    B = G.shape[0]
    compacted = _use_compaction(compact, chunk_size, B)
    refill = compact == "refill" and _use_refill(compact, chunk_size, B)  # else the CPU keeps blocks of CPU_CHUNK
    if compacted or refill:
        with _lane_products(B) if refill else contextlib.nullcontext():
            feasible, margin = _solve_whole_batch(G, w, upper, jnp.ones((B, n), G.dtype), jnp.ones((B, n), G.dtype), sh,
                                                  boom=boom, max_iter=(max_iter, 0),
                                                  loop=_refill_loop if refill else _compacted_loop, phase2=False)
        return feasible.reshape(batch), margin.reshape(batch)

    def one(G, w, upper, sh):
        return _solve_one(G, w, upper, ones, ones, sh, boom=boom, max_iter=(max_iter, 0),
                          phase2=False)

    feasible, margin = _batched(one, (G, w, upper, sh), chunk_size)
    return feasible.reshape(batch), margin.reshape(batch)


@full_precision
def boom_wrench_feasible(G, w, upper, shoulder, *, max_iter: int = 40, chunk_size="auto", compact=False):
    """Geometric check for booms: `wrench_feasible` with the torque ball |tau| <= shoulder."""
    if shoulder is None:
        raise InputError("shoulder: required for booms (use wrench_feasible for cables)")
    return wrench_feasible(G, w, upper, shoulder, max_iter=max_iter, chunk_size=chunk_size, compact=compact)
