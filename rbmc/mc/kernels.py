"""The batched trial stages of the static Monte-Carlo check (pure JAX; jit at the caller).

Axis names: N trials in a chunk, P task steps (poses), n booms, G groups (stance x task), T tasks.
Every stage maps arrays to arrays; nothing here touches the host.

What changes between the cells of a sweep enters as data, never as a trace-time constant: every
group (one stance of one cell) carries its own robot and model parameters (``Groups``: t_max,
shoulder bound, cone angle, cone check, strength model, refine band, attachment points), and
every task its own noise (``Tasks``). The only static arguments are the morphology (it selects
which program is built) and, for sampling, the boom count and dtype; with the array shapes they
are the whole signature of a compiled stage, so one program serves every cell of a sweep and the
trials of many cells can share one chunk (``rbmc.mc.batch``). The backend picks how the cables'
zonotope test is computed (``cable_membership``), never what it decides.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from rbmc.models.limit_surface import pull_angle, strength
from rbmc.models.task import sample_task_instances, standard_normal
from rbmc.plan.tension import TensionStatus, solve_tensions
from rbmc.plan.tension.log_phi import log_ndtr
from rbmc.wrench import cone_cosines, contains, facets, signed_distance, unit_wrenches
from rbmc.wrench.check import check
from rbmc.vocab import StaticOutcome


class Tasks(NamedTuple):
    """Nominal tasks, stacked (T, ...): positions (T, P, 3) m, quats (T, P, 4) wxyz, wrenches
    (T, P, 6), wrench_var (T, 6), position_var (T, 3), orientation_var (T,), keys (T, 2) uint32."""

    positions: jax.Array
    quats: jax.Array
    wrenches: jax.Array
    wrench_var: jax.Array
    position_var: jax.Array
    orientation_var: jax.Array
    keys: jax.Array


class Groups(NamedTuple):
    """Stances, stacked (G, ...), each with the parameters of its cell.

    task (G,) int32 index into Tasks; sites (G, n, 3) m; normals (G, n, 3); limit-surface
    parameters fn, ft, sn, st (G, n) N; upper (G, n) = t_max q, N; attachments, cone_axes
    (G, n, 3) body frame (m; unit); t_max (G,) N; shoulder (G,) aggregate shoulder-moment bound,
    Nm (booms; 0 for cables); cos_cone (G,) cos of the cone half-angle; cone_check (G,) bool:
    enforce cones at sampled poses; constant_strength (G,) bool: mean t_max and stdev t_max / 5
    instead of the limit surfaces (the original code's constants); refine_band (G,) N / Nm: a
    trial decided within this distance of a boundary is flagged ``ambiguous`` (0: never)."""

    task: jax.Array
    sites: jax.Array
    normals: jax.Array
    fn: jax.Array
    ft: jax.Array
    sn: jax.Array
    st: jax.Array
    upper: jax.Array
    attachments: jax.Array
    cone_axes: jax.Array
    t_max: jax.Array
    shoulder: jax.Array
    cos_cone: jax.Array
    cone_check: jax.Array
    constant_strength: jax.Array
    refine_band: jax.Array


class Samples(NamedTuple):
    """One chunk's sampled trials: positions (N, P, 3), quats (N, P, 4), wrenches (N, P, 6), and
    z (N, n) standard normals: site i's strength at a step is mu_i + z_i sigma_i (one draw per
    trial and site, shared by all steps and by every planner and morphology of the task)."""

    positions: jax.Array
    quats: jax.Array
    wrenches: jax.Array
    z: jax.Array


class Geometry(NamedTuple):
    """G (N, P, 6, n) unit wrenches; upper (N, n); mu, sigma (N, P, n) strength along the actual
    pull direction; cone_ok (N, P); cone_slack (N, P) min over booms of cos(angle to the cone
    axis) - cos(half angle) (< 0: outside a cone; +inf where cones are not checked); zonotope
    (cables) margin (N, P) and inside (N, P)."""

    G: jax.Array
    upper: jax.Array
    mu: jax.Array
    sigma: jax.Array
    cone_ok: jax.Array
    cone_slack: jax.Array
    margin: jax.Array
    inside: jax.Array


class Records(NamedTuple):
    """Per-trial results (N, ...): outcome int8; failed_step, failed_boom int8 (-1: none);
    margin (min over steps, N/Nm); log_p (planned log P(no grasp fails)); p_success;
    tension (N, n) max over steps, N; tension_status (worst TensionPlan.status); cone_violation
    (bool: a boom left its cone at some sampled pose, one cause of geometric failure);
    strength_slack: min over steps and booms of (sampled strength - planned tension), N (< 0 iff a
    grasp fails; nan when geometrically infeasible); ambiguous (bool: see ``ambiguous``)."""

    outcome: jax.Array
    failed_step: jax.Array
    failed_boom: jax.Array
    margin: jax.Array
    log_p: jax.Array
    p_success: jax.Array
    tension: jax.Array
    tension_status: jax.Array
    cone_violation: jax.Array
    strength_slack: jax.Array
    ambiguous: jax.Array


def sample(tasks: Tasks, task_index, trial_index, n_booms: int, dtype) -> Samples:
    """Draw the trials of a chunk. The key of trial j of task k is fold_in(keys[k], j), so the
    draws do not depend on chunking, sharding or on which planner/morphology is evaluated."""

    def one(k, j):
        key = jax.random.fold_in(tasks.keys[k], j)
        k_task, k_strength = jax.random.split(key)
        p, q, w = sample_task_instances(k_task, tasks.positions[k], tasks.quats[k], tasks.wrenches[k],
                                        tasks.wrench_var[k], tasks.position_var[k], tasks.orientation_var[k], 1)
        z = standard_normal(k_strength, (n_booms,), dtype)
        return p[0], q[0], w[0], z

    return Samples(*jax.vmap(one)(task_index, trial_index))


def geometry(morphology: str, groups: Groups, group_index, s: Samples) -> Geometry:
    """Stance directions, cones, strengths and (cables) the exact zonotope test at sampled poses.
    ``morphology`` ("cable" or "boom") is static; everything else is per trial data."""
    pick = lambda a: a[group_index]  # noqa: E731  (N, ...)
    G, d, _ = unit_wrenches(pick(groups.attachments)[:, None], pick(groups.sites)[:, None], s.positions,
                            s.quats)  # (N, P, 6, n)
    upper = pick(groups.upper)
    check = pick(groups.cone_check)[:, None]
    cone_slack = jnp.min(cone_cosines(pick(groups.cone_axes)[:, None], d, s.quats), axis=-1) \
        - pick(groups.cos_cone)[:, None]
    cone_ok = (cone_slack >= -1e-9) | ~check
    cone_slack = jnp.where(check, cone_slack, jnp.inf)
    theta = pull_angle(-d, pick(groups.normals)[:, None])
    at = lambda a: pick(a)[:, None]  # noqa: E731  (N, 1, n)
    mu, sigma = strength(theta, at(groups.fn), at(groups.ft), at(groups.sn), at(groups.st))
    constant = pick(groups.constant_strength)[:, None, None]
    t_max = pick(groups.t_max)[:, None, None].astype(d.dtype)
    mu = jnp.where(constant, t_max, mu)
    sigma = jnp.where(constant, t_max / 5.0, sigma)
    if morphology == "cable":
        margin, inside = cable_membership(G * upper[:, None, None, :], s.wrenches)
    else:  # booms: decided by the tension planner's phase 1 in ``tensions``
        margin = jnp.zeros(cone_ok.shape, d.dtype)
        inside = jnp.ones(cone_ok.shape, bool)
    return Geometry(G, upper, mu, sigma, cone_ok, cone_slack, margin, inside)


#: The cables' zonotope test for ``impl=None`` (``cable_membership``): None picks by backend; a
#: test or benchmark may set "facets" or "check" (then clear ``rbmc.mc.programs.PROGRAMS``:
#: compiled stages keep the choice they were traced with).
CABLE_IMPL: str | None = None


def cable_membership(generators, w, impl: str | None = None):
    """The exact zonotope test of the cables' geometric check: (margin, inside) of w (..., 6) and
    Z = generators (..., 6, n) @ [0, 1]^n, as ``signed_distance`` / ``contains`` of ``facets``.

    impl (static): "facets" (every facet materialised) or "check" (``rbmc.wrench.check``: one
    pass per 5-subset, the same decisions, margins to a few ulps, near-threshold trials decided
    by the facets path); None: "check" on an accelerator, "facets" on the CPU. The choice is by
    measurement: on one H100 the check is 14x (float32) and 7.6x (float64) faster at batch 1e6
    (results/bench/wrench-h100.json); on the CPU it is faster to run too, but each program
    compiles ~10 s longer, which a sweep's short CPU cells pay more than they save."""
    impl = impl or CABLE_IMPL or ("facets" if jax.default_backend() == "cpu" else "check")
    if impl == "check":
        c = check(generators, w)
        return c.margin, c.inside
    if impl != "facets":
        raise ValueError(f"cable_membership: impl must be 'facets' or 'check', got {impl!r}")
    f = facets(generators)
    return signed_distance(f, w), contains(f, w)


