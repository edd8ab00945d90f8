"""3D scene data of a cell's caves (numpy): wall wireframe, sites and their quality, task poses and
the planned stances' boom lines. Rebuilt from the cell's resolved config, exactly as the evaluator
built them (rbmc.scenario), for at most ``max_caves`` caves."""

from __future__ import annotations

import dataclasses

import numpy as np


@dataclasses.dataclass
class CaveScene:
    """index: cave index in the cell. wall: list of (k, 3) polylines, m. sites (S, 3) m;
    quality (S,) in [0, 1]: best site quality any boom sees from the first task's first pose
    (limit-surface lower confidence bound over t_max, the planner's own measure).
    tasks: family -> list of (positions (P, 3), quats (P, 4) WXYZ).
    stances: (family, task, planner) -> boom segments (n, 2, 3) from body corners at the first
    pose to the assigned sites, m."""

    index: int
    wall: list
    sites: np.ndarray
    quality: np.ndarray
    tasks: dict
    stances: dict
    body_size: float


def wall_wireframe(radius: float, length: float, center, axis, rings: int = 9, lines: int = 16,
                   segments: int = 48) -> list[np.ndarray]:
    """Polylines on the cylinder wall: ``rings`` circles along the axis and ``lines`` axial lines."""
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    helper = np.array([0.0, 0.0, 1.0]) if abs(axis[2]) < 0.9 else np.array([1.0, 0.0, 0.0])
    u = np.cross(axis, helper)
    u /= np.linalg.norm(u)
    v = np.cross(axis, u)
    center = np.asarray(center, float)
    ang = np.linspace(0, 2 * np.pi, segments + 1)
    out = []
    for x in np.linspace(-length / 2, length / 2, rings):
        out.append(center + x * axis + radius * (np.cos(ang)[:, None] * u + np.sin(ang)[:, None] * v))
    for a in np.linspace(0, 2 * np.pi, lines, endpoint=False):
        rim = radius * (np.cos(a) * u + np.sin(a) * v)
        out.append(np.stack([center - length / 2 * axis + rim, center + length / 2 * axis + rim]))
    return out


def body_points(attachments: np.ndarray, position, quat) -> np.ndarray:
    """Attachment points in the world, (..., n, 3) m, for body poses (position (..., 3), quat
    WXYZ (..., 4)); the rotation is rbmc.rotations.quat_to_matrix, evaluated in float64."""
    import jax

    from rbmc.rotations import quat_to_matrix

    with jax.enable_x64(True):
        R = np.asarray(quat_to_matrix(np.asarray(quat, np.float64)), np.float64)
    return np.asarray(position, float)[..., None, :] + np.einsum("...ij,nj->...ni", R, np.asarray(attachments, float))


def pair_quality(attachments, position, quat, cave, t_max: float, confidence: float) -> np.ndarray:
    """Limit-surface site quality of every (boom, site) pair at one body pose, (n_booms, n_sites)
    in [0, 1]: rbmc.models.limit_surface.site_quality of the pull direction site -> attachment
    (float64; the planner's own measure, checked against rbmc.plan.stance.quality in the tests)."""
    import jax

    from rbmc.models import limit_surface as ls

    corners = body_points(attachments, position, quat)  # (n, 3)
    pull = corners[:, None, :] - cave.positions[None]  # site -> attachment
    pull /= np.linalg.norm(pull, axis=-1, keepdims=True)
    with jax.enable_x64(True):
        theta = ls.pull_angle(pull, np.asarray(cave.normals, np.float64)[None])
        mu, sigma = ls.strength(theta, cave.normal_force[None], cave.transverse_force[None],
                                cave.normal_stdev[None], cave.transverse_stdev[None])
        return np.asarray(ls.site_quality(mu, sigma, t_max, confidence), np.float64)


def cave_scenes(config: dict, stances: list, max_caves: int = 4, max_tasks: int = 3) -> list[CaveScene]:
    """Scenes of the first ``max_caves`` caves of a cell (resolved cell config dict)."""
    from rbmc.config.schema import Config
    from rbmc.scenario import build_caves, build_robot, build_tasks

    cfg = Config.model_validate(config)
    k = min(cfg.caves.count, max_caves)
    cfg_k = cfg.model_copy(update={"caves": cfg.caves.model_copy(update={"count": k})})
    caves = build_caves(cfg_k)  # cave i is seeded by seed + i: the first k equal the evaluator's
    robot = build_robot(cfg, "cable")
    by_key = {(int(s["cave"]), s["family"], int(s["task"]), s["planner"]): s for s in stances}
    scenes = []
    for ci, cave in enumerate(caves):
        tasks, lines = {}, {}
        quality = None
        for family in cfg.tasks.families:
            ts = build_tasks(cfg, robot, family, ci)[:max_tasks]
            tasks[family] = [(np.asarray(t.positions), np.asarray(t.quats)) for t in ts]
            for ti, t in enumerate(ts):
                if quality is None:
                    quality = pair_quality(robot.attachments, t.positions[0], t.quats[0], cave, robot.t_max,
                                           cfg.planning.confidence).max(axis=0)
                corners = body_points(robot.attachments, t.positions[0], t.quats[0])
                for planner in cfg.planning.planners:
                    s = by_key.get((ci, family, ti, planner))
                    if s is None or not s.get("assignment") or min(s["assignment"]) < 0:
                        continue
                    a = np.asarray(s["assignment"], int)
                    lines[family, ti, planner] = np.stack([corners[: a.size], cave.positions[a]], axis=1)
        scenes.append(CaveScene(index=ci, wall=wall_wireframe(cave.radius, cave.length, cave.center, cave.axis),
                                sites=np.asarray(cave.positions), quality=quality if quality is not None
                                else np.ones(cave.n_sites), tasks=tasks, stances=lines,
                                body_size=cfg.robot.body_size))
    return scenes
