"""Exact log Phi (log of the standard normal CDF) with stable first and second derivatives.

The tension objective (paper eq. 10) is sum_i log Phi(x_i), x_i = (mu_i - t_i) / sigma_i. Its
Newton steps need d/dx log Phi = lambda(x) = phi(x)/Phi(x) (the inverse Mills ratio) and
d2/dx2 log Phi = -lambda(x) (x + lambda(x)). Autodiff of ``log_ndtr`` differentiates through
its piecewise series and loses all accuracy (or returns NaN) in the far left tail, and the direct
formula ``x + lambda`` cancels catastrophically there (both terms ~ -x). We therefore compute

- lambda(x) = sqrt(2/pi) / erfcx(-x/sqrt(2)) for x < 0 (no under/overflow for any x), and
  phi(x)/Phi(x) for x >= 0 (Phi >= 1/2);
- x + lambda(x) for x < -6 from Laplace's continued fraction of the Mills ratio,
  lambda(-z) = z + c(z), c(z) = 1/(z + 2/(z + 3/(z + ...))), 20 terms (relative error < 1e-15
  for z >= 6, checked against mpmath in the tests); elsewhere directly (cancellation <= 36 eps).

``log_ndtr`` and ``inverse_mills`` carry custom JVPs built from these, so jax.grad / jax.hessian of
``log_ndtr`` are stable too. Inputs below ``-sqrt(finfo.max) / 4`` are clamped there (x^2 would
overflow); that is ~1e153 in float64 and ~5e18 in float32, far beyond any physical tension.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from jax.scipy.special import erfcx
from jax.scipy.special import log_ndtr as _jax_log_ndtr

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
    """(lambda(x), x + lambda(x)), both stable for all finite x."""
    x = _clamp(x)
    neg = x < 0
    # Safe arguments for each branch so that the unselected branch never overflows.
    x_neg = jnp.where(neg, x, -1.0)
    x_pos = jnp.where(neg, 1.0, x)
    lam_neg = _SQRT_2_OVER_PI / erfcx(-x_neg / math.sqrt(2.0))
    lam_pos = jnp.exp(-0.5 * x_pos * x_pos - _LOG_SQRT_2PI - _jax_log_ndtr(x_pos))
    lam = jnp.where(neg, lam_neg, lam_pos)
    z = jnp.where(x < -_CF_SWITCH, -x, _CF_SWITCH + 1.0)
    c = _cf_tail(z)
    far = x < -_CF_SWITCH
    lam = jnp.where(far, z + c, lam)
    xplus = jnp.where(far, c, x + lam)
    return lam, xplus


@jax.custom_jvp
def inverse_mills(x):
    """lambda(x) = phi(x) / Phi(x) = d/dx log Phi(x); elementwise, any float dtype."""
    return _mills_and_xplus(_as_float(x))[0]


@inverse_mills.defjvp
def _inverse_mills_jvp(primals, tangents):
    (x,), (dx,) = primals, tangents
    lam, xplus = _mills_and_xplus(_as_float(x))
    return lam, -lam * xplus * dx


@jax.custom_jvp
def log_ndtr(x):
    """Exact log Phi(x), elementwise; derivative lambda(x) = phi/Phi via a custom JVP.

    Values come from ``jax.scipy.special.log_ndtr`` (asymptotic series in the far tail, no
    -inf for finite x after clamping); derivatives of any order are stable (see module doc).
    """
    x = _as_float(x)
    return _jax_log_ndtr(_clamp(x))


@log_ndtr.defjvp
def _log_ndtr_jvp(primals, tangents):
    (x,), (dx,) = primals, tangents
    return log_ndtr(x), inverse_mills(x) * dx


def log_ndtr_derivatives(x):
    """(log Phi(x), d/dx, d2/dx2) elementwise, with d2 = -lambda (x + lambda) <= 0."""
    x = _as_float(x)
    lam, xplus = _mills_and_xplus(x)
    return _jax_log_ndtr(_clamp(x)), lam, -lam * xplus
