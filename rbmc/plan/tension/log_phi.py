"""Exact log Phi (log of the standard normal CDF) with stable first and second derivatives.

The tension objective (paper eq. 10) is sum_i log Phi(x_i), x_i = (mu_i - t_i) / sigma_i. Its
Newton steps need d/dx log Phi = lambda(x) = phi(x)/Phi(x) (the inverse Mills ratio) and
d2/dx2 log Phi = -lambda(x) (x + lambda(x)). Autodiff of ``log_ndtr`` differentiates through
its piecewise series and loses all accuracy (or returns NaN) in the far left tail, and the direct
formula ``x + lambda`` cancels catastrophically there (both terms ~ -x). We therefore compute

- lambda(x) = sqrt(2/pi) / erfcx(-x/sqrt(2)) for x < 0 (no under/overflow for any x), and
  phi(x)/Phi(x) for x >= 0 (Phi >= 1/2);
- x + lambda(x) for x < -6 from Laplace's continued fraction of the Mills ratio (also used for
  the value there: jax's erfcx returns 0 on narrow bands of large arguments),
  lambda(-z) = z + c(z), c(z) = 1/(z + 2/(z + 3/(z + ...))), 20 terms (relative error < 1e-15
  for z >= 6, checked against mpmath in the tests); elsewhere directly (cancellation <= 36 eps).

``log_ndtr`` (value from erfcx: log(erfcx(-x/sqrt 2)/2) - x^2/2 for x < 0) and ``inverse_mills`` carry custom JVPs built from these, so jax.grad / jax.hessian of
``log_ndtr`` are stable too. Inputs below ``-sqrt(finfo.max) / 4`` are clamped there (x^2 would
overflow); that is ~1e153 in float64 and ~5e18 in float32, far beyond any physical tension.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from jax.scipy.special import erfcx

_SQRT_2_OVER_PI = math.sqrt(2.0 / math.pi)
_LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)
_CF_SWITCH = 6.0  # use the continued fraction for x < -6 (z = -x > 6)
_CF_TERMS = 20


def _clamp(x):
    lo = -math.sqrt(float(jnp.finfo(x.dtype).max)) / 4.0
    return jnp.maximum(x, lo)


def _as_float(x):
    x = jnp.asarray(x)
    if not jnp.issubdtype(x.dtype, jnp.floating):
        x = x.astype(jnp.result_type(float))
    return x


def _cf_tail(z):
    """c(z) = lambda(-z) - z for z >= 6, by Laplace's continued fraction (bottom-up)."""
    acc = jnp.zeros_like(z)
    for k in range(_CF_TERMS, 1, -1):
        acc = k / (z + acc)
    return 1.0 / (z + acc)


def _mills_and_xplus(x):
    """(lambda(x), x + lambda(x)), both stable for all finite x; one erfcx and one exp.

    With y = |x|/sqrt(2) and E = erfcx(y): lambda = sqrt(2/pi) / E for x < 0, and for x >= 0
    lambda = phi(x) / (1 - E exp(-x^2/2) / 2) (Phi = 1 - erfc(y)/2 >= 1/2, no cancellation).
    """
    x = _clamp(x)
    neg = x < 0
    E = erfcx(jnp.abs(x) / math.sqrt(2.0))
    g = jnp.exp(-0.5 * x * x)
    lam_neg = _SQRT_2_OVER_PI / E
    lam_pos = g * (1.0 / math.sqrt(2.0 * math.pi)) / (1.0 - 0.5 * E * g)
    lam = jnp.where(neg, lam_neg, lam_pos)
    far = x < -_CF_SWITCH
    z = jnp.where(far, -x, _CF_SWITCH + 1.0)
    c = _cf_tail(z)
    lam = jnp.where(far, z + c, lam)
    xplus = jnp.where(far, c, x + lam)
    return lam, xplus


def mills_and_xplus(x):
    """(lambda(x), x + lambda(x)) elementwise: d/dx log Phi and the factor of its 2nd derivative,
    d2/dx2 log Phi = -lambda (x + lambda)."""
    return _mills_and_xplus(_as_float(x))


@jax.custom_jvp
def inverse_mills(x):
    """lambda(x) = phi(x) / Phi(x) = d/dx log Phi(x); elementwise, any float dtype."""
    return _mills_and_xplus(_as_float(x))[0]


@inverse_mills.defjvp
def _inverse_mills_jvp(primals, tangents):
    (x,), (dx,) = primals, tangents
    lam, xplus = _mills_and_xplus(_as_float(x))
    return lam, -lam * xplus * dx


def _log_ndtr(x):
    # x < 0: Phi = erfcx(y) exp(-y^2) / 2 with y = -x/sqrt(2): log Phi = log(erfcx(y)/2) - x^2/2,
    # exact to rounding for every x < 0 (jax's log_ndtr is ~1e-11 relative off near x = -20).
    # x >= 0: log Phi = log1p(-erfc(x/sqrt 2)/2), no cancellation since Phi >= 1/2.
    x = _clamp(x)
    E = erfcx(jnp.abs(x) / math.sqrt(2.0))
    # Far tail: erfcx(z / sqrt 2) = sqrt(2/pi) / lambda(-z) from the continued fraction, because
    # jax.scipy.special.erfcx returns 0 on bands of its argument (measured, jax 0.10: 26.54-26.64
    # in float64, 9.19-9.42 in float32), which made log Phi -inf at x ~ -37.6 (float64).
    far = x < -_CF_SWITCH
    z = jnp.where(far, -x, _CF_SWITCH + 1.0)
    E = jnp.where(far, _SQRT_2_OVER_PI / (z + _cf_tail(z)), E)
    neg = jnp.log(0.5 * E) - 0.5 * x * x
    pos = jnp.log1p(-0.5 * E * jnp.exp(-0.5 * x * x))
    return jnp.where(x < 0, neg, pos)


@jax.custom_jvp
def log_ndtr(x):
    """Exact log Phi(x), elementwise, via erfcx (see `_log_ndtr`); derivative lambda(x) =
    phi/Phi via a custom JVP, so derivatives of any order are stable (see module doc)."""
    return _log_ndtr(_as_float(x))


@log_ndtr.defjvp
def _log_ndtr_jvp(primals, tangents):
    (x,), (dx,) = primals, tangents
    return log_ndtr(x), inverse_mills(x) * dx


def log_ndtr_derivatives(x):
    """(log Phi(x), d/dx, d2/dx2) elementwise, with d2 = -lambda (x + lambda) <= 0."""
    x = _as_float(x)
    lam, xplus = _mills_and_xplus(x)
    return _log_ndtr(x), lam, -lam * xplus
