"""Caves: grasp sites on the wall of a cylinder, each with its limit-surface parameters."""

from __future__ import annotations

import dataclasses
import json
import math
import os

import numpy as np
from scipy.stats import qmc

from rbmc._validate import bounded, directions, integer, number, positions, quantity
from rbmc.errors import InputError

SITE_FIELDS = ("position", "normal", "normal_force", "transverse_force", "normal_stdev", "transverse_stdev")


@dataclasses.dataclass(frozen=True)
class StrengthPriors:
    """Normal priors (mean, stdev) of the per-site limit-surface parameters, N (original code's
    defaults). Draws below zero are redrawn; then Ft <- min(Fn, Ft) and st <- max(sn, st)."""

    normal_force: tuple[float, float] = (40.0, 3.0)
    normal_stdev: tuple[float, float] = (3.0, 1.0)
    transverse_force: tuple[float, float] = (20.0, 5.0)
    transverse_stdev: tuple[float, float] = (5.0, 1.0)

    def __post_init__(self):
        for f in dataclasses.fields(self):
            if not isinstance(getattr(self, f.name), (tuple, list)) or len(getattr(self, f.name)) != 2:
                raise InputError(f"cave.priors.{f.name}: expected (mean, stdev)")
            mean, std = getattr(self, f.name)
            quantity(f"cave.priors.{f.name}[0] (mean)", mean, "prior_mean", unit="N")
            quantity(f"cave.priors.{f.name}[1] (stdev)", std, "prior_stdev", unit="N")


