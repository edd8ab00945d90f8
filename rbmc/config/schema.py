"""The experiment config schema (pydantic v2). Every table forbids unknown keys; every number has
its allowed range. ``load_config`` is the only place where config input is validated."""

from __future__ import annotations

import math
from typing import Annotated, Literal

from functools import partial

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, PlainValidator, Strict, model_serializer, model_validator

from rbmc._validate import LIMITS, check_flag, check_range

# Strict leaves: a TOML boolean or string where a number belongs is an error naming the key (lax
# pydantic would read true as 1 and "40" as 40). A float field still takes an integer.
Int = Annotated[int, Strict()]
Float = Annotated[float, Strict(), Field(allow_inf_nan=False)]
Bool = Annotated[bool, PlainValidator(check_flag)]  # the one strict bool rule (rbmc._validate)


def In(lo=None, hi=None, *, lo_open: bool = False, hi_open: bool = False):  # noqa: N802 (reads as a type)
    """The allowed range of a schema number, checked by ``rbmc._validate.check_range`` (the one
    range rule of rbmc: the error names the dotted key and the range, e.g. "robot.mass: 0 is outside
    the allowed range [1e-06, 1e+06]")."""
    return AfterValidator(partial(check_range, lo=lo, hi=hi, lo_open=lo_open, hi_open=hi_open))


NonNegFloat = Annotated[Float, In(0, 1e12)]  # noise levels, impulses: at most 1e12 (N, Nm, N s)
PositiveFloat = Annotated[Float, In(0, 1e12, lo_open=True)]
# The documented physical ranges of rbmc._validate.LIMITS.
Length = Annotated[Float, In(*LIMITS["length"])]  # m
Size = Annotated[Float, In(0, LIMITS["size"][1], lo_open=True)]  # m
PriorMean = Annotated[Float, In(*LIMITS["prior_mean"])]  # N
PriorStdev = Annotated[Float, In(0, LIMITS["prior_stdev"][1])]  # N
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
    count: Annotated[Int, In(0, 100_000, lo_open=True)] = 10
    seed: Annotated[Int, In(0)] | None = None  # default: the run's seed
    sites: Annotated[Int, In(0, 10_000, lo_open=True)] = 20
    radius: Size = 10.0
    length: Size = 40.0
    normal_noise: Annotated[Float, In(1e-6, 10)] = 0.15
    sites_file: str | None = None  # load one cave from a sites file (JSON) instead of sampling
    priors: Priors = Priors()

    @model_validator(mode="after")
    def _one_cave_per_file(self):
        if self.sites_file is not None and self.count != 1:
            raise ValueError("caves.count: must be 1 when caves.sites_file is given")
        return self


class RobotConfig(_Table):
    morphologies: Annotated[list[Literal["cable", "boom"]], Field(min_length=1), AfterValidator(_distinct)] = ["cable", "boom"]
    n_booms: Annotated[Int, In(1, 8)] = 8  # the first n cube corners in the original order
    cone_half_angle_deg: Annotated[Float, In(0, 180, lo_open=True)] = 90.0
    t_max: Annotated[Float, In(LIMITS["force"][0], 1e9)] = 30.0
    shoulder_moment: Annotated[Float, In(0, LIMITS["moment"][1])] = 1.0
    mass: Annotated[Float, In(LIMITS["mass"][0], LIMITS["mass"][1])] = 10.0
    gravity: Annotated[Float, In(0, LIMITS["gravity"][1])] = 3.71
    body_size: Size = 1.0


class SinglePose(_Table):
    position: Vec3 = [0.0, 0.0, 0.0]
    position_range: Annotated[Float, In(0, LIMITS["size"][1])] = 0.0  # half-width of a uniform jitter of the nominal position per task, m


class PickAndPlace(_Table):
    pick: Vec3 = [-2.0, 0.0, -8.0]
    place: Vec3 = [2.0, 0.0, -8.0]
    lift: Annotated[Float, In(0, LIMITS["size"][1])] = 1.0
    position_range: Annotated[Float, In(0, LIMITS["size"][1])] = 0.0


