"""Tasks: sequences of (pose, wrench) pairs with Gaussian uncertainty, and the task polytope.

A task pose is a body position p (m, world frame) and orientation quaternion q (w, x, y, z),
body -> world. A task wrench w = (force; torque about the body origin), world frame, N and Nm, is
the wrench the booms must apply to the body at that pose (gravity compensation included).
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np

from rbmc._validate import bounded, directions, flag, number, positions, quantity
from rbmc.errors import InputError
from rbmc.models.robot import Robot
from rbmc.rotations import axis_angle_to_quat, quat_multiply
from rbmc.vocab import TaskFamily as TaskFamily


def default_basis() -> np.ndarray:
    """The paper's default task basis +-I6, shape (12, 6)."""
    return np.concatenate([np.eye(6), -np.eye(6)])


@dataclasses.dataclass(frozen=True)
class Task:
    """A manipulation task and its uncertainty model.

    Attributes:
      positions: nominal body positions, world frame, m (n_poses, 3).
      quats: nominal body orientations, wxyz, body -> world (n_poses, 4).
      wrenches: wrench the booms must apply at each pose, world frame, N / Nm (n_poses, 6).
      wrench_var: variance of the additive Gaussian wrench noise per component, N^2 / (Nm)^2 (6,).
      position_var: variance of the position noise per axis, m^2 (3,).
      orientation_var: variance of the rotation-angle noise, rad^2 (random axis, angle ~ N(0, var)).
      basis: task polytope basis wrenches B_k, unit rows (n_basis, 6); default +-I6.
      sigma: task polytope weights sigma_k > 0 (n_basis,).
      orientation_heuristic: apply the paper's lambda = 1 + |sigma_F| |dTheta| / |sigma_tau| to the
        torque part of the task polytope.
      orientation_error: |dTheta|, the expected angular error magnitude, rad. None: derived from
        orientation_var as E|angle| = sqrt(2 var / pi).
      family: which generator made it.
    """

    positions: np.ndarray
    quats: np.ndarray
    wrenches: np.ndarray
    wrench_var: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(6))
    position_var: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(3))
    orientation_var: float = 0.0
    basis: np.ndarray = dataclasses.field(default_factory=default_basis)
    sigma: np.ndarray | None = None
    orientation_heuristic: bool = False
    orientation_error: float | None = None
    family: TaskFamily = TaskFamily.CUSTOM

    def __post_init__(self):
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731
        pos = positions("task.positions", self.positions, "a task needs at least 1 pose")
        n = pos.shape[0]
        set_("positions", pos)
        set_("quats", directions("task.quats", self.quats, (n, 4)))
        set_("wrenches", bounded("task.wrenches", self.wrenches, (n, 6), "wrench", unit="N/Nm"))
        set_("wrench_var", bounded("task.wrench_var", self.wrench_var, (6,), "force_var"))
        set_("position_var", bounded("task.position_var", self.position_var, (3,), "length_var", unit="m^2"))
        set_("orientation_var", quantity("task.orientation_var", self.orientation_var, "angle_var", unit="rad^2"))
        b = directions("task.basis", self.basis, (None, 6))
        if b.shape[0] < 1:
            raise InputError("task.basis: need at least 1 basis wrench")
        set_("basis", b)
        sig = np.ones(b.shape[0]) if self.sigma is None else self.sigma
        set_("sigma", bounded("task.sigma", sig, (b.shape[0],), "weight"))
        if self.orientation_error is not None:
            set_("orientation_error", number("task.orientation_error", self.orientation_error, lo=0.0, hi=math.pi,
                                             unit="rad"))
        flag("task.orientation_heuristic", self.orientation_heuristic)  # the one strict bool rule
        try:
            set_("family", TaskFamily(self.family))
        except ValueError:
            raise InputError(f"task.family: {self.family!r} is not one of {[f.value for f in TaskFamily]}") from None

    @property
    def n_poses(self) -> int:
        return int(self.positions.shape[0])

    @property
    def angular_error(self) -> float:
        """|dTheta| used by the heuristic, rad."""
        if self.orientation_error is not None:
            return self.orientation_error
        return math.sqrt(2.0 * self.orientation_var / math.pi)

    @property
    def torque_scale(self) -> float:
        """The paper's lambda = 1 + |sigma_F| |dTheta| / |sigma_tau| (1 when the heuristic is off).

        |sigma_F| and |sigma_tau| are the norms of the force and torque parts of the task polytope's
        vertices sigma_k B_k (for the +-I6 basis this is the paper's norm of the force and torque
        weights, up to a common factor that cancels)."""
        if not self.orientation_heuristic:
            return 1.0
        v = self.sigma[:, None] * self.basis
        nf, nt = np.linalg.norm(v[:, :3]), np.linalg.norm(v[:, 3:])
        if nt < 1e-12:
            return 1.0
        return 1.0 + nf * self.angular_error / nt

    @property
    def directions(self) -> np.ndarray:
        """Task polytope vertex directions E_k = diag(1, 1, 1, lambda, lambda, lambda) sigma_k B_k
        (n_basis, 6). The stance metric is min_k max{kappa >= 0 : w + kappa E_k in W} (eq. 3, 9:
        with s_k = kappa sigma_k this is min_k s_k / sigma_k)."""
        scale = np.array([1.0, 1.0, 1.0] + [self.torque_scale] * 3)
        return self.sigma[:, None] * self.basis * scale

    def replace(self, **changes) -> "Task":
        return dataclasses.replace(self, **changes)


