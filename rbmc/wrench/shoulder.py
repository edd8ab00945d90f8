"""Boom wrench spaces: the zonotope plus a ball of shoulder torques, and exact margins in it.

A boom stance can apply W = Z + {(0, tau) : |tau| <= s} (s = n_booms * shoulder_moment, the
original code's aggregate bound). W is convex but not a polytope, so membership is a small
convex problem. With the facet description lo_j <= a_j . w <= hi_j of Z, the facet slacks of
w - (0, tau) are affine in tau:

    hi_j - a_j . w + a_j^tau . tau   and   a_j . w - lo_j - a_j^tau . tau,

so the best shoulder torque for a (weighted) margin is the 4-variable conic problem

    m*(w) = max_{|tau| <= s} min_j omega_j slack_j(w - (0, tau)),                   (*)

and w in W iff m*(w) >= 0 (with omega = 1, m* is the largest Euclidean ball about w inside some
shifted copy Z + (0, tau): a lower bound on the ball radius inside W). ``shoulder_margin``
solves (*) for one point with a fixed-iteration log-barrier Newton method (jit/vmap friendly) and
returns *certified* bounds: the value at the final tau (a feasible point: lower bound) and the
Lagrange dual value at the barrier multipliers (upper bound,
max_{|tau|<=s} sum_j lambda_j slack_j = sum lambda_j p_j + s |sum lambda_j q_j| for any lambda
in the simplex). A point is decided inside when lower >= -tol and outside when upper < -tol;
otherwise it is undecided (the gap is ~1e-7 of the wrench-space size after the default
iterations, so this happens only within that distance of the boundary).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from rbmc.wrench.spd import cholesky_solve
from rbmc.wrench.zonotope import Facets
from rbmc.precision import full_precision


class ShoulderMargin(NamedTuple):
    """Bounds on m*(w) of (*), in the units of omega * N, and the torque that attains ``lower``.

    lower, upper: (); tau: shoulder torque, Nm (3,)."""

    lower: jnp.ndarray
    upper: jnp.ndarray
    tau: jnp.ndarray


@full_precision
def shoulder_margin(f: Facets, w, shoulder, weights=None, *, n_outer: int | None = None, n_inner: int = 6,
                    shrink: float = 0.2) -> ShoulderMargin:
    """Certified bounds on max_{|tau| <= shoulder} min_j omega_j slack_j(w - (0, tau)), one point.

    Args:
      f: facets of the zonotope Z (``rbmc.wrench.facets``).
      w: wrench (6,), N / Nm.
      shoulder: torque-ball radius s >= 0, Nm, () (s = 0 gives the cable margin).
      weights: omega per facet (n_facets,) > 0, applied to both sides of a facet; default 1
        (Euclidean margin in N / Nm units as they stand).
      n_outer, n_inner: barrier stages (mu shrinks by ``shrink`` per stage) and Newton steps per
        stage (static). n_outer defaults to 14 in float64 (final mu ~ 1e-10 of the wrench-space
        size) and 8 in float32 (~1e-5; smaller slacks drown in rounding).
    Returns:
      ShoulderMargin(lower, upper, tau). Membership of w in Z + torque ball: lower >= -tol.
    """
    dtype = f.normals.dtype
    if n_outer is None:
        n_outer = 14 if dtype == jnp.float64 else 8
    omega = jnp.ones_like(f.hi) if weights is None else weights
    c = f.normals @ w
    p = jnp.concatenate([f.hi - c, c - f.lo]) * jnp.concatenate([omega, omega])
    q = jnp.concatenate([f.normals[:, 3:], -f.normals[:, 3:]]) * jnp.concatenate([omega, omega])[:, None]
    mask = jnp.concatenate([f.valid, f.valid])
    big = jnp.asarray(jnp.finfo(dtype).max / 4, dtype)
    sc = jnp.maximum(f.scale, 1.0)
    s = jnp.asarray(shoulder, dtype)
    P = jnp.where(mask, p / sc, 0.0)
    Q = jnp.where(mask[:, None], q * (s / sc), 0.0)
    maskf = mask.astype(dtype)

    def slacks(u, t):
        return P + Q @ u - t

    def phi(u, t, mu):
        sl = slacks(u, t)
        ok = jnp.all((sl > 0) | ~mask) & (jnp.sum(u * u) < 1.0)
        val = -t / mu - jnp.sum(maskf * jnp.log(jnp.where(mask, jnp.maximum(sl, 1e-300), 1.0)))
        val = val - jnp.log(jnp.maximum(1.0 - jnp.sum(u * u), 1e-300))
        return jnp.where(ok, val, jnp.inf)

    def newton(state, mu):
        u, t = state
        sl = jnp.where(mask, slacks(u, t), 1.0)
        inv = maskf / sl
        b = 1.0 - jnp.sum(u * u)
        v = jnp.concatenate([-Q, jnp.ones((Q.shape[0], 1), dtype)], axis=1)  # d(-log s)/dx = v / s
        grad = v.T @ inv + jnp.concatenate([2.0 * u / b, jnp.array([-1.0], dtype) / mu])
        hess = (v * (inv * inv)[:, None]).T @ v
        hess = hess.at[:3, :3].add(2.0 * jnp.eye(3, dtype=dtype) / b + 4.0 * jnp.outer(u, u) / (b * b))
        hess = hess + 1e-14 * jnp.trace(hess) * jnp.eye(4, dtype=dtype)
        dx = cholesky_solve(hess, -grad[:, None], 0.0)[:, 0]  # pivot floor: tiny only
        du, dt = dx[:3], dx[3]
        ds = Q @ du - dt
        a_lin = jnp.min(jnp.where(mask & (ds < 0), -sl / jnp.where(ds < 0, ds, -1.0), jnp.inf))
        a2, a1, a0 = jnp.sum(du * du), jnp.sum(u * du), jnp.sum(u * u) - 1.0
        a_ball = jnp.where(a2 > 0, (-a1 + jnp.sqrt(jnp.maximum(a1 * a1 - a2 * a0, 0.0))) / jnp.where(a2 > 0, a2, 1.0), jnp.inf)
        a0_ = jnp.minimum(1.0, 0.95 * jnp.minimum(a_lin, a_ball))
        alphas = a0_ * (0.5 ** jnp.arange(8, dtype=dtype))
        alphas = jnp.concatenate([alphas, jnp.zeros(1, dtype)])
        vals = jax.vmap(lambda al: phi(u + al * du, t + al * dt, mu))(alphas)
        al = alphas[jnp.argmin(vals)]
        return (u + al * du, t + al * dt), None

    u0 = jnp.zeros(3, dtype)
    t0 = jnp.min(jnp.where(mask, P, big)) - 1.0
    mus = jnp.asarray(shrink, dtype) ** jnp.repeat(jnp.arange(n_outer, dtype=dtype), n_inner)
    (u, t), _ = jax.lax.scan(newton, (u0, t0), mus)
    mu_end = mus[-1]
    sl = jnp.where(mask, slacks(u, t), 1.0)
    lam = maskf * mu_end / sl
    lam = lam / jnp.maximum(jnp.sum(lam), jnp.finfo(dtype).tiny)
    upper = (jnp.sum(lam * P) + jnp.linalg.norm(lam @ Q)) * sc
    lower = jnp.min(jnp.where(mask, P + Q @ u, big)) * sc
    return ShoulderMargin(lower, upper, u * s)