@dataclasses.dataclass(frozen=True)
class Cave:
    """A cylindrical cave and its grasp sites.

    Attributes:
      positions: site positions, world frame, m (n_sites, 3).
      normals: unit site normals pointing into the cave (n_sites, 3).
      normal_force: mean pull-out force along the normal Fn, N (n_sites,).
      transverse_force: mean pull-out force transverse to the normal Ft, N (n_sites,).
      normal_stdev: stdev of the pull-out force along the normal sn, N (n_sites,).
      transverse_stdev: stdev transverse to the normal st, N (n_sites,).
      radius, length: cylinder radius and length, m.
      center: cylinder centre, m (3,).
      axis: unit cylinder axis (3,).
    """

    positions: np.ndarray
    normals: np.ndarray
    normal_force: np.ndarray
    transverse_force: np.ndarray
    normal_stdev: np.ndarray
    transverse_stdev: np.ndarray
    radius: float = 10.0
    length: float = 40.0
    center: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(3))
    axis: np.ndarray = dataclasses.field(default_factory=lambda: np.array([1.0, 0.0, 0.0]))

    def __post_init__(self):
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731
        pos = positions("cave.positions", self.positions, "a cave needs at least 1 grasp site, got 0")
        set_("positions", pos)
        n = pos.shape[0]
        set_("normals", directions("cave.normals", self.normals, (n, 3)))
        for name in ("normal_force", "transverse_force", "normal_stdev", "transverse_stdev"):
            set_(name, bounded(f"cave.{name}", getattr(self, name), (n,), "force", unit="N"))
        _, counts = np.unique(np.round(pos, 9), axis=0, return_counts=True)
        if np.any(counts > 1):
            raise InputError("cave.positions: duplicate grasp sites (two sites at the same position)")
        set_("radius", quantity("cave.radius", self.radius, "size", lo_open=True, unit="m"))
        set_("length", quantity("cave.length", self.length, "size", lo_open=True, unit="m"))
        set_("center", bounded("cave.center", self.center, (3,), "length", unit="m"))
        set_("axis", directions("cave.axis", self.axis, (3,)))

    @property
    def n_sites(self) -> int:
        return int(self.positions.shape[0])

    # ---------------------------------------------------------------------- files
    def to_sites(self) -> list[dict]:
        """The sites as a JSON-ready list of dicts (the sites-file format)."""
        return [
            {
                "position": self.positions[j].tolist(),
                "normal": self.normals[j].tolist(),
                "normal_force": float(self.normal_force[j]),
                "transverse_force": float(self.transverse_force[j]),
                "normal_stdev": float(self.normal_stdev[j]),
                "transverse_stdev": float(self.transverse_stdev[j]),
            }
            for j in range(self.n_sites)
        ]

    @classmethod
    def from_sites(cls, sites, *, radius: float = 10.0, length: float = 40.0, center=(0.0, 0.0, 0.0),
                   axis=(1.0, 0.0, 0.0), source: str = "sites") -> "Cave":
        """Build a cave from a list of site dicts (see ``SITE_FIELDS``); errors name the site index."""
        if not isinstance(sites, list):
            raise InputError(f"{source}: expected a JSON list of sites, got {type(sites).__name__}")
        if not sites:
            raise InputError(f"{source}: the sites list is empty (a cave needs at least 1 site)")
        cols = {k: [] for k in SITE_FIELDS}
        for j, site in enumerate(sites):
            if not isinstance(site, dict):
                raise InputError(f"{source}[{j}]: expected an object with fields {list(SITE_FIELDS)}")
            unknown = sorted(set(site) - set(SITE_FIELDS))
            if unknown:
                raise InputError(f"{source}[{j}]: unknown field(s) {unknown}; allowed: {list(SITE_FIELDS)}")
            for k in SITE_FIELDS:
                if k not in site:
                    raise InputError(f"{source}[{j}].{k}: missing")
                field = f"{source}[{j}].{k}"
                if k == "position":
                    val = bounded(field, site[k], (3,), "length", unit="m")
                elif k == "normal":
                    val = directions(field, site[k], (3,))
                else:
                    val = quantity(field, site[k], "force", unit="N")
                cols[k].append(val)
        return cls(
            positions=np.stack(cols["position"]), normals=np.stack(cols["normal"]),
            normal_force=np.array(cols["normal_force"]), transverse_force=np.array(cols["transverse_force"]),
            normal_stdev=np.array(cols["normal_stdev"]), transverse_stdev=np.array(cols["transverse_stdev"]),
            radius=radius, length=length, center=np.asarray(center, float), axis=np.asarray(axis, float),
        )

    @classmethod
    def load(cls, path: str | os.PathLike, **kwargs) -> "Cave":
        """Load a sites file (JSON list of sites); a missing, undecodable or malformed file is an
        InputError naming the path (other I/O errors, e.g. permission denied, are OSErrors)."""
        p = os.fspath(path)
        try:
            with open(p, "rb") as f:
                text = f.read()
        except FileNotFoundError:
            raise InputError(f"sites file {p!r}: no such file") from None
        except IsADirectoryError:
            raise InputError(f"sites file {p!r}: is a directory, expected a JSON file") from None
        sites = _decode_json(text, f"sites file {p!r}")
        return cls.from_sites(sites, source=f"sites file {p!r}", **kwargs)

    def save(self, path: str | os.PathLike) -> None:
        with open(path, "w") as f:
            json.dump(self.to_sites(), f, indent=1)


def _decode_json(data: bytes, source: str):
    """Parse JSON text; every decode failure (bad UTF-8, syntax, numbers beyond float64 such as
    10**400 or 1e400, nesting too deep for the parser) is an InputError naming ``source``."""
    def big_int(text: str):
        x = int(text)
        if abs(x) > 2**1023:
            raise InputError(f"{source}: number {text[:20]}{'...' if len(text) > 20 else ''} is too large for float64")
        return x

    def big_float(text: str):
        x = float(text)
        if not math.isfinite(x):
            raise InputError(f"{source}: number {text[:20]} is not finite in float64")
        return x

    try:
        return json.loads(data.decode("utf-8"), parse_int=big_int, parse_float=big_float,
                          parse_constant=lambda c: big_float(c))
    except UnicodeDecodeError as e:
        raise InputError(f"{source}: not UTF-8 text (byte {e.start})") from None
    except json.JSONDecodeError as e:
        raise InputError(f"{source}: not valid JSON ({e.msg} at line {e.lineno})") from None
    except RecursionError:
        raise InputError(f"{source}: JSON nested too deeply") from None
    except ValueError as e:  # int() of more digits than Python converts (sys.get_int_max_str_digits)
        if isinstance(e, InputError):
            raise
        raise InputError(f"{source}: a number has too many digits") from None


