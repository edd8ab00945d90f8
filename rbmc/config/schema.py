"""The experiment config schema (pydantic v2). Every table forbids unknown keys; every number has
its allowed range. ``load_config`` is the only place where config input is validated."""

from __future__ import annotations

import math
from typing import Annotated, Literal

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, model_validator

PositiveInt = Annotated[int, Field(gt=0)]
NonNegFloat = Annotated[float, Field(ge=0, allow_inf_nan=False)]
PositiveFloat = Annotated[float, Field(gt=0, allow_inf_nan=False)]
Vec3 = Annotated[list[Annotated[float, Field(allow_inf_nan=False)]], Field(min_length=3, max_length=3)]


def _distinct(v: list) -> list:
    if len(set(v)) != len(v):
        raise ValueError("list entries must be unique")
    return v


class _Table(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=False, validate_default=True)


class Priors(_Table):
    """(mean, stdev) of the normal priors of each site's limit-surface parameters, N."""

    normal_force: tuple[PositiveFloat, NonNegFloat] = (40.0, 3.0)
    normal_stdev: tuple[PositiveFloat, NonNegFloat] = (3.0, 1.0)
    transverse_force: tuple[PositiveFloat, NonNegFloat] = (20.0, 5.0)
    transverse_stdev: tuple[PositiveFloat, NonNegFloat] = (5.0, 1.0)


class Caves(_Table):
    count: Annotated[int, Field(gt=0, le=100_000)] = 10
    seed: Annotated[int, Field(ge=0)] | None = None  # default: the run's seed
    sites: Annotated[int, Field(gt=0, le=10_000)] = 20
    radius: PositiveFloat = 10.0
    length: PositiveFloat = 40.0
    normal_noise: PositiveFloat = 0.15
    sites_file: str | None = None  # load one cave from a sites file (JSON) instead of sampling
    priors: Priors = Priors()

    @model_validator(mode="after")
    def _one_cave_per_file(self):
        if self.sites_file is not None and self.count != 1:
            raise ValueError("caves.count: must be 1 when caves.sites_file is given")
        return self


class RobotConfig(_Table):
    morphologies: Annotated[list[Literal["cable", "boom"]], Field(min_length=1), AfterValidator(_distinct)] = ["cable", "boom"]
    n_booms: Annotated[int, Field(ge=1, le=8)] = 8  # the first n cube corners in the original order
    cone_half_angle_deg: Annotated[float, Field(gt=0, le=180, allow_inf_nan=False)] = 90.0
    t_max: PositiveFloat = 30.0
    shoulder_moment: NonNegFloat = 1.0
    mass: PositiveFloat = 10.0
    gravity: NonNegFloat = 3.71
    body_size: PositiveFloat = 1.0


class SinglePose(_Table):
    position: Vec3 = [0.0, 0.0, 0.0]
    position_range: NonNegFloat = 0.0  # half-width of a uniform jitter of the nominal position per task, m


class PickAndPlace(_Table):
    pick: Vec3 = [-2.0, 0.0, -8.0]
    place: Vec3 = [2.0, 0.0, -8.0]
    lift: NonNegFloat = 1.0
    position_range: NonNegFloat = 0.0


class Tasks(_Table):
    families: Annotated[list[Literal["single_pose", "pick_and_place"]], Field(min_length=1), AfterValidator(_distinct)] = [
        "single_pose", "pick_and_place"]
    count: Annotated[int, Field(gt=0, le=100_000)] = 1  # nominal tasks per (cave, family); each gets its stances
    trials: Annotated[int, Field(gt=0, le=100_000_000)] = 1000  # sampled realisations per nominal task
    object_mass: NonNegFloat = 1.0
    wrench_std: Annotated[list[NonNegFloat], Field(min_length=6, max_length=6)] = [1.0, 1.0, 1.0, 0.1, 0.1, 0.1]
    position_std: NonNegFloat = 0.05
    orientation_std_deg: Annotated[float, Field(ge=0, le=90, allow_inf_nan=False)] = 2.0
    sigma: Annotated[list[PositiveFloat], Field(min_length=6, max_length=6)] = [1.0] * 6
    orientation_heuristic: bool = False
    single_pose: SinglePose = SinglePose()
    pick_and_place: PickAndPlace = PickAndPlace()


