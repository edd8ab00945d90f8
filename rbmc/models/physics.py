"""Physics-rollout options (host-side, frozen, validated once; errors name the field). A model type
(read by rbmc.sim, and by rbmc.config to check a [physics] table before anything runs)."""

from __future__ import annotations

import dataclasses
import math

from rbmc._validate import integer, number
from rbmc.errors import InputError


@dataclasses.dataclass(frozen=True)
class PhysicsOptions:
    """Everything a rollout needs besides the model and the per-trial inputs.

    Timing:
      duration: simulated time per trial, s (> 0).
      physics_dt: physics time step, s (the original simulation ran at 240 Hz).
      control_rate: controller (tension re-plan) rate, Hz; 1 / (physics_dt control_rate) must be
        an integer: tensions are held (zero-order hold) over that many physics steps, while the
        boom directions follow the body every physics step.
    Controller (desired wrench = task feed-forward + PD on the pose error, world frame):
      kp_position: N/m. kd_position: N s/m. kp_orientation: Nm/rad. kd_orientation: Nm s/rad.
      The defaults give a ~0.5 Hz, critically damped loop for the 10 kg, 1.67 kg m^2 body.
    Outcome tolerances:
      position_tolerance: m. orientation_tolerance: rad. A trial whose errors stay inside both for
        the whole rollout is ``held``; one that leaves and is back inside for the final
        ``settle_time`` s is ``recovered``.
    Trajectory (multi-pose tasks): the reference dwells ``dwell_time`` s at each pose and moves to
      the next over ``move_time`` s (quintic time scaling, slerp); after the last pose it holds.
    Disturbances (see rbmc.sim.disturbances):
      impulse_count: random impulses per trial (0 = none); impulse_force: linear impulse, N s;
        impulse_torque: angular impulse, N m s; each with a uniformly random direction, at a time
        uniform in [impulse_start, impulse_end] s (impulse_end = None: duration - settle_time).
      vibration_force, vibration_torque: stationary stdev of the band-limited vibration wrench per
        axis, N and Nm (0 = off); vibration_bandwidth: its -3 dB frequency, Hz (first-order
        low-pass of white noise, advanced at the control rate, so it must be below control_rate/4).
    Memory:
      chunk_size: trials simulated at once (vmap width); larger batches are mapped over chunks.
    """

    # timing
    duration: float = 10.0
    physics_dt: float = 1.0 / 240.0
    control_rate: float = 60.0
    # controller gains and tolerances
    kp_position: float = 100.0
    kd_position: float = 63.0
    kp_orientation: float = 16.0
    kd_orientation: float = 10.5
    position_tolerance: float = 0.05
    orientation_tolerance: float = math.radians(5.0)
    # trajectory
    settle_time: float = 2.0
    dwell_time: float = 1.0
    move_time: float = 4.0
    # disturbances
    impulse_count: int = 0
    impulse_force: float = 0.0
    impulse_torque: float = 0.0
    impulse_start: float = 0.5
    impulse_end: float | None = None
    vibration_force: float = 0.0
    vibration_torque: float = 0.0
    vibration_bandwidth: float = 2.0
    chunk_size: int = 4096

    def __post_init__(self):
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731 (frozen dataclass)
        p = "physics"
        set_("duration", number(f"{p}.duration", self.duration, lo=0.0, lo_open=True, hi=3600.0))
        set_("physics_dt", number(f"{p}.physics_dt", self.physics_dt, lo=1e-5, hi=0.1))
        set_("control_rate", number(f"{p}.control_rate", self.control_rate, lo=0.0, lo_open=True))
        ratio = 1.0 / (self.physics_dt * self.control_rate)
        if ratio < 1.0 - 1e-9 or abs(ratio - round(ratio)) > 1e-6:
            raise InputError(
                f"{p}.control_rate: 1 / (physics_dt * control_rate) must be a positive integer "
                f"(physics steps per control step), got {ratio:.6g} for physics_dt {self.physics_dt} s "
                f"and control_rate {self.control_rate} Hz")
        for name in ("kp_position", "kd_position", "kp_orientation", "kd_orientation",
                     "impulse_force", "impulse_torque", "vibration_force", "vibration_torque"):
            set_(name, number(f"{p}.{name}", getattr(self, name), lo=0.0))
        set_("position_tolerance", number(f"{p}.position_tolerance", self.position_tolerance, lo=0.0, lo_open=True))
        set_("orientation_tolerance", number(f"{p}.orientation_tolerance", self.orientation_tolerance,
                                             lo=0.0, lo_open=True, hi=math.pi))
        set_("settle_time", number(f"{p}.settle_time", self.settle_time, lo=0.0, hi=self.duration))
        set_("dwell_time", number(f"{p}.dwell_time", self.dwell_time, lo=0.0))
        set_("move_time", number(f"{p}.move_time", self.move_time, lo=0.0, lo_open=True))
        set_("impulse_count", integer(f"{p}.impulse_count", self.impulse_count, lo=0, hi=64))
        set_("impulse_start", number(f"{p}.impulse_start", self.impulse_start, lo=0.0, hi=self.duration))
        if self.impulse_end is not None:
            set_("impulse_end", number(f"{p}.impulse_end", self.impulse_end, lo=self.impulse_start,
                                       hi=self.duration))
        nyquist = self.control_rate / 4.0
        set_("vibration_bandwidth", number(f"{p}.vibration_bandwidth", self.vibration_bandwidth,
                                           lo=0.0, lo_open=True, hi=nyquist))
        set_("chunk_size", integer(f"{p}.chunk_size", self.chunk_size, lo=1, hi=1 << 22))

    @property
    def substeps(self) -> int:
        """Physics steps per control step."""
        return int(round(1.0 / (self.physics_dt * self.control_rate)))

    @property
    def control_dt(self) -> float:
        return self.substeps * self.physics_dt

    @property
    def n_control(self) -> int:
        """Control steps per rollout (the duration rounded up to whole control steps)."""
        return max(1, int(math.ceil(self.duration / self.control_dt - 1e-9)))

    @property
    def n_steps(self) -> int:
        """Physics steps per rollout."""
        return self.n_control * self.substeps

    @property
    def impulse_window(self) -> tuple[float, float]:
        end = self.duration - self.settle_time if self.impulse_end is None else self.impulse_end
        return self.impulse_start, max(self.impulse_start, end)

    @classmethod
    def from_table(cls, table, **overrides) -> "PhysicsOptions":
        """Options from the config's [physics] table (rbmc.config.schema.Physics, read by attribute
        name: duration, physics_hz, control_hz, impulse_force, impulse_torque, vibration_force_std,
        vibration_torque_std, position_tolerance, orientation_tolerance_deg; any other
        PhysicsOptions field the table has, by its own name). ``overrides`` win."""
        kw = {}
        renames = {"physics_hz": ("physics_dt", lambda v: 1.0 / float(v)), "control_hz": ("control_rate", float),
                   "vibration_force_std": ("vibration_force", float),
                   "vibration_torque_std": ("vibration_torque", float),
                   "orientation_tolerance_deg": ("orientation_tolerance", lambda v: math.radians(float(v)))}
        names = {f.name for f in dataclasses.fields(cls)}
        for src, (dst, conv) in renames.items():
            if hasattr(table, src):
                kw[dst] = conv(getattr(table, src))
        for name in names:
            if hasattr(table, name):
                kw[name] = getattr(table, name)
        if kw.get("impulse_count") is None and (kw.get("impulse_force") or kw.get("impulse_torque")):
            kw["impulse_count"] = 2
        kw.update(overrides)
        return cls(**kw)

    def replace(self, **changes) -> "PhysicsOptions":
        return dataclasses.replace(self, **changes)