def _frame_from_axis(axis: np.ndarray) -> np.ndarray:
    """Rotation (3, 3) taking the cylinder frame's z onto ``axis``. For (1, 0, 0) this is R_y(90 deg)
    as in the original code, so seeded caves reproduce its sites."""
    z = axis / np.linalg.norm(axis)
    if np.allclose(z, [1.0, 0.0, 0.0]):
        return np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=1)


def _positive_normal(rng: np.random.Generator, mean: float, std: float, n: int, name: str) -> np.ndarray:
    """n draws of N(mean, std); negative draws are redrawn (up to 100 rounds), as in the original."""
    x = rng.normal(mean, std, n)
    for _ in range(100):
        bad = x < 0
        if not bad.any():
            return x
        x[bad] = rng.normal(mean, std, int(bad.sum()))
    raise InputError(f"cave.priors.{name}: could not draw positive values (mean {mean}, stdev {std})")


def sample_cave(n_sites: int = 20, seed: int = 0, *, radius: float = 10.0, length: float = 40.0,
                center=(0.0, 0.0, 0.0), axis=(1.0, 0.0, 0.0), normal_noise: float = 0.15,
                priors: StrengthPriors = StrengthPriors()) -> Cave:
    """Sample a cave as the original code does (same random stream, so seed 0 reproduces its sites).

    Positions: scrambled Halton points (theta, axial) on the cylinder wall. Normals: the inward
    radial direction with per-component von Mises noise of concentration 1/normal_noise^2 (the
    original's model), renormalised. Unlike the original, the inward direction is taken about the
    actual cylinder axis through ``center`` (the original always used the origin).
    """
    n_sites = integer("cave.sites", n_sites, lo=1)
    seed = integer("cave.seed", seed, lo=0)
    radius = quantity("cave.radius", radius, "size", lo_open=True, unit="m")
    length = quantity("cave.length", length, "size", lo_open=True, unit="m")
    normal_noise = number("cave.normal_noise", normal_noise, lo=1e-6, hi=10.0)
    center = bounded("cave.center", center, (3,), "length", unit="m")
    axis = directions("cave.axis", axis, (3,))
    rng = np.random.default_rng(seed)
    u = qmc.Halton(d=2, scramble=True, seed=rng).random(n_sites)
    theta = 2.0 * math.pi * u[:, 0]
    a = length * (u[:, 1] - 0.5)
    local = np.stack([radius * np.cos(theta), radius * np.sin(theta), a], axis=1)
    rot = _frame_from_axis(axis)
    pos = local @ rot.T + center
    ax = axis / np.linalg.norm(axis)
    rel = pos - center
    radial = rel - np.outer(rel @ ax, ax)
    inward = -radial / np.linalg.norm(radial, axis=1, keepdims=True)
    normals = rng.vonmises(inward, 1.0 / normal_noise**2)
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    fn = _positive_normal(rng, *priors.normal_force, n_sites, "normal_force")
    sn = _positive_normal(rng, *priors.normal_stdev, n_sites, "normal_stdev")
    ft = _positive_normal(rng, *priors.transverse_force, n_sites, "transverse_force")
    st = _positive_normal(rng, *priors.transverse_stdev, n_sites, "transverse_stdev")
    ft = np.minimum(fn, ft)
    st = np.maximum(sn, st)
    # Degenerate zero draws would make the limit surface undefined; nudge them to a tiny positive.
    tiny = 1e-6
    return Cave(positions=pos, normals=normals, normal_force=np.maximum(fn, tiny),
                transverse_force=np.maximum(ft, tiny), normal_stdev=np.maximum(sn, tiny),
                transverse_stdev=np.maximum(st, tiny), radius=radius, length=length, center=center, axis=ax)