class Planning(_Table):
    planners: Annotated[list[Literal["naive", "optimal"]], Field(min_length=1), AfterValidator(_distinct)] = ["naive", "optimal"]
    formulation: Literal["fast", "paper"] = "fast"
    quality: Literal["unit", "limit-surface"] = "unit"
    confidence: Annotated[float, Field(gt=0.5, lt=1.0)] = 0.95
    solver: Literal["highs", "scip"] = "highs"
    time_limit: Annotated[float, Field(gt=0, le=86_400, allow_inf_nan=False)] = 120.0
    cache: bool = True


class Evaluation(_Table):
    chunk_size: Annotated[int, Field(gt=0, le=10_000_000)] = 65536
    dtype: Literal["auto", "float32", "float64"] = "auto"  # auto: float64 on CPU, float32 on GPU
    strength: Literal["limit-surface", "constant"] = "limit-surface"  # constant: mean t_max, stdev t_max/5
    cone_check: bool = True
    progress: bool = True
    shard: bool = True  # split trial chunks across all local devices
    # float32 runs only: trials decided within this many N (Nm) of a boundary (wrench margin,
    # tension vs strength), near a cone edge, or whose phase 1 ran out of iterations are
    # re-checked in float64, so float32 outcomes match the float64 reference; 0 disables it.
    refine_band: Annotated[float, Field(ge=0, le=1e3, allow_inf_nan=False)] = 1e-2


class Physics(_Table):
    """The dynamic check (rbmc.sim), run on the first ``max_trials`` statically successful trials
    of every group. Names follow rbmc.sim.PhysicsOptions (which validates the combination, e.g.
    physics_hz / control_hz must be an integer)."""

    enabled: bool = False
    max_trials: Annotated[int, Field(gt=0, le=10_000_000)] = 1024
    duration: Annotated[float, Field(gt=0, le=3600, allow_inf_nan=False)] = 10.0
    physics_hz: Annotated[float, Field(gt=0, le=100_000, allow_inf_nan=False)] = 240.0
    control_hz: Annotated[float, Field(gt=0, le=10_000, allow_inf_nan=False)] = 60.0
    impulse_count: Annotated[int, Field(ge=0, le=1000)] = 2
    impulse_force: NonNegFloat = 3.0  # linear impulse per push, N s (3 N s = 0.3 m/s on the 10 kg body)
    impulse_torque: NonNegFloat = 0.3  # angular impulse per push, N m s
    vibration_force_std: NonNegFloat = 1.0  # band-limited vibration, stationary stdev per axis, N
    vibration_torque_std: NonNegFloat = 0.1  # Nm
    vibration_bandwidth: PositiveFloat = 2.0  # Hz
    position_tolerance: PositiveFloat = 0.05  # m
    orientation_tolerance_deg: Annotated[float, Field(gt=0, le=180, allow_inf_nan=False)] = 5.0
    settle_time: PositiveFloat = 2.0  # s
    dwell_time: NonNegFloat = 1.0  # s at each pose of a multi-pose task
    move_time: PositiveFloat = 4.0  # s between poses
    chunk_size: Annotated[int, Field(gt=0, le=10_000_000)] = 4096


class Config(_Table):
    name: Annotated[str, Field(min_length=1, max_length=200, pattern=r"^[A-Za-z0-9_.\-]+$")] = "rbmc"
    seed: Annotated[int, Field(ge=0, le=2**31 - 1)] = 0
    output: str = "runs/default"
    caves: Caves = Caves()
    robot: RobotConfig = RobotConfig()
    tasks: Tasks = Tasks()
    planning: Planning = Planning()
    evaluation: Evaluation = Evaluation()
    physics: Physics = Physics()
    sweep: dict[str, Annotated[list, Field(min_length=1)]] = Field(default_factory=dict)

    @property
    def cone_half_angle(self) -> float:
        return math.radians(self.robot.cone_half_angle_deg)