class Tasks(_Table):
    families: Annotated[list[Literal["single_pose", "pick_and_place"]], Field(min_length=1), AfterValidator(_distinct)] = [
        "single_pose", "pick_and_place"]
    count: Annotated[Int, In(0, 100_000, lo_open=True)] = 1  # nominal tasks per (cave, family); each gets its stances
    trials: Annotated[Int, In(0, 100_000_000, lo_open=True)] = 1000  # sampled realisations per nominal task
    object_mass: Annotated[Float, In(0, LIMITS["object_mass"][1])] = 1.0
    wrench_std: Annotated[list[NonNegFloat], Field(min_length=6, max_length=6)] = [1.0, 1.0, 1.0, 0.1, 0.1, 0.1]
    position_std: Annotated[Float, In(0, LIMITS["size"][1])] = 0.05
    orientation_std_deg: Annotated[Float, In(0, 90)] = 2.0
    sigma: Annotated[list[Annotated[Float, In(LIMITS["weight"][0], LIMITS["weight"][1])]], Field(min_length=6, max_length=6)] = [1.0] * 6
    orientation_heuristic: Bool = False
    single_pose: SinglePose = SinglePose()
    pick_and_place: PickAndPlace = PickAndPlace()


class Planning(_Table):
    planners: Annotated[list[Literal["naive", "optimal", "robust"]], Field(min_length=1), AfterValidator(_distinct)] = [
        "naive", "optimal"]
    formulation: Literal["fast", "paper"] = "fast"
    quality: Literal["unit", "limit-surface"] = "unit"
    confidence: Annotated[Float, In(0.5, 1.0, lo_open=True, hi_open=True)] = 0.95
    solver: Literal["highs", "scip"] = "highs"
    time_limit: Annotated[Float, In(0, 86_400, lo_open=True)] = 120.0
    cache: Bool = True
    # worker processes planning a run's stances in parallel ("auto": one per CPU core; 1: in the
    # evaluating process). Execution only: the plans do not depend on it.
    workers: Literal["auto"] | Annotated[Int, In(1, 1024)] = "auto"
    # The robust planner (rbmc.mc.robust): the top_k best stances by the optimal planner's metric
    # (fast formulation), scored on paired simulated trials by successive halving; confidence of
    # its best-arm identification, trials of its first round, most trials per candidate, and the
    # tolerance of its stop: selection ends once the leader is certified within robust_tolerance
    # (a success probability) of the best candidate (rbmc.plan.stance.halving).
    top_k: Annotated[Int, In(1, 100_000)] = 64
    robust_confidence: Annotated[Float, In(0, 1, lo_open=True, hi_open=True)] = 0.95
    robust_first_trials: Annotated[Int, In(1, 100_000_000)] = 64
    robust_max_trials: Annotated[Int, In(1, 100_000_000)] = 4096
    robust_tolerance: Annotated[Float, In(0, 1, hi_open=True)] = 0.02
    # what a selection trial's success is: "static" (the evaluator's geometric and tension check) or
    # "physics" (also an MJX rollout with the [physics] options that ends held or recovered)
    robust_score: Literal["static", "physics"] = "static"
    # more candidate pools: the top_k stances planned with each of these cone margins (rad, each
    # at least the cone_margin below; the pose-confidence margin still applies), joined to the
    # cell's own top_k list (duplicates once)
    robust_cone_margins: Annotated[list[Annotated[Float, In(0, math.pi, hi_open=True)]], Field(max_length=16)] = []
    # which of the candidates certified within robust_tolerance of the best the selection returns:
    # "success" (the highest lower bound) or "cone_slack" (the one whose booms are furthest inside
    # their cones at the nominal poses: room for the body to move; rbmc.plan.stance.halving prefer)
    robust_prefer: Literal["success", "cone_slack"] = "success"
    # Constraints of the optimal planner and of the robust planner's candidates
    # (rbmc.plan.stance.margins); None / 0: off.
    chance_epsilon: Annotated[Float, In(0, 1, lo_open=True, hi_open=True)] | None = None
    cone_margin: Annotated[Float, In(0, math.pi, hi_open=True)] = 0.0  # rad
    max_reach: Annotated[Float, In(0, LIMITS["length"][1], lo_open=True)] | None = None  # m
    # a per-pair cone margin from the task's pose uncertainty: with this probability every boom of
    # the stance stays inside its cone at every sampled pose (rbmc.plan.stance.margins.pose_margins)
    pose_confidence: Annotated[Float, In(0, 1, lo_open=True, hi_open=True)] | None = None

    @model_validator(mode="after")
    def _robust_trials(self):
        if self.robust_max_trials < self.robust_first_trials:
            raise ValueError(f"planning.robust_max_trials: {self.robust_max_trials} is below "
                             f"planning.robust_first_trials ({self.robust_first_trials})")
        return self

    @model_serializer(mode="wrap")
    def _dump(self, handler, info):
        # Keys at their defaults are left out of the dump, so a config without them hashes
        # (rbmc.mc.run.cell_hash) and digests its plans as before they existed. The loader asks for
        # every key (context FULL_DUMP) to apply --set and sweep overrides.
        data = handler(self)
        if (info.context or {}).get(FULL_DUMP):
            return data
        for name in _PLANNING_OPTIONAL:
            if name in data and data[name] == type(self).model_fields[name].default:
                data.pop(name)
        return data