def tensions_and_outcomes(morphology: str, groups: Groups, group_index, g: Geometry, s: Samples, *,
                          compact: bool | str = "auto") -> Records:
    """Tension plan at every step, the stochastic check, and the per-trial outcome. ``compact``
    (static): the tension planner's lane compaction (``solve_tensions``; the evaluator decides it
    per pass, ``rbmc.mc.batch.Batch.compaction``). It does not change a plan."""
    upper = jnp.broadcast_to(g.upper[:, None], g.mu.shape)
    boom = morphology == "boom"
    shoulder = jnp.broadcast_to(groups.shoulder[group_index][:, None], g.mu.shape[:-1]) if boom else None
    plan = solve_tensions(g.G, s.wrenches, upper, g.mu, g.sigma, shoulder, compact=compact)
    if boom:
        margin, inside = plan.margin, plan.feasible
    else:
        margin, inside = g.margin, g.inside & plan.feasible  # the rare 1e-9-band disagreement fails safe
    step_ok = g.cone_ok & inside  # (N, P)
    geometric_ok = jnp.all(step_ok, axis=-1)
    strengths = g.mu + s.z[:, None, :] * g.sigma
    excess = plan.t - strengths  # (N, P, n)
    exceeded = jnp.any(excess > 0, axis=-1)  # (N, P)
    stochastic_fail = geometric_ok & jnp.any(exceeded, axis=-1)
    # P(no grasp fails over all steps) with one strength draw per site: prod_i min_p Phi_ip.
    log_phi = log_ndtr((g.mu - plan.t) / g.sigma)
    log_p = jnp.sum(jnp.min(jnp.where(upper > 0, log_phi, 0.0), axis=1), axis=-1)
    outcome = jnp.where(~geometric_ok, StaticOutcome.GEOMETRIC_FAILURE,
                        jnp.where(stochastic_fail, StaticOutcome.STOCHASTIC_FAILURE, StaticOutcome.SUCCESS)).astype(jnp.int8)
    first = lambda mask: jnp.where(jnp.any(mask, -1), jnp.argmax(mask, -1), -1)  # noqa: E731
    failed_step = jnp.where(~geometric_ok, first(~step_ok), jnp.where(stochastic_fail, first(exceeded), -1))
    worst_boom = jnp.argmax(jnp.max(excess, axis=1), axis=-1)
    near = ambiguous(groups.refine_band[group_index], g, margin, excess, plan.status, geometric_ok)
    failed_boom = jnp.where(stochastic_fail, worst_boom, -1)
    return Records(
        outcome=outcome, failed_step=failed_step.astype(jnp.int8), failed_boom=failed_boom.astype(jnp.int8),
        margin=jnp.min(jnp.where(g.cone_ok, margin, jnp.minimum(margin, 0.0)), axis=-1),
        log_p=jnp.where(geometric_ok, log_p, -jnp.inf), p_success=jnp.where(geometric_ok, jnp.exp(log_p), 0.0),
        tension=jnp.max(plan.t, axis=1), tension_status=worst_status(plan.status).astype(jnp.int8),
        cone_violation=~jnp.all(g.cone_ok, axis=-1),
        strength_slack=jnp.where(geometric_ok, -jnp.max(excess, axis=(1, 2)), jnp.nan),
        ambiguous=near,
    )


