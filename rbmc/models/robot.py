"""The robot: a rigid box body with booms (or cables) attached at fixed body points."""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np

from rbmc._validate import bounded, directions, number, quantity
from rbmc.errors import InputError
from rbmc.vocab import Morphology as Morphology


def cube_corners(size: float = 1.0) -> np.ndarray:
    """Corners of a cube of edge ``size`` (m), shape (8, 3), in the original code's order:
    0 (+,+,+), 1 (+,+,-), 2 (+,-,+), 3 (+,-,-), 4 (-,+,+), 5 (-,+,-), 6 (-,-,+), 7 (-,-,-)."""
    signs = np.array(list(itertools.product([1.0, -1.0], repeat=3)))
    return 0.5 * size * signs


@dataclasses.dataclass(frozen=True)
class Robot:
    """ReachBot: a box body hung from ``n_booms`` booms or cables.

    Attributes:
      morphology: cable or boom.
      attachments: boom attachment points, body frame, m (n_booms, 3).
      cone_axes: axes of each boom's non-interference cone, body frame (n_booms, 3); normalised.
    Ranges (rbmc._validate.LIMITS): attachments within 1e6 m, t_max in [1e-6, 1e9] N, shoulder
    moment in [0, 1e9] Nm, mass in [1e-6, 1e6] kg, gravity in [0, 1e3] m/s^2, body size in (0, 1e6] m.
      cone_half_angle: half-angle of the cones, rad, in (0, pi]; pi/2 = a half-space (the paper's runs).
      t_max: maximum boom tension, N.
      shoulder_moment: maximum shoulder moment per boom, Nm (booms only). The paper's model bounds
        the net body torque from the shoulders by n_attached * shoulder_moment (2-norm).
      mass: body mass, kg.
      gravity: gravitational acceleration magnitude, m/s^2 (Mars: 3.71), acting along -z.
      body_size: box edge lengths, m (3,); inertia of a uniform box.
    """

    morphology: Morphology = Morphology.CABLE
    attachments: np.ndarray = dataclasses.field(default_factory=cube_corners)
    cone_axes: np.ndarray | None = None
    cone_half_angle: float = math.pi / 2
    t_max: float = 30.0
    shoulder_moment: float = 1.0
    mass: float = 10.0
    gravity: float = 3.71
    body_size: np.ndarray = dataclasses.field(default_factory=lambda: np.ones(3))

    def __post_init__(self):
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731 (frozen dataclass)
        set_("morphology", Morphology.parse(self.morphology))
        att = bounded("robot.attachments", self.attachments, (None, 3), "length", unit="m")
        if att.shape[0] < 1:
            raise InputError("robot.attachments: need at least 1 boom, got 0")
        set_("attachments", att)
        if self.cone_axes is None:
            if np.any(np.all(att == 0.0, axis=1)):
                raise InputError("robot.cone_axes: an attachment point is at the body origin; give cone_axes explicitly")
            axes = directions("robot.attachments", att, (None, 3))
        else:
            axes = directions("robot.cone_axes", self.cone_axes, (att.shape[0], 3))
        set_("cone_axes", axes)
        set_("cone_half_angle", number("robot.cone_half_angle", self.cone_half_angle, lo=0.0, hi=math.pi, lo_open=True,
                                       unit="rad"))
        set_("t_max", quantity("robot.t_max", self.t_max, "force", unit="N"))
        set_("shoulder_moment", quantity("robot.shoulder_moment", self.shoulder_moment, "moment", unit="Nm"))
        set_("mass", quantity("robot.mass", self.mass, "mass", unit="kg"))
        set_("gravity", quantity("robot.gravity", self.gravity, "gravity", unit="m/s^2"))
        size = bounded("robot.body_size", self.body_size, (3,), "size", unit="m", lo_open=True)
        set_("body_size", size)

    @property
    def n_booms(self) -> int:
        return int(self.attachments.shape[0])

    @property
    def inertia(self) -> np.ndarray:
        """Principal inertia of a uniform box, kg m^2 (3,)."""
        a, b, c = self.body_size
        return self.mass / 12.0 * np.array([b * b + c * c, a * a + c * c, a * a + b * b])

    @property
    def weight_wrench(self) -> np.ndarray:
        """The wrench the booms must apply to hold the body still against gravity, (6,) N/Nm."""
        return np.array([0.0, 0.0, self.mass * self.gravity, 0.0, 0.0, 0.0])

    def total_shoulder(self, n_attached: int | None = None) -> float:
        """Aggregate shoulder-moment bound, Nm: n_attached * shoulder_moment for booms, 0 for cables."""
        if self.morphology is Morphology.CABLE:
            return 0.0
        n = self.n_booms if n_attached is None else n_attached
        return float(n) * self.shoulder_moment

    def replace(self, **changes) -> "Robot":
        return dataclasses.replace(self, **changes)
