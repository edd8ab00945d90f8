"""Manipulation workspaces: the body positions (and orientations) at which a fixed stance can
still apply a task wrench, on a grid or by Monte-Carlo sampling, batched in JAX.

A pose (p, q) is in the workspace of a stance (site s_i per boom, tension bound u_i) for the task
wrench w when
  - wrench:  w is in the stance's wrench space at (p, q): the zonotope {G t : 0 <= t <= u} for
    cables (exact facet test), plus the shoulder-torque ball |tau| <= n_booms * shoulder_moment
    for booms (certified convex test, ``rbmc.wrench.shoulder``);
  - cone:    every boom direction lies in its cone at the displaced pose (optional);
  - reach:   every boom is at most ``max_reach`` long (optional; the original defines 20 m and
    never uses it);
  - cave:    the body box (all 8 corners), or just its centre, is inside the cave cylinder.

The whole grid is one batch, evaluated by a jitted vmap in fixed-size chunks (so one compile
serves every chunk and grid). Booms are evaluated in two passes: the cheap pass decides most
points (inside Z already, or outside a facet slab even with the full torque ball); only the
remaining points go to the barrier solver.
"""

from __future__ import annotations

import dataclasses
import math
import time
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from rbmc._validate import finite_array, flag, integer, number
from rbmc.errors import InputError
from rbmc.models import Cave, Morphology, Robot
from rbmc.precision import full_precision
from rbmc.rotations import quat_to_matrix
from rbmc.wrench import cone_cosines, default_tol, facets, is_degenerate, shoulder_margin, signed_distance, unit_wrenches

IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])
CAVE_CHECKS = ("body", "center", "off")
ORIENTATION_MODES = ("all", "any")


@dataclasses.dataclass(frozen=True)
class WorkspaceOptions:
    """Which tests make a pose part of the workspace.

    Attributes:
      cone: check every boom's cone at the displaced pose (cos angle >= cos half-angle).
      max_reach: longest allowed boom, m; None: no reach limit.
      cave: "body" (all 8 body-box corners inside the cylinder), "center" (body origin only) or
        "off".
      orientation_mode: with several orientations per position, a position counts when the
        wrench is feasible at "all" of them (a constant-orientation-set workspace) or at "any".
      tol: wrench membership tolerance, N (None: 64 eps of the wrench-space size).
      chunk: points per jitted batch (memory knob; one compile per chunk size).
    """

    cone: bool = True
    max_reach: float | None = None
    cave: str = "body"
    orientation_mode: str = "all"
    tol: float | None = None
    chunk: int = 16384

    def __post_init__(self):
        # A public API (experiments and tests build options directly): checked by rbmc._validate's
        # rules, the ones the config schema's [workspace] section uses.
        flag("options.cone", self.cone)
        if self.max_reach is not None:
            object.__setattr__(self, "max_reach", number("options.max_reach", self.max_reach, lo=0.0, lo_open=True))
        if self.cave not in CAVE_CHECKS:
            raise InputError(f"options.cave: {self.cave!r} is not one of {list(CAVE_CHECKS)}")
        if self.orientation_mode not in ORIENTATION_MODES:
            raise InputError(f"options.orientation_mode: {self.orientation_mode!r} is not one of {list(ORIENTATION_MODES)}")
        if self.tol is not None:
            object.__setattr__(self, "tol", number("options.tol", self.tol, lo=0.0))
        object.__setattr__(self, "chunk", integer("options.chunk", self.chunk, lo=1, hi=1 << 22))


@dataclasses.dataclass(frozen=True)
class PointChecks:
    """Per-pose results (numpy), all (n_points,) unless noted.

    feasible: all enabled tests pass. wrench_ok, cone_ok, reach_ok, cave_ok: the single tests.
    margin: lower bound on the wrench margin, N (cables: facet-signed distance of w to the
      boundary of Z, exact inside; booms: the shoulder-assisted margin of ``shoulder_margin``,
      from the cheap pass where that decided the point).
    degenerate: the wrench matrix did not span R^6 (counted as wrench-infeasible).
    undecided: booms only; the certified bounds straddled -tol (classified by their midpoint).
    solved: booms only; points that needed the convex solve.
    """

    feasible: np.ndarray
    wrench_ok: np.ndarray
    cone_ok: np.ndarray
    reach_ok: np.ndarray
    cave_ok: np.ndarray
    margin: np.ndarray
    degenerate: np.ndarray
    undecided: np.ndarray
    solved: np.ndarray


