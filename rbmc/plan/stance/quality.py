"""Site quality q in [0, 1] per (boom, site) pair: the fraction of t_max the planner may count on.

``unit``: all ones (the original code). ``limit-surface``: the lower confidence bound of the
site's pull-out force along the nominal pull direction of that boom (from the site towards the
attachment point, at the first task pose), over t_max, clipped to [0, 1]
(``rbmc.models.limit_surface.site_quality``).
"""

from __future__ import annotations

import numpy as np

from rbmc._validate import number
from rbmc.errors import InputError
from rbmc.models import Cave, Robot, Task

QUALITIES = ("unit", "limit-surface")


def check_quality(quality: str) -> str:
    name = str(quality).strip().lower().replace("_", "-")
    if name not in QUALITIES:
        raise InputError(f"quality: {quality!r} is not one of {list(QUALITIES)}")
    return name


def site_qualities(robot: Robot, cave: Cave, task: Task, quality: str = "unit", *,
                   confidence: float = 0.95) -> np.ndarray:
    """Quality of every (boom, site) pair, (n_booms, n_sites) in [0, 1]."""
    quality = check_quality(quality)
    if quality == "unit":
        return np.ones((robot.n_booms, cave.n_sites))
    confidence = number("confidence", confidence, lo=0.0, hi=1.0, lo_open=True, hi_open=True)
    import jax
    import jax.numpy as jnp

    from rbmc.models import limit_surface as ls
    from rbmc.plan.stance.problem import pair_geometry

    d, _, _ = pair_geometry(robot, cave, task.replace(positions=task.positions[:1], quats=task.quats[:1],
                                                      wrenches=task.wrenches[:1]))
    pull = -d[0]  # (n_booms, n_sites, 3): the boom pulls the gripper off the wall towards the robot
    with jax.enable_x64(True):
        theta = ls.pull_angle(jnp.asarray(pull), jnp.asarray(cave.normals)[None])
        mu, sigma = ls.strength(theta, cave.normal_force[None], cave.transverse_force[None],
                                cave.normal_stdev[None], cave.transverse_stdev[None])
        q = ls.site_quality(mu, sigma, robot.t_max, confidence)
        return np.asarray(q, dtype=np.float64)