IDENTITY_QUAT = np.array([1.0, 0.0, 0.0, 0.0])


def hold_task(robot: Robot, position=(0.0, 0.0, 0.0), quat=IDENTITY_QUAT, *, object_mass: float = 0.0,
              wrench_var=(1.0, 1.0, 1.0, 0.1, 0.1, 0.1), position_var=(0.0, 0.0, 0.0),
              orientation_var: float = 0.0, sigma=None, basis=None, orientation_heuristic: bool = False) -> Task:
    """Single-pose task: hold the body (plus a grasped object of ``object_mass`` kg) steady at one
    pose while rejecting disturbance wrenches of variance ``wrench_var``."""
    object_mass = quantity("task.object_mass", object_mass, "object_mass", unit="kg")
    w = np.zeros(6)
    w[2] = (robot.mass + object_mass) * robot.gravity
    position = bounded("task.positions", position, (3,), "length", unit="m")
    quat = directions("task.quat", quat, (4,))
    return Task(positions=position[None], quats=quat[None], wrenches=w[None],
                wrench_var=wrench_var, position_var=position_var,
                orientation_var=orientation_var, basis=default_basis() if basis is None else basis, sigma=sigma,
                orientation_heuristic=orientation_heuristic, family=TaskFamily.SINGLE_POSE)


def pick_and_place_task(robot: Robot, pick=(-2.0, 0.0, -8.0), place=(2.0, 0.0, -8.0), *, lift: float = 1.0,
                        object_mass: float = 1.0, quat=IDENTITY_QUAT, wrench_var=(1.0, 1.0, 1.0, 0.1, 0.1, 0.1),
                        position_var=(0.0, 0.0, 0.0), orientation_var: float = 0.0, sigma=None, basis=None,
                        orientation_heuristic: bool = False) -> Task:
    """Four-pose pick-and-place (the original's manip_task geometry): pre-grasp above the pick point
    (body only), post-grasp at the pick point (body + object), pre-place above the place point and
    the place point itself before release (both carrying the object).

    Poses, in order: pick + lift z, pick, place + lift z, place. Defaults: pick (-2, 0, -8), place
    (2, 0, -8), lift 1 m, a 1 kg object (the original's values)."""
    lift = quantity("task.lift", lift, "size", unit="m")
    object_mass = quantity("task.object_mass", object_mass, "object_mass", unit="kg")
    pick = bounded("task.pick", pick, (3,), "length", unit="m")
    place = bounded("task.place", place, (3,), "length", unit="m")
    up = np.array([0.0, 0.0, lift])
    positions = np.stack([pick + up, pick, place + up, place])
    g = robot.gravity
    masses = np.array([robot.mass, robot.mass + object_mass, robot.mass + object_mass, robot.mass + object_mass])
    w = np.zeros((4, 6))
    w[:, 2] = masses * g
    quat = directions("task.quat", quat, (4,))
    return Task(positions=positions, quats=np.tile(quat, (4, 1)), wrenches=w,
                wrench_var=wrench_var, position_var=position_var,
                orientation_var=orientation_var, basis=default_basis() if basis is None else basis, sigma=sigma,
                orientation_heuristic=orientation_heuristic, family=TaskFamily.PICK_AND_PLACE)


def standard_normal(key, shape, dtype):
    """N(0, 1) draws of `shape`, made in float32 and cast to `dtype`, so that a float32 (GPU) run
    and its float64 (CPU) reference see the same samples (jax draws different numbers per dtype);
    float32 resolution is far below any Monte-Carlo error."""
    return jax.random.normal(key, shape, jnp.float32).astype(dtype)


def sample_task_instances(key, positions, quats, wrenches, wrench_var, position_var, orientation_var, n: int):
    """Draw ``n`` realisations of a task (pure JAX).

    Args:
      key: jax PRNG key.
      positions (n_poses, 3), quats (n_poses, 4) wxyz, wrenches (n_poses, 6): the nominal task.
      wrench_var (6,), position_var (3,), orientation_var (): noise variances.
      n: number of realisations (static).
    Returns:
      (positions (n, n_poses, 3), quats (n, n_poses, 4), wrenches (n, n_poses, 6)).

    Orientation noise is a rotation about a uniformly random axis by an angle ~ N(0, var),
    applied in the world frame on top of the nominal orientation: q = q_noise * q_nominal, so the
    samples are centred on the nominal orientation (the original code returned the inverse).
    Draws are made in float32 whatever the dtype (see `standard_normal`).
    """
    k_w, k_p, k_axis, k_angle = jax.random.split(key, 4)
    n_poses = positions.shape[0]
    dtype = positions.dtype
    w = wrenches + jnp.sqrt(wrench_var) * standard_normal(k_w, (n, n_poses, 6), dtype)
    p = positions + jnp.sqrt(position_var) * standard_normal(k_p, (n, n_poses, 3), dtype)
    axis = standard_normal(k_axis, (n, n_poses, 3), dtype)
    axis = axis / jnp.maximum(jnp.linalg.norm(axis, axis=-1, keepdims=True), 1e-30)
    angle = jnp.sqrt(orientation_var) * standard_normal(k_angle, (n, n_poses), dtype)
    q = quat_multiply(axis_angle_to_quat(axis, angle), jnp.broadcast_to(quats, (n, n_poses, 4)))
    return p, q, w
