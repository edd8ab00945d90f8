"""The experiment config schema (pydantic v2). Every table forbids unknown keys; every number has
its allowed range. ``load_config`` is the only place where config input is validated."""

from __future__ import annotations

import math
from typing import Annotated, Literal

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, Strict, model_validator

from rbmc._validate import LIMITS

# Strict leaves: a TOML boolean or string where a number belongs is an error naming the key (lax
# pydantic would read true as 1 and "40" as 40). A float field still takes an integer.
Int = Annotated[int, Strict()]
Float = Annotated[float, Strict(), Field(allow_inf_nan=False)]
Bool = Annotated[bool, Strict()]
PositiveInt = Annotated[Int, Field(gt=0)]
NonNegFloat = Annotated[Float, Field(ge=0, le=1e12)]  # noise levels, impulses: at most 1e12 (N, Nm, N s)
PositiveFloat = Annotated[Float, Field(gt=0, le=1e12)]
# The documented physical ranges of rbmc._validate.LIMITS.
Length = Annotated[Float, Field(ge=LIMITS["length"][0], le=LIMITS["length"][1])]  # m
Size = Annotated[Float, Field(gt=0, le=LIMITS["size"][1])]  # m
PriorMean = Annotated[Float, Field(ge=LIMITS["prior_mean"][0], le=LIMITS["prior_mean"][1])]  # N
PriorStdev = Annotated[Float, Field(ge=0, le=LIMITS["prior_stdev"][1])]  # N
Vec3 = Annotated[list[Length], Field(min_length=3, max_length=3)]


def _distinct(v: list) -> list:
    if len(set(v)) != len(v):
        raise ValueError("list entries must be unique")
    return v


class _Table(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, strict=False, validate_default=True)


class Priors(_Table):
    """(mean, stdev) of the normal priors of each site's limit-surface parameters, N."""

    normal_force: tuple[PriorMean, PriorStdev] = (40.0, 3.0)
    normal_stdev: tuple[PriorMean, PriorStdev] = (3.0, 1.0)
    transverse_force: tuple[PriorMean, PriorStdev] = (20.0, 5.0)
    transverse_stdev: tuple[PriorMean, PriorStdev] = (5.0, 1.0)


class Caves(_Table):
    count: Annotated[Int, Field(gt=0, le=100_000)] = 10
    seed: Annotated[Int, Field(ge=0)] | None = None  # default: the run's seed
    sites: Annotated[Int, Field(gt=0, le=10_000)] = 20
    radius: Size = 10.0
    length: Size = 40.0
    normal_noise: Annotated[Float, Field(ge=1e-6, le=10)] = 0.15
    sites_file: str | None = None  # load one cave from a sites file (JSON) instead of sampling
    priors: Priors = Priors()

    @model_validator(mode="after")
    def _one_cave_per_file(self):
        if self.sites_file is not None and self.count != 1:
            raise ValueError("caves.count: must be 1 when caves.sites_file is given")
        return self


class RobotConfig(_Table):
    morphologies: Annotated[list[Literal["cable", "boom"]], Field(min_length=1), AfterValidator(_distinct)] = ["cable", "boom"]
    n_booms: Annotated[Int, Field(ge=1, le=8)] = 8  # the first n cube corners in the original order
    cone_half_angle_deg: Annotated[Float, Field(gt=0, le=180, allow_inf_nan=False)] = 90.0
    t_max: Annotated[Float, Field(ge=LIMITS["force"][0], le=1e9)] = 30.0
    shoulder_moment: Annotated[Float, Field(ge=0, le=LIMITS["moment"][1])] = 1.0
    mass: Annotated[Float, Field(ge=LIMITS["mass"][0], le=LIMITS["mass"][1])] = 10.0
    gravity: Annotated[Float, Field(ge=0, le=LIMITS["gravity"][1])] = 3.71
    body_size: Size = 1.0


class SinglePose(_Table):
    position: Vec3 = [0.0, 0.0, 0.0]
    position_range: Annotated[Float, Field(ge=0, le=LIMITS["size"][1])] = 0.0  # half-width of a uniform jitter of the nominal position per task, m


class PickAndPlace(_Table):
    pick: Vec3 = [-2.0, 0.0, -8.0]
    place: Vec3 = [2.0, 0.0, -8.0]
    lift: Annotated[Float, Field(ge=0, le=LIMITS["size"][1])] = 1.0
    position_range: Annotated[Float, Field(ge=0, le=LIMITS["size"][1])] = 0.0


