"""Host-side input validation shared by the models: one clear ValueError naming the field."""

from __future__ import annotations

import math
from typing import Any

import numpy as np


def finite_array(name: str, value: Any, shape: tuple[int | None, ...] | None = None) -> np.ndarray:
    """Return ``value`` as a read-only float64 array; raise ValueError naming ``name`` if it is
    not numeric, not finite, or not of ``shape`` (None entries match any size)."""
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected an array of numbers, got {value!r}") from None
    if shape is not None:
        ok = arr.ndim == len(shape) and all(s is None or s == d for s, d in zip(shape, arr.shape))
        if not ok:
            want = "(" + ", ".join("n" if s is None else str(s) for s in shape) + ")"
            raise ValueError(f"{name}: expected shape {want}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: must be finite (no NaN or Inf)")
    arr.setflags(write=False)
    return arr


def number(name: str, value: Any, *, lo: float | None = None, hi: float | None = None,
           lo_open: bool = False, hi_open: bool = False) -> float:
    """Return ``value`` as a finite float inside the given range, else ValueError naming the field."""
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected a number, got {value!r}") from None
    lo_s = "(" if lo_open else "["
    hi_s = ")" if hi_open else "]"
    rng = f"{lo_s}{'-inf' if lo is None else lo}, {'inf' if hi is None else hi}{hi_s}"
    if not math.isfinite(x):
        raise ValueError(f"{name}: must be finite, got {x}; allowed range {rng}")
    if lo is not None and (x < lo or (lo_open and x == lo)):
        raise ValueError(f"{name}: {x} is outside the allowed range {rng}")
    if hi is not None and (x > hi or (hi_open and x == hi)):
        raise ValueError(f"{name}: {x} is outside the allowed range {rng}")
    return x


def integer(name: str, value: Any, *, lo: int | None = None, hi: int | None = None) -> int:
    """Return ``value`` as an int inside [lo, hi], else ValueError naming the field."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name}: expected an integer, got {value!r}")
    x = int(value)
    if (lo is not None and x < lo) or (hi is not None and x > hi):
        raise ValueError(f"{name}: {x} is outside the allowed range [{lo}, {'inf' if hi is None else hi}]")
    return x