def body_corners(position, quat, body_size):
    """World corners of the body box, m (8, 3); position (3,), quat wxyz (4,), body_size (3,)."""
    signs = jnp.asarray(np.array([[sx, sy, sz] for sx in (1, -1) for sy in (1, -1) for sz in (1, -1)], float), position.dtype)
    local = 0.5 * signs * body_size
    return position + local @ quat_to_matrix(quat).T


def inside_cylinder(points, center, axis, radius, length):
    """True where points (..., 3) are inside the closed cylinder (unit axis), (...,)."""
    rel = points - center
    along = rel @ axis
    radial = rel - along[..., None] * axis
    return (jnp.sum(radial * radial, axis=-1) <= radius * radius) & (jnp.abs(along) <= 0.5 * length)


def _stance_facets(positions, quats, stance):
    """Unit wrenches and wrench-space facets of one stance at a batch of poses (B, 3), (B, 4):
    (facets (batched over B), degenerate (B,), d (B, n, 3), length (B, n)). The facets are built
    for the whole batch at once (``rbmc.wrench.minors`` is slow under ``jax.vmap``)."""
    att, _, _, sites, upper, *_ = stance
    g, d, length = unit_wrenches(att, sites, positions, quats)  # (B, 6, n)
    gen = g * upper[None, :]
    return facets(gen), is_degenerate(gen), d, length


def _pose_kernel(f, degenerate, d, length, position, quat, stance, wrench, shoulder, tol, *, cone, reach, cave):
    """Cheap per-pose tests for one stance (pure JAX, one pose and its facets; vmapped by the caller)."""
    att, axes, cos_half, sites, upper, body_size, c_center, c_axis, c_radius, c_length = stance
    tol_ = default_tol(f) if tol is None else tol
    sd = signed_distance(f, wrench)
    c = f.normals @ wrench
    slack = jnp.minimum(f.hi - c, c - f.lo)
    outer = jnp.min(jnp.where(f.valid, slack + shoulder * jnp.linalg.norm(f.normals[:, 3:], axis=-1), jnp.inf))
    cone_ok = jnp.all(cone_cosines(axes, d, quat) >= cos_half - 1e-12) if cone else jnp.asarray(True)
    reach_ok = jnp.all(length <= reach) if reach is not None else jnp.asarray(True)
    if cave == "body":
        cave_ok = jnp.all(inside_cylinder(body_corners(position, quat, body_size), c_center, c_axis, c_radius, c_length))
    elif cave == "center":
        cave_ok = inside_cylinder(position, c_center, c_axis, c_radius, c_length)
    else:
        cave_ok = jnp.asarray(True)
    return sd, outer, degenerate, cone_ok, reach_ok, cave_ok, tol_


@partial(jax.jit, static_argnames=("cone", "reach", "cave"))
@full_precision
def _pose_batch(positions, quats, stance, wrench, shoulder, tol, *, cone, reach, cave):
    f, degenerate, d, length = _stance_facets(positions, quats, stance)
    return jax.vmap(lambda *a: _pose_kernel(*a, stance, wrench, shoulder, tol, cone=cone, reach=reach, cave=cave))(
        f, degenerate, d, length, positions, quats)


@jax.jit
@full_precision
def _solve_batch(positions, quats, stance, wrench, shoulder):
    f, _, _, _ = _stance_facets(positions, quats, stance)
    m = jax.vmap(lambda f: shoulder_margin(f, wrench, shoulder))(f)
    return m.lower, m.upper