#: ``model_dump(context={FULL_DUMP: True})`` dumps every key, defaults included.
FULL_DUMP = "full"
#: Planning keys dumped only when set to a value other than their default (``Planning._dump``).
_PLANNING_OPTIONAL = ("top_k", "robust_confidence", "robust_first_trials", "robust_max_trials", "robust_tolerance",
                      "robust_score", "robust_cone_margins", "robust_prefer", "chance_epsilon", "cone_margin",
                      "max_reach", "pose_confidence")


class Evaluation(_Table):
    # trial poses per chunk; 0: 65536 on an accelerator, 8192 on a CPU (rbmc.mc.devices.AUTO_CHUNK)
    chunk_size: Annotated[Int, In(0, 10_000_000)] = 0
    dtype: Literal["auto", "float32", "float64"] = "auto"  # auto: float64 on CPU, float32 on GPU
    strength: Literal["limit-surface", "constant"] = "limit-surface"  # constant: mean t_max, stdev t_max/5
    cone_check: Bool = True
    progress: Bool = True
    shard: Bool = True  # split trial chunks across all local devices
    # host threads feeding trial chunks to the CPU (one compiled program runs per thread, so the
    # cores work on different chunks); 0: every core this process may use on a CPU backend, one
    # on an accelerator (whose single stream gains nothing from more)
    host_threads: Annotated[Int, In(0, 256)] = 0
    batch_cells: Bool = True  # evaluate the trials of sweep cells that are ready together in shared chunks
    # float32 runs only: trials decided within this many N (Nm) of a boundary (wrench margin,
    # tension vs strength), near a cone edge, or whose phase 1 ran out of iterations are
    # re-checked in float64, so float32 outcomes match the float64 reference; 0 disables it.
    refine_band: Annotated[Float, In(0, 1e3)] = 1e-2
    # trials re-checked together in float64 (one program shape, whatever the count; padded);
    # 0: 1024 on a CPU, 16384 on an accelerator (rbmc.mc.devices.AUTO_REFINE_CHUNK)
    refine_chunk: Annotated[Int, In(0, 1_000_000)] = 0


class Physics(_Table):
    """The dynamic check (rbmc.sim), run on the first ``max_trials`` statically successful trials
    of every group. Names follow rbmc.models.PhysicsOptions (which validates the combination, e.g.
    physics_hz / control_hz must be an integer)."""

    enabled: Bool = False
    max_trials: Annotated[Int, In(0, 10_000_000, lo_open=True)] = 1024
    duration: Annotated[Float, In(0, 3600, lo_open=True)] = 10.0
    physics_hz: Annotated[Float, In(0, 100_000, lo_open=True)] = 240.0
    control_hz: Annotated[Float, In(0, 10_000, lo_open=True)] = 60.0
    impulse_count: Annotated[Int, In(0, 1000)] = 2
    impulse_force: NonNegFloat = 3.0  # linear impulse per push, N s (3 N s = 0.3 m/s on the 10 kg body)
    impulse_torque: NonNegFloat = 0.3  # angular impulse per push, N m s
    vibration_force_std: NonNegFloat = 1.0  # band-limited vibration, stationary stdev per axis, N
    vibration_torque_std: NonNegFloat = 0.1  # Nm
    vibration_bandwidth: PositiveFloat = 2.0  # Hz
    position_tolerance: PositiveFloat = 0.05  # m
    orientation_tolerance_deg: Annotated[Float, In(0, 180, lo_open=True)] = 5.0
    settle_time: PositiveFloat = 2.0  # s
    dwell_time: NonNegFloat = 1.0  # s at each pose of a multi-pose task
    move_time: PositiveFloat = 4.0  # s between poses
    chunk_size: Annotated[Int, In(0, 10_000_000, lo_open=True)] = 4096