def worst_status(status) -> jax.Array:
    """Worst `TensionStatus` over the steps (last axis): the largest code, except that
    NEAR_OPTIMAL (6, certified near-optimal, a success) ranks just above OPTIMAL (0), below
    every other code."""
    near = status == TensionStatus.NEAR_OPTIMAL
    worst = jnp.max(jnp.where(near, TensionStatus.OPTIMAL, status), axis=-1)
    return jnp.where((worst == TensionStatus.OPTIMAL) & jnp.any(near, axis=-1), TensionStatus.NEAR_OPTIMAL, worst)


CONE_BAND = 1e-5  # cosine units: float32 directions from 10 m coordinates are good to ~1e-6


def ambiguous(band, g: Geometry, margin, excess, status, geometric_ok) -> jax.Array:
    """(N,) bool: the trial's outcome may differ from the float64 one, because a decision was
    taken within its ``band`` (N,) (the group's ``refine_band``; 0: never flagged) of a boundary:
    a step's wrench margin |margin| (N, P) <= band, a checked cone |cone_slack| <= CONE_BAND, a
    planned tension within band of its sampled strength (|excess| (N, P, n) <= band,
    geometrically feasible trials only), or a phase 1 that ran out of iterations (status
    UNDECIDED). Phase 2 stopping short of its tolerance (MAX_ITERATIONS, or NEAR_OPTIMAL when
    certified) leaves a feasible tension near the optimum: the strength band covers it. The evaluator
    re-checks these trials in float64 (``evaluation.refine_band``)."""
    on = band > 0
    b = band.astype(margin.dtype)
    geo = jnp.any(jnp.abs(margin) <= b[:, None], axis=-1)
    geo = geo | jnp.any(jnp.abs(g.cone_slack) <= CONE_BAND, axis=-1)  # +inf where cones are unchecked
    sto = geometric_ok & jnp.any(jnp.abs(excess) <= b[:, None, None], axis=(1, 2))
    undecided = jnp.any(status == TensionStatus.UNDECIDED, axis=-1)
    return on & (geo | sto | undecided)
