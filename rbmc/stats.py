"""Binomial statistics shared by every layer (base module: imports nothing from rbmc).

``wilson`` is the one Wilson score interval of the package: the results summaries, the dashboard,
the physics outcomes and the robust stance selection (``rbmc.plan.stance.halving``) all use it.
"""

from __future__ import annotations

import math
from statistics import NormalDist

#: two-sided 95 % normal quantile
Z95 = 1.959963984540054


def wilson(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """95 % Wilson score interval of a binomial proportion k / n; (0, 1) when n = 0.
    ``z``: the normal quantile (another level: ``z_two_sided(confidence)``)."""
    if n == 0:
        return (0.0, 1.0)
    p = k / n
    denom = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denom
    return (max(0.0, centre - half), min(1.0, centre + half))


def z_two_sided(confidence: float) -> float:
    """Normal quantile z with P(|N(0, 1)| <= z) = confidence, confidence in (0, 1)."""
    return NormalDist().inv_cdf(0.5 + 0.5 * confidence)