class Grid(_Table):
    """The grid of body positions (identity orientation) a workspace is evaluated on."""

    spacing: Annotated[Float, In(0.05, 20)] = 1.0  # m
    limits: Annotated[list[Annotated[list[Length], Field(min_length=2, max_length=2)]],
                      Field(min_length=3, max_length=3)] = [[-10.0, 10.0]] * 3  # [lo, hi] per axis, m

    @model_validator(mode="after")
    def _ordered(self):
        if any(lo >= hi for lo, hi in self.limits):
            raise ValueError(f"workspace.grid.limits: expected 3 [lo, hi] pairs with lo < hi, got {self.limits!r}")
        return self


class Variant(_Table):
    """One filter set of a workspace study (rbmc.workspace.WorkspaceOptions)."""

    name: Annotated[str, Field(min_length=1, max_length=200)]
    cone: Bool = False  # every boom inside its cone at the displaced pose
    cave: Literal["body", "center", "off"] = "center"  # body box / body centre inside the cave, or no check
    max_reach: Annotated[Float, In(0, LIMITS["size"][1], lo_open=True)] | None = None  # longest boom, m


#: Quality metrics a workspace study can report at the task pose (rbmc.workspace.quality).
METRICS = ("ball_radius", "task_polytope", "ellipsoid", "min_singular_value")


class WorkspaceStudy(_Table):
    """``rbmc workspace CONFIG`` (paper Fig. 6): the workspace of each planned stance of each cave,
    per morphology and filter variant. It reads [caves], [robot] and [planning] of the same config
    (the hold-against-gravity task at the origin; [tasks], [evaluation], [physics] are not used)."""

    grid: Grid = Grid()
    variants: Annotated[list[Variant], Field(min_length=1), AfterValidator(lambda v: _distinct_names(v))] = [
        Variant(name="paper")]
    cache_dir: Annotated[str, Field(min_length=1)] | None = None  # stance-plan cache folder (with planning.cache)
    # Monte-Carlo volume (rbmc.workspace.sample_volume) beside the grid's, per workspace: uniform
    # positions in the grid box, seeded by the cave seed; 0: off.
    samples: Annotated[Int, In(0, 10_000_000)] = 0
    metrics: Annotated[list[Literal[METRICS]], AfterValidator(_distinct)] = []
    metric_length: Annotated[Float, In(1e-6, LIMITS["size"][1])] = 1.0  # m: torques / L (ball radius, sigma_min)


def _distinct_names(variants: list) -> list:
    if len({v.name for v in variants}) != len(variants):
        raise ValueError("variant names must be unique")
    return variants


class Config(_Table):
    name: Annotated[str, Field(min_length=1, max_length=200, pattern=r"^[A-Za-z0-9_.\-]+$")] = "rbmc"
    seed: Annotated[Int, In(0, 2**31 - 1)] = 0
    output: str = "runs/default"
    caves: Caves = Caves()
    robot: RobotConfig = RobotConfig()
    tasks: Tasks = Tasks()
    planning: Planning = Planning()
    evaluation: Evaluation = Evaluation()
    physics: Physics = Physics()
    sweep: dict[str, Annotated[list, Field(min_length=1)]] = Field(default_factory=dict)
    workspace: WorkspaceStudy | None = None  # the [workspace] study section (rbmc workspace)

    @model_validator(mode="after")
    def _robust_margins_inside_the_cone(self):
        half = self.robot.cone_half_angle_deg
        bad = [m for m in self.planning.robust_cone_margins if math.degrees(m) >= half]
        if bad:
            raise ValueError(f"planning.robust_cone_margins: {bad!r} rad reach the cone half-angle "
                             f"(robot.cone_half_angle_deg = {half:g}); each must be in [0, {math.radians(half):.6g}) rad")
        return self

    @model_serializer(mode="wrap")
    def _dump(self, handler):
        # A config without a [workspace] section dumps (and so hashes, rbmc.mc.run.cell_hash) as
        # before the section existed.
        data = handler(self)
        if self.workspace is None:
            data.pop("workspace", None)
        return data

    @property
    def cone_half_angle(self) -> float:
        return math.radians(self.robot.cone_half_angle_deg)
