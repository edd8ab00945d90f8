"""Host-side input validation shared by the whole package: one InputError naming the field.

Every number a user gives (model arguments, sites files, planner options) goes through
``number``, ``integer`` or ``finite_array``; every range, the config schema's included, through
``check_range``; every flag through ``check_flag`` / ``flag`` (one strict bool rule). They reject booleans (``True`` is not 1.0 here),
numeric strings (``"40"``), None and anything else that is not an int/float (numpy numbers and
arrays included), non-finite values, and values outside the field's range.

Documented ranges (``LIMITS``): physical quantities are bounded so that every planner, metric and
sampler stays far from float64 overflow and underflow (squares of positions, products of forces):

==================  ======================  ==========================================
quantity            range                   fields
==================  ======================  ==========================================
length / position   abs(x) <= 1e6 m         site positions, attachments, body size,
                                            cave radius/length/centre, task positions
force (strength)    [1e-6, 1e10] N          site normal/transverse force and stdev,
                                            t_max; priors: mean <= 1e9, stdev <= 1e8
wrench              abs(w) <= 1e12 N, Nm    task wrenches, tension-solver w and mu
moment              [0, 1e9] Nm             shoulder moment
mass                [1e-6, 1e6] kg          body mass, object mass (>= 0)
gravity             [0, 1e3] m/s^2
variance            <= 1e24 (N^2), 1e12 m^2 wrench / position noise; orientation <= 100 rad^2
weights             [1e-6, 1e6]             task polytope sigma
time limit          (0, 1e6] s              planner time limits
direction vectors   finite, non-zero        normals, cone axes, axes, basis, quaternions:
                                            normalised (overflow-free) on input
==================  ======================  ==========================================
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from rbmc.errors import InputError

#: (lo, hi) of each documented quantity (see the module docstring).
LIMITS = {
    "length": (-1e6, 1e6),
    "size": (0.0, 1e6),
    "force": (1e-6, 1e10),
    "prior_mean": (1e-6, 1e9),  # sampled strengths stay below the force limit
    "prior_stdev": (0.0, 1e8),
    "wrench": (-1e12, 1e12),
    "moment": (0.0, 1e9),
    "mass": (1e-6, 1e6),
    "object_mass": (0.0, 1e6),
    "gravity": (0.0, 1e3),
    "force_var": (0.0, 1e24),
    "length_var": (0.0, 1e12),
    "angle_var": (0.0, 1e2),
    "weight": (1e-6, 1e6),
    "time": (0.0, 1e6),
}


def _fmt(x) -> str:
    return f"{x:g}" if isinstance(x, float) else str(x)


def _bad_type(value) -> bool:
    """Is ``value`` (a scalar) something other than a real int/float (bool and str included)?"""
    if isinstance(value, (bool, np.bool_)):
        return True
    return not isinstance(value, (int, float, np.integer, np.floating))


def _check_types(name: str, value: Any) -> None:
    """Raise InputError if any leaf of ``value`` (nested lists/tuples/arrays) is not a real number."""
    if isinstance(value, np.ndarray) or (hasattr(value, "__array__") and not isinstance(value, (list, tuple, str))):
        kind = np.asarray(value).dtype.kind
        if kind not in "iuf":
            raise InputError(f"{name}: expected numbers, got an array of {np.asarray(value).dtype}")
        return
    if isinstance(value, (list, tuple)):
        for v in value:
            _check_types(name, v)
        return
    if _bad_type(value):
        raise InputError(f"{name}: expected a number, got {value!r}"[:300])


def finite_array(name: str, value: Any, shape: tuple[int | None, ...] | None = None, *,
                 lo: float | None = None, hi: float | None = None, lo_open: bool = False,
                 unit: str = "") -> np.ndarray:
    """Return ``value`` as a read-only float64 array; raise InputError naming ``name`` if it is
    not numeric (booleans and strings included), not finite, not of ``shape`` (None entries match
    any size), or has an entry outside [lo, hi] (``lo_open``: (lo, hi])."""
    _check_types(name, value)
    try:
        arr = np.array(value, dtype=np.float64)
    except OverflowError:
        raise InputError(f"{name}: a number is too large for float64") from None
    except (TypeError, ValueError):
        raise InputError(f"{name}: expected an array of numbers, got {value!r}"[:300]) from None
    if shape is not None:
        ok = arr.ndim == len(shape) and all(s is None or s == d for s, d in zip(shape, arr.shape))
        if not ok:
            want = "(" + ", ".join("n" if s is None else str(s) for s in shape) + ")"
            raise InputError(f"{name}: expected shape {want}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name}: must be finite (no NaN or Inf)")
    if arr.size and (lo is not None or hi is not None):
        try:  # the smallest and the largest entry, by the one range rule
            for worst in (float(arr.min()), float(arr.max())):
                check_range(worst, lo=lo, hi=hi, lo_open=lo_open, unit=unit)
        except InputError as e:
            raise InputError(f"{name}: {e}") from None
    arr.setflags(write=False)
    return arr


def bounded(name: str, value: Any, shape, quantity: str, *, unit: str = "", lo_open: bool = False) -> np.ndarray:
    """``finite_array`` with the documented range of ``quantity`` (a key of ``LIMITS``)."""
    lo, hi = LIMITS[quantity]
    return finite_array(name, value, shape, lo=lo, hi=hi, unit=unit, lo_open=lo_open)


def positions(name: str, value: Any, what: str) -> np.ndarray:
    """``bounded`` positions (n, 3), m, with at least one row; ``what`` ends the error message
    when there is none (e.g. "a task needs at least 1 pose")."""
    pos = bounded(name, value, (None, 3), "length", unit="m")
    if pos.shape[0] < 1:
        raise InputError(f"{name}: {what}")
    return pos


def directions(name: str, value: Any, shape: tuple[int | None, ...]) -> np.ndarray:
    """Finite non-zero vectors along the last axis, normalised without overflow or underflow
    (each row is scaled by its largest entry first); read-only float64."""
    arr = finite_array(name, value, shape)
    if arr.size == 0:
        return arr
    m = np.max(np.abs(arr), axis=-1, keepdims=True)
    if np.any(m == 0):
        raise InputError(f"{name}: every vector must be non-zero")
    scaled = arr / m
    out = scaled / np.linalg.norm(scaled, axis=-1, keepdims=True)
    out.setflags(write=False)
    return out


def _range_text(lo, hi, lo_open: bool, hi_open: bool, unit: str) -> str:
    u = f" {unit}" if unit else ""
    return (f"{'(' if lo_open else '['}{'-inf' if lo is None else _fmt(lo)}, "
            f"{'inf' if hi is None else _fmt(hi)}{')' if hi_open else ']'}{u}")


def check_range(value, *, lo=None, hi=None, lo_open: bool = False, hi_open: bool = False, unit: str = ""):
    """THE range rule of rbmc: return ``value`` (a real int or float, already type-checked)
    unchanged if it lies in the range, else InputError "<value> is outside the allowed range
    [lo, hi]" (no field name: callers prefix it; the config schema's loader adds the dotted key).
    Used by ``number``, ``integer`` and every ranged field of rbmc.config.schema."""
    if (lo is not None and (value < lo or (lo_open and value == lo))) or \
            (hi is not None and (value > hi or (hi_open and value == hi))):
        u = f" {unit}" if unit else ""
        shown = f"{value:g}" if isinstance(value, float) else str(value)
        raise InputError(f"{shown}{u} is outside the allowed range {_range_text(lo, hi, lo_open, hi_open, unit)}")
    return value


def check_flag(value) -> bool:
    """THE strict bool rule of rbmc: True/False (Python or numpy bool) only; 1, 0, "true" and None
    are not flags. Returns a Python bool; InputError "expected true or false" (no field name)."""
    if not isinstance(value, (bool, np.bool_)):
        raise InputError(f"expected true or false, got {value!r}"[:300])
    return bool(value)


def flag(name: str, value: Any) -> bool:
    """``check_flag`` with the field name in the error."""
    try:
        return check_flag(value)
    except InputError as e:
        raise InputError(f"{name}: {e}") from None


def number(name: str, value: Any, *, lo: float | None = None, hi: float | None = None,
           lo_open: bool = False, hi_open: bool = False, unit: str = "") -> float:
    """Return ``value`` as a finite float inside the given range, else InputError naming the
    field. Booleans, strings and None are not numbers."""
    rng = _range_text(lo, hi, lo_open, hi_open, unit)
    if _bad_type(value) and not (hasattr(value, "__array__") and np.ndim(value) == 0
                                 and np.asarray(value).dtype.kind in "iuf"):
        raise InputError(f"{name}: expected a number in {rng}, got {value!r}"[:300])
    try:
        x = float(value)
    except OverflowError:
        raise InputError(f"{name}: too large for float64; allowed range {rng}") from None
    if not math.isfinite(x):
        raise InputError(f"{name}: must be finite, got {x}; allowed range {rng}")
    try:
        return check_range(x, lo=lo, hi=hi, lo_open=lo_open, hi_open=hi_open, unit=unit)
    except InputError as e:
        raise InputError(f"{name}: {e}") from None


def quantity(name: str, value: Any, kind: str, *, lo_open: bool = False, unit: str = "") -> float:
    """``number`` with the documented range of ``kind`` (a key of ``LIMITS``)."""
    lo, hi = LIMITS[kind]
    return number(name, value, lo=lo, hi=hi, lo_open=lo_open, unit=unit)


def integer(name: str, value: Any, *, lo: int | None = None, hi: int | None = None) -> int:
    """Return ``value`` as an int inside [lo, hi], else InputError naming the field."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise InputError(f"{name}: expected an integer, got {value!r}"[:300])
    try:
        return check_range(int(value), lo=lo, hi=hi)
    except InputError as e:
        raise InputError(f"{name}: {e}") from None
