"""From a validated config to the host-side models of one sweep cell: robots, caves, tasks.

The evaluator (rbmc.mc), ``rbmc plan`` and the dashboard (rebuilding a finished cell's caves and
tasks from its config.json) all build them here, so all three see the same models."""

from __future__ import annotations

import math

import numpy as np

from rbmc.config import Config
from rbmc.models import Cave, Robot, StrengthPriors, Task, cube_corners, hold_task, pick_and_place_task, sample_cave
from rbmc.vocab import FAMILY_INDEX, TaskFamily


def margin_args(cfg: Config) -> dict:
    """The constraint options of ``plan_stance`` from [planning], for the optimal planner (and
    the robust planner's candidates); all off (the defaults) gives the plans without them."""
    p = cfg.planning
    return dict(chance_epsilon=p.chance_epsilon, cone_margin=p.cone_margin, max_reach=p.max_reach,
                pose_confidence=p.pose_confidence)


def build_robot(cfg: Config, morphology: str) -> Robot:
    """The robot of a config's [robot] table with the given morphology."""
    r = cfg.robot
    corners = cube_corners(r.body_size)[: r.n_booms]
    return Robot(morphology=morphology, attachments=corners, cone_half_angle=math.radians(r.cone_half_angle_deg),
                 t_max=r.t_max, shoulder_moment=r.shoulder_moment, mass=r.mass, gravity=r.gravity,
                 body_size=np.full(3, r.body_size))


def build_caves(cfg: Config) -> list[Cave]:
    """The cell's caves: its sites file, or ``caves.count`` sampled caves (cave i seeded by seed + i)."""
    c = cfg.caves
    if c.sites_file is not None:
        return [Cave.load(c.sites_file, radius=c.radius, length=c.length)]
    seed = cfg.seed if c.seed is None else c.seed
    priors = StrengthPriors(**{k: tuple(v) for k, v in c.priors.model_dump().items()})
    return [sample_cave(c.sites, seed + i, radius=c.radius, length=c.length, normal_noise=c.normal_noise,
                        priors=priors) for i in range(c.count)]


def task_uncertainty(cfg: Config) -> dict:
    """The task-model variances of [tasks] as ``rbmc.models`` task keywords: wrench_var =
    wrench_std^2 (6,) (N^2, (Nm)^2), position_var = position_std^2 per axis (3,) (m^2),
    orientation_var = radians(orientation_std_deg)^2 (rad^2)."""
    t = cfg.tasks
    return dict(wrench_var=np.square(t.wrench_std), position_var=np.full(3, t.position_std**2),
                orientation_var=math.radians(t.orientation_std_deg) ** 2)


def build_tasks(cfg: Config, robot: Robot, family: str, cave_index: int) -> list[Task]:
    """The nominal tasks of one (cave, family), seeded by (seed, cave, family)."""
    t = cfg.tasks
    rng = np.random.default_rng([cfg.seed, cave_index, FAMILY_INDEX[family], 7])
    common = dict(**task_uncertainty(cfg), sigma=np.tile(t.sigma, 2), orientation_heuristic=t.orientation_heuristic,
                  object_mass=t.object_mass)
    tasks = []
    for _ in range(t.count):
        if family == TaskFamily.SINGLE_POSE.value:
            sp = t.single_pose
            pos = np.asarray(sp.position) + rng.uniform(-sp.position_range, sp.position_range, 3)
            tasks.append(hold_task(robot, position=pos, **common))
        else:
            pp = t.pick_and_place
            jitter = lambda: rng.uniform(-pp.position_range, pp.position_range, 3)  # noqa: E731
            tasks.append(pick_and_place_task(robot, pick=np.asarray(pp.pick) + jitter(),
                                             place=np.asarray(pp.place) + jitter(), lift=pp.lift, **common))
    return tasks
