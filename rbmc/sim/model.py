"""The physics model: an MJCF free rigid body (the robot) in a cylindrical cave.

Design choice: booms act through ``xfrc_applied``, not spatial tendons + motors.
  * The controller computes the boom tensions anyway, from the same unit wrenches G(pose) the
    planner uses (rbmc.wrench.unit_wrenches); applying sum_i t_i G_i(pose) as a body wrench every
    physics step is exactly what a spatial tendon with a motor does for a straight boom between
    two sites (force along the site-to-site line, at the attachment point), but without MuJoCo
    recomputing tendon lengths/Jacobians and the actuator stage: on 2 cores MJX ran 2.3-3.0e5
    env-steps/s with xfrc_applied vs 1.2-1.5e5 with 8 tendons + motors (DESIGN.md).
  * Because the stance is not baked into the MJX model, one compiled rollout serves every cave,
    stance and planner: sites are per-trial arrays, so naive and optimal stances, caves and
    morphologies share a batch.
  * The equivalence is tested: tests/sim compare our MJX rollout with C MuJoCo (mj_step) on the
    tendon + motor MJCF that ``build_mjcf(..., tendons=True)`` writes.
Shoulder moments (booms) are added to the applied torque. Wall contact is not simulated: a body
corner crossing the cylinder ends the trial as ``lost`` (checked analytically in rbmc.sim.rollout).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from rbmc.errors import InputError
from rbmc.models import Cave, Morphology, Robot
from rbmc.sim._mjx import mujoco, mjx

BODY_NAME = "reachbot"


def _fmt(v) -> str:
    return " ".join(f"{float(x):.17g}" for x in np.ravel(v))


def build_mjcf(robot: Robot, cave: Cave | None = None, sites=None, *, position=(0.0, 0.0, 0.0),
               quat=(1.0, 0.0, 0.0, 0.0), physics_dt: float = 1.0 / 240.0, tendons: bool = False) -> str:
    """MJCF text of the robot body in the cave.

    Args:
      robot: mass, inertia (uniform box of ``robot.body_size``), attachments, t_max, gravity.
      cave: only for documentation in the model (its radius/axis appear in a comment); the wall is
        never a collision geom.
      sites: world grasp-site positions, one per boom, m (n_booms, 3); needed when ``tendons``.
      position, quat: initial body pose (world, wxyz body -> world).
      physics_dt: time step, s.
      tendons: add one spatial tendon per boom (attachment site -> grasp site) with a motor of
        gear -1 (ctrl = tension, N, in [0, t_max]): the C MuJoCo reference model. Without it the
        model is the free body alone, which rbmc's MJX rollout drives through xfrc_applied.
    Returns:
      The MJCF XML string. Contacts are disabled; the integrator is MuJoCo's semi-implicit Euler.
    """
    n = robot.n_booms
    half = 0.5 * np.asarray(robot.body_size)
    lines = [f'<mujoco model="{BODY_NAME}">',
             '  <compiler angle="radian" inertiafromgeom="false"/>',
             f'  <option timestep="{physics_dt:.17g}" gravity="0 0 {-robot.gravity:.17g}" integrator="Euler">',
             '    <flag contact="disable"/>',
             '  </option>']
    if cave is not None:
        lines.append(f"  <!-- cave: cylinder radius {cave.radius} m, length {cave.length} m, centre "
                     f"{_fmt(cave.center)}, axis {_fmt(cave.axis)}; the wall is checked analytically -->")
    lines.append("  <worldbody>")
    if sites is not None:
        sites = np.asarray(sites, float).reshape(n, 3)
        for i in range(n):
            lines.append(f'    <site name="grasp{i}" pos="{_fmt(sites[i])}" size="0.1"/>')
    elif tendons:
        raise InputError("sites: tendons=True needs the grasp-site position of every boom (n_booms, 3)")
    lines.append(f'    <body name="{BODY_NAME}" pos="{_fmt(position)}" quat="{_fmt(quat)}">')
    lines.append('      <freejoint name="root"/>')
    lines.append(f'      <inertial pos="0 0 0" mass="{robot.mass:.17g}" diaginertia="{_fmt(robot.inertia)}"/>')
    lines.append(f'      <geom type="box" size="{_fmt(half)}" contype="0" conaffinity="0"/>')
    for i in range(n):
        lines.append(f'      <site name="attach{i}" pos="{_fmt(robot.attachments[i])}" size="0.03"/>')
    lines.append("    </body>")
    lines.append("  </worldbody>")
    if tendons:
        lines.append("  <tendon>")
        for i in range(n):
            lines.append(f'    <spatial name="boom{i}"><site site="attach{i}"/><site site="grasp{i}"/></spatial>')
        lines.append("  </tendon>")
        lines.append("  <actuator>")
        for i in range(n):
            lines.append(f'    <motor name="t{i}" tendon="boom{i}" gear="-1" ctrllimited="true" '
                         f'ctrlrange="0 {robot.t_max:.17g}"/>')
        lines.append("  </actuator>")
    lines.append("</mujoco>")
    return "\n".join(lines) + "\n"


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class SimModel:
    """What a rollout needs of the robot and the cave (a pytree; the stance is per trial).

    Attributes:
      mjx_model: MJX model of the free body (gravity, mass, inertia, physics_dt).
      attachments: boom attachment points, body frame, m (n_booms, 3).
      corners: body box corners, body frame, m (8, 3) (the wall check).
      mass: body mass, kg (). inertia: principal inertia, body frame, kg m^2 (3,).
      gravity: gravitational acceleration, along -z, m/s^2 ().
      t_max: boom tension limit, N (). shoulder_moment: per-boom shoulder moment, Nm ().
      cave_radius: m (). cave_center: m (3,). cave_axis: unit (3,).
      morphology: "cable" or "boom" (static).
    """

    mjx_model: mjx.Model
    attachments: jax.Array
    corners: jax.Array
    mass: jax.Array
    inertia: jax.Array
    gravity: jax.Array
    t_max: jax.Array
    shoulder_moment: jax.Array
    cave_radius: jax.Array
    cave_center: jax.Array
    cave_axis: jax.Array
    morphology: str = dataclasses.field(default="cable", metadata=dict(static=True))

    @property
    def n_booms(self) -> int:
        return int(self.attachments.shape[0])

    @property
    def is_boom(self) -> bool:
        return self.morphology == Morphology.BOOM.value


def make_sim_model(robot: Robot, cave: Cave, *, physics_dt: float = 1.0 / 240.0, dtype=None) -> SimModel:
    """Build the (stance-independent) SimModel of ``robot`` in ``cave``.

    ``dtype``: float dtype of the arrays (default: JAX's default float, float32 unless x64 is on).
    """
    mj = mujoco.MjModel.from_xml_string(build_mjcf(robot, cave, physics_dt=physics_dt))
    dtype = jnp.zeros(()).dtype if dtype is None else dtype
    corners = 0.5 * np.asarray(robot.body_size) * np.array(
        [[sx, sy, sz] for sx in (1, -1) for sy in (1, -1) for sz in (1, -1)], float)
    arr = lambda x: jnp.asarray(np.asarray(x, float), dtype)  # noqa: E731
    return SimModel(
        mjx_model=mjx.put_model(mj), attachments=arr(robot.attachments), corners=arr(corners),
        mass=arr(robot.mass), inertia=arr(robot.inertia), gravity=arr(robot.gravity), t_max=arr(robot.t_max),
        shoulder_moment=arr(robot.shoulder_moment if robot.morphology is Morphology.BOOM else 0.0),
        cave_radius=arr(cave.radius), cave_center=arr(cave.center), cave_axis=arr(cave.axis),
        morphology=robot.morphology.value,
    )
