"""Wrench-space quality metrics of a stance at one pose (pure JAX, one pose; vmap at call sites).

Force/torque scaling: wrenches mix N and Nm. Every metric here takes ``length`` L (m, default 1:
the paper's unscaled convention) and works in the scaled coordinates D w = (f, tau / L), so that
a torque of L newton-metres weighs like one newton (L = 0.5 m, the half body edge, is a natural
characteristic length for this robot). The torque ball of booms scales the same way (radius
s / L).

- ``ball_radius``: Ferrari-Canny-style radius of the largest ball about the task wrench inside
  the wrench space (negative: minus the largest facet violation, i.e. w is outside). Exact for
  cables; for booms the shoulder-assisted lower bound max_{|tau|<=s} r_Z(w - (0, tau)) (the ball
  about w fits in Z + (0, tau) for the best torque; the true ball radius in Z + ball can be
  larger).
- ``task_polytope_metric``: the paper's metric (eq. 3), min_k max{kappa >= 0 : w + kappa E_k in
  W}; cables by closed-form ray shooting (``rbmc.wrench.polytope_metric``), booms by bisection on
  the certified membership test (concave margin along each ray).
- ``ellipsoid_scale``: largest kappa with {w + kappa E u : |u| <= 1} inside Z, closed form from
  the facets, min_S min(hi_S - a.w, a.w - lo_S) / |E^T a_S| (booms: the same shoulder-assisted
  lower bound as the ball).
- ``min_singular_value``: sigma_min of the (scaled) unit wrench matrix D G: how far the boom
  directions are from losing a wrench direction, N per N of tension.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from rbmc.wrench import default_tol, facets, is_degenerate, polytope_metric, ray_extent, shoulder_margin, signed_distance


def _scale(length, dtype):
    return jnp.concatenate([jnp.ones(3, dtype), jnp.full(3, 1.0 / length, dtype)])


def ball_radius(generators, w, *, shoulder=0.0, length=1.0):
    """Ball radius about w in the scaled wrench space, N (scaled units), ().

    Args:
      generators: wrench-space generators G diag(upper) (6, n_booms), N / Nm.
      w: task wrench (6,). shoulder: torque-ball radius, Nm (0 = cables).
      length: characteristic length L, m (torques divided by L).
    """
    d = _scale(length, generators.dtype)
    f, degenerate = facets(generators * d[:, None]), is_degenerate(generators * d[:, None])
    if isinstance(shoulder, (int, float)) and shoulder == 0:
        r = signed_distance(f, w * d)
    else:
        r = shoulder_margin(f, w * d, jnp.asarray(shoulder, generators.dtype) / length).lower
    return jnp.where(degenerate, -jnp.inf, r)


def ellipsoid_scale(generators, w, shape, *, shoulder=0.0):
    """Largest kappa with {w + kappa E u : |u| <= 1} in the wrench space, ().

    Args:
      generators: (6, n_booms), N / Nm. w: (6,).
      shape: ellipsoid matrix E (6, 6) (e.g. diag of the task stdevs, or a Cholesky factor of a
        wrench covariance); its units carry the scaling, so no ``length`` here.
      shoulder: torque-ball radius, Nm (booms: shoulder-assisted lower bound).
    Returns:
      kappa (dimensionless); negative when w is outside (minus the scaled violation).
    """
    f, degenerate = facets(generators), is_degenerate(generators)
    weight = 1.0 / jnp.maximum(jnp.linalg.norm(f.normals @ shape, axis=-1), jnp.finfo(generators.dtype).tiny)
    if isinstance(shoulder, (int, float)) and shoulder == 0:
        c = f.normals @ w
        k = jnp.min(jnp.where(f.valid, weight * jnp.minimum(f.hi - c, c - f.lo), jnp.inf))
    else:
        k = shoulder_margin(f, w, jnp.asarray(shoulder, generators.dtype), weights=weight).lower
    return jnp.where(degenerate, -jnp.inf, k)


def min_singular_value(unit_g, *, length=1.0):
    """sigma_min of D G for the unit wrench matrix G (6, n_booms) (column [d; r x d]), ()."""
    d = _scale(length, unit_g.dtype)
    return jnp.linalg.svd(unit_g * d[:, None], compute_uv=False)[-1]


def task_polytope_metric(generators, w, directions, *, shoulder=0.0, n_bisect: int = 40):
    """The paper's metric min_k max{kappa >= 0 : w + kappa E_k in W}, -inf if w is not in W, ().

    Args:
      generators: (6, n_booms), N / Nm. w: (6,). directions: E_k (n_basis, 6) (Task.directions).
      shoulder: torque-ball radius, Nm; booms use bisection (``n_bisect`` steps, static) on the
        certified membership test between 0 and the extent in the outer polytope
        {lo - s|a_tau| <= a.w <= hi + s|a_tau|}; the result is a lower bound within
        2^-n_bisect of that bracket.
    """
    f, degenerate = facets(generators), is_degenerate(generators)
    if isinstance(shoulder, (int, float)) and shoulder == 0:
        return jnp.where(degenerate, -jnp.inf, polytope_metric(f, w, directions))
    s = jnp.asarray(shoulder, generators.dtype)
    pad = s * jnp.linalg.norm(f.normals[:, 3:], axis=-1)
    outer = f._replace(hi=f.hi + pad, lo=f.lo - pad)
    tol = default_tol(f)

    def inside(x):
        return shoulder_margin(f, x, s).lower >= -tol

    def along(e):
        hi0 = ray_extent(outer, w, e)
        hi0 = jnp.where(jnp.isfinite(hi0), hi0, 0.0)

        def step(carry, _):
            lo, hi = carry
            mid = 0.5 * (lo + hi)
            ok = inside(w + mid * e)
            return (jnp.where(ok, mid, lo), jnp.where(ok, hi, mid)), None

        ok_hi = inside(w + hi0 * e)
        (lo, _), _ = jax.lax.scan(step, (jnp.zeros((), w.dtype), hi0), None, length=n_bisect)
        return jnp.where(ok_hi, hi0, lo)

    feasible = inside(w)
    k = jnp.min(jax.vmap(along)(directions))
    return jnp.where(feasible & ~degenerate, k, -jnp.inf)