def _chunked(fn, chunk, positions, quats, *args, **kw):
    """Run fn over fixed-size, zero-padded chunks of (positions, quats); concatenate on host."""
    n = positions.shape[0]
    outs = []
    for start in range(0, n, chunk):
        p = positions[start:start + chunk]
        q = quats[start:start + chunk]
        k = p.shape[0]
        if k < chunk:  # pad with the last row so every call has the compiled shape
            p = np.concatenate([p, np.repeat(p[-1:], chunk - k, axis=0)])
            q = np.concatenate([q, np.repeat(q[-1:], chunk - k, axis=0)])
        res = fn(jnp.asarray(p), jnp.asarray(q), *args, **kw)
        outs.append([np.asarray(r)[:k] for r in res])
    return [np.concatenate(col) for col in zip(*outs)]


def _default_dtype(dtype):
    """float64 unless float32 is asked for: the result never depends on the caller's x64 flag
    (``check_points`` runs inside ``jax.enable_x64`` of its dtype)."""
    return np.dtype(np.float64 if dtype is None else dtype)


def stance_arrays(robot: Robot, cave: Cave, assignment, upper=None, dtype=None):
    """The stance as a tuple of arrays for the kernels (attachments, cone axes, cos half-angle,
    sites (n_booms, 3), upper (n_booms,), body size, cave centre, axis, radius, length)."""
    assignment = np.asarray(assignment)
    if assignment.shape != (robot.n_booms,):
        raise InputError(f"assignment: expected {robot.n_booms} site indices (one per boom), got shape {assignment.shape}")
    if np.any(assignment < 0) or np.any(assignment >= cave.n_sites):
        raise InputError(f"assignment: site indices must be in [0, {cave.n_sites - 1}]")
    if len(set(assignment.tolist())) != assignment.size:
        raise InputError("assignment: a site can hold at most one boom")
    upper = np.full(robot.n_booms, robot.t_max) if upper is None else finite_array("upper", upper, (robot.n_booms,))
    if np.any(upper < 0):
        raise InputError("upper: tension bounds must be >= 0 N")
    dtype = _default_dtype(dtype)
    arrs = (robot.attachments, robot.cone_axes, math.cos(robot.cone_half_angle), cave.positions[assignment], upper,
            robot.body_size, cave.center, cave.axis, cave.radius, cave.length)
    return tuple(jnp.asarray(a, dtype) for a in arrs)


def check_points(robot: Robot, cave: Cave, assignment, positions, quats=None, *, wrench=None, upper=None,
                 options: WorkspaceOptions = WorkspaceOptions(), dtype=None) -> PointChecks:
    """Evaluate every pose (positions[i], quats[i]) for one stance.

    Args:
      robot, cave: the models; ``robot.morphology`` picks the cable or boom wrench space.
      assignment: site index per boom (n_booms,).
      positions: body positions, world, m (n_points, 3).
      quats: body orientations wxyz (n_points, 4); default identity.
      wrench: task wrench the booms apply to the body, world, N / Nm (6,); default
        ``robot.weight_wrench`` (hold the body against gravity).
      upper: tension bound per boom, N (n_booms,); default robot.t_max.
      dtype: float64 (default) or float32.
    Returns:
      PointChecks.
    """
    dtype = _default_dtype(dtype)
    with jax.enable_x64(dtype == np.float64):
        return _check_points(robot, cave, assignment, positions, quats, wrench, upper, options, dtype)