class Tasks(_Table):
    families: Annotated[list[Literal["single_pose", "pick_and_place"]], Field(min_length=1), AfterValidator(_distinct)] = [
        "single_pose", "pick_and_place"]
    count: Annotated[Int, Field(gt=0, le=100_000)] = 1  # nominal tasks per (cave, family); each gets its stances
    trials: Annotated[Int, Field(gt=0, le=100_000_000)] = 1000  # sampled realisations per nominal task
    object_mass: Annotated[Float, Field(ge=0, le=LIMITS["object_mass"][1])] = 1.0
    wrench_std: Annotated[list[NonNegFloat], Field(min_length=6, max_length=6)] = [1.0, 1.0, 1.0, 0.1, 0.1, 0.1]
    position_std: Annotated[Float, Field(ge=0, le=LIMITS["size"][1])] = 0.05
    orientation_std_deg: Annotated[Float, Field(ge=0, le=90, allow_inf_nan=False)] = 2.0
    sigma: Annotated[list[Annotated[Float, Field(ge=LIMITS["weight"][0], le=LIMITS["weight"][1])]], Field(min_length=6, max_length=6)] = [1.0] * 6
    orientation_heuristic: Bool = False
    single_pose: SinglePose = SinglePose()
    pick_and_place: PickAndPlace = PickAndPlace()


class Planning(_Table):
    planners: Annotated[list[Literal["naive", "optimal"]], Field(min_length=1), AfterValidator(_distinct)] = ["naive", "optimal"]
    formulation: Literal["fast", "paper"] = "fast"
    quality: Literal["unit", "limit-surface"] = "unit"
    confidence: Annotated[Float, Field(gt=0.5, lt=1.0)] = 0.95
    solver: Literal["highs", "scip"] = "highs"
    time_limit: Annotated[Float, Field(gt=0, le=86_400, allow_inf_nan=False)] = 120.0
    cache: Bool = True
    # worker processes planning a run's stances in parallel ("auto": one per CPU core; 1: in the
    # evaluating process). Execution only: the plans do not depend on it.
    workers: Literal["auto"] | Annotated[Int, Field(ge=1, le=1024)] = "auto"


class Evaluation(_Table):
    chunk_size: Annotated[Int, Field(gt=0, le=10_000_000)] = 65536
    dtype: Literal["auto", "float32", "float64"] = "auto"  # auto: float64 on CPU, float32 on GPU
    strength: Literal["limit-surface", "constant"] = "limit-surface"  # constant: mean t_max, stdev t_max/5
    cone_check: Bool = True
    progress: Bool = True
    shard: Bool = True  # split trial chunks across all local devices
    batch_cells: Bool = True  # evaluate the trials of sweep cells that are ready together in shared chunks
    # float32 runs only: trials decided within this many N (Nm) of a boundary (wrench margin,
    # tension vs strength), near a cone edge, or whose phase 1 ran out of iterations are
    # re-checked in float64, so float32 outcomes match the float64 reference; 0 disables it.
    refine_band: Annotated[Float, Field(ge=0, le=1e3, allow_inf_nan=False)] = 1e-2


class Physics(_Table):
    """The dynamic check (rbmc.sim), run on the first ``max_trials`` statically successful trials
    of every group. Names follow rbmc.models.PhysicsOptions (which validates the combination, e.g.
    physics_hz / control_hz must be an integer)."""

    enabled: Bool = False
    max_trials: Annotated[Int, Field(gt=0, le=10_000_000)] = 1024
    duration: Annotated[Float, Field(gt=0, le=3600, allow_inf_nan=False)] = 10.0
    physics_hz: Annotated[Float, Field(gt=0, le=100_000, allow_inf_nan=False)] = 240.0
    control_hz: Annotated[Float, Field(gt=0, le=10_000, allow_inf_nan=False)] = 60.0
    impulse_count: Annotated[Int, Field(ge=0, le=1000)] = 2
    impulse_force: NonNegFloat = 3.0  # linear impulse per push, N s (3 N s = 0.3 m/s on the 10 kg body)
    impulse_torque: NonNegFloat = 0.3  # angular impulse per push, N m s
    vibration_force_std: NonNegFloat = 1.0  # band-limited vibration, stationary stdev per axis, N
    vibration_torque_std: NonNegFloat = 0.1  # Nm
    vibration_bandwidth: PositiveFloat = 2.0  # Hz
    position_tolerance: PositiveFloat = 0.05  # m
    orientation_tolerance_deg: Annotated[Float, Field(gt=0, le=180, allow_inf_nan=False)] = 5.0
    settle_time: PositiveFloat = 2.0  # s
    dwell_time: NonNegFloat = 1.0  # s at each pose of a multi-pose task
    move_time: PositiveFloat = 4.0  # s between poses
    chunk_size: Annotated[Int, Field(gt=0, le=10_000_000)] = 4096


class Config(_Table):
    name: Annotated[str, Field(min_length=1, max_length=200, pattern=r"^[A-Za-z0-9_.\-]+$")] = "rbmc"
    seed: Annotated[Int, Field(ge=0, le=2**31 - 1)] = 0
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