def _check_points(robot, cave, assignment, positions, quats, wrench, upper, options, dtype) -> PointChecks:
    positions = finite_array("positions", positions, (None, 3))
    n = positions.shape[0]
    quats = np.tile(IDENTITY, (n, 1)) if quats is None else finite_array("quats", quats, (n, 4))
    wrench = robot.weight_wrench if wrench is None else finite_array("wrench", wrench, (6,))
    stance = stance_arrays(robot, cave, assignment, upper, dtype)
    shoulder = robot.total_shoulder()
    w = jnp.asarray(wrench, dtype)
    tol = None if options.tol is None else jnp.asarray(options.tol, dtype)
    chunk = min(options.chunk, -(-max(n, 1) // 1024) * 1024)  # one compile per grid size
    sd, outer, deg, cone_ok, reach_ok, cave_ok, tol_arr = _chunked(
        _pose_batch, chunk, positions.astype(dtype), quats.astype(dtype), stance, w, jnp.asarray(shoulder, dtype), tol,
        cone=options.cone, reach=options.max_reach, cave=options.cave)
    inside = (sd >= -tol_arr) & ~deg
    margin = sd.copy()
    undecided = np.zeros(n, bool)
    solved = np.zeros(n, bool)
    if robot.morphology is Morphology.BOOM and shoulder > 0:
        # Only the points that the cheap tests leave open, and that pass the other tests, are solved.
        todo = np.where(~inside & ~deg & (outer >= -tol_arr) & cone_ok & reach_ok & cave_ok)[0]
        margin = np.where(inside, sd, outer)  # outer < -tol certifies "outside"
        if todo.size:
            bucket = min(options.chunk, max(256, 1 << (int(todo.size) - 1).bit_length()))  # few compiled sizes
            lo, up = _chunked(_solve_batch, bucket, positions[todo].astype(dtype),
                              quats[todo].astype(dtype), stance, w, jnp.asarray(shoulder, dtype))
            t = tol_arr[todo]
            und = (lo < -t) & (up >= -t)
            ok = (lo >= -t) | (und & (0.5 * (lo + up) >= -t))
            inside[todo] = ok
            margin[todo] = lo
            undecided[todo] = und
            solved[todo] = True
    feasible = inside & cone_ok & reach_ok & cave_ok
    return PointChecks(feasible, inside, cone_ok, reach_ok, cave_ok, margin, deg, undecided, solved)


# --------------------------------------------------------------------------- grids and volumes
def grid_points(limits, spacing):
    """Regular grid over a box: per axis lo, lo + h, ... up to hi (inclusive to 1e-9 h).

    Args:
      limits: [[x_lo, x_hi], [y_lo, y_hi], [z_lo, z_hi]], m.
      spacing: grid step h > 0, m.
    Returns:
      points (nx * ny * nz, 3) in C order over (x, y, z), and shape (nx, ny, nz).
    """
    lim = finite_array("grid.limits", limits, (3, 2))
    if np.any(lim[:, 1] < lim[:, 0]):
        raise InputError("grid.limits: each axis needs lo <= hi")
    h = number("grid.spacing", spacing, lo=0.0, lo_open=True)
    axes = [lo + h * np.arange(int(math.floor((hi - lo) / h + 1e-9)) + 1) for lo, hi in lim]
    shape = tuple(len(a) for a in axes)
    if math.prod(shape) > 50_000_000:
        raise InputError(f"grid.spacing: {h} m gives {math.prod(shape)} points (> 5e7); use a coarser grid")
    pts = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    return pts, shape


def _neighbour_any(mask):
    """Dilate a 3-D boolean grid by its 6-neighbourhood."""
    out = mask.copy()
    for ax in range(3):
        for s in (1, -1):
            shifted = np.roll(mask, s, axis=ax)
            idx = [slice(None)] * 3
            idx[ax] = 0 if s == 1 else -1
            shifted[tuple(idx)] = False
            out |= shifted
    return out


def grid_volume(mask, spacing):
    """Volume of a 3-D feasibility grid, m^3, with a boundary-cell resolution estimate.

    Each grid point owns the h^3 cell around it, clipped to the grid box (a point on a face of
    the box owns half a cell, on an edge a quarter, ...), so that volumes over the same box are
    comparable between spacings and with Monte Carlo. 'inner' keeps the feasible cells whose 6
    neighbours are all feasible; 'outer' adds the infeasible cells next to a feasible one;
    error = (outer - inner) / 2 is a resolution estimate, not a bound.
    Returns dict(volume, error, inner, outer, count, touches_grid_edge)."""
    m = np.asarray(mask, bool)
    h3 = float(spacing) ** 3
    weight = np.ones(m.shape)
    edge = np.zeros_like(m)
    for ax in range(3):
        for end in (0, -1):
            idx = [slice(None)] * 3
            idx[ax] = end
            weight[tuple(idx)] *= 0.5
            edge[tuple(idx)] = True
    inner = m & ~_neighbour_any(~m)
    outer = _neighbour_any(m)
    vol = lambda x: float(np.sum(weight * x) * h3)  # noqa: E731
    v_in, v_out = vol(inner), vol(outer)
    return {
        "volume": vol(m), "error": 0.5 * (v_out - v_in), "inner": v_in, "outer": v_out, "count": int(m.sum()),
        "touches_grid_edge": bool(np.any(m & edge)),
    }


@dataclasses.dataclass(frozen=True)
class Workspace:
    """A workspace on a grid.

    points: grid positions, m (n_points, 3); shape: (nx, ny, nz); spacing: m.
    feasible: (n_points,) bool (combined over orientations); checks: PointChecks over the
    (n_points * n_quats) poses, position-major. volume: ``grid_volume`` dict. seconds: wall time.
    """

    points: np.ndarray
    shape: tuple
    spacing: float
    feasible: np.ndarray
    checks: PointChecks
    volume: dict
    seconds: float


def _combine(flags, n_points, n_q, mode):
    f = flags.reshape(n_points, n_q)
    return f.all(axis=1) if mode == "all" else f.any(axis=1)


def workspace(robot: Robot, cave: Cave, assignment, *, limits, spacing, quats=None, wrench=None, upper=None,
              options: WorkspaceOptions = WorkspaceOptions(), dtype=None) -> Workspace:
    """The manipulation workspace of one stance on a grid (see the module docstring).

    Args:
      limits, spacing: the grid (``grid_points``).
      quats: orientations tested at every position, wxyz (n_quats, 4); default identity only.
      robot, cave, assignment, wrench, upper, options: as ``check_points``.
    """
    t0 = time.perf_counter()
    pts, shape = grid_points(limits, spacing)
    qs = IDENTITY[None, :] if quats is None else finite_array("quats", quats, (None, 4))
    n_q = qs.shape[0]
    poses_p = np.repeat(pts, n_q, axis=0)
    poses_q = np.tile(qs, (pts.shape[0], 1))
    chk = check_points(robot, cave, assignment, poses_p, poses_q, wrench=wrench, upper=upper, options=options, dtype=dtype)
    feas = _combine(chk.feasible, pts.shape[0], n_q, options.orientation_mode)
    vol = grid_volume(feas.reshape(shape), spacing)
    return Workspace(pts, shape, float(spacing), feas, chk, vol, time.perf_counter() - t0)


def sample_volume(robot: Robot, cave: Cave, assignment, *, limits, n_samples: int, seed: int, quats=None, wrench=None,
                  upper=None, options: WorkspaceOptions = WorkspaceOptions(), dtype=None) -> dict:
    """Monte-Carlo workspace volume: uniform positions in the box ``limits`` (seeded).

    Returns dict(volume, stderr, n_samples, fraction), m^3; stderr = box * sqrt(f (1 - f) / n)."""
    lim = finite_array("grid.limits", limits, (3, 2))
    n = integer("n_samples", n_samples, lo=1)
    rng = np.random.default_rng(integer("seed", seed, lo=0))
    pts = lim[:, 0] + (lim[:, 1] - lim[:, 0]) * rng.random((n, 3))
    qs = IDENTITY[None, :] if quats is None else finite_array("quats", quats, (None, 4))
    n_q = qs.shape[0]
    chk = check_points(robot, cave, assignment, np.repeat(pts, n_q, axis=0), np.tile(qs, (n, 1)), wrench=wrench,
                       upper=upper, options=options, dtype=dtype)
    feas = _combine(chk.feasible, n, n_q, options.orientation_mode)
    box = float(np.prod(lim[:, 1] - lim[:, 0]))
    frac = float(feas.mean())
    return {"volume": box * frac, "stderr": box * math.sqrt(max(frac * (1 - frac), 0.0) / n), "n_samples": n, "fraction": frac}
