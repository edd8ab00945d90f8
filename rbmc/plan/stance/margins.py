"""Chance constraints and margins of the stance optimisation: per-(boom, site) restrictions that
keep the problem linear in the assignment, so every planner (the exact search included) stays
exact for the constrained problem.

Each option removes (boom, site) pairs or lowers a pair's tension bound u_e; the stance metric of
an assignment is then computed with the lowered bounds (generators u_e g_e), exactly as with site
qualities. All three are off by default (``Margins()``), and then the problem is returned
unchanged (the same object), so default plans are bit-identical to plans without this module.

- ``chance_epsilon`` (in (0, 1)): the tension bound of pair (i, j) is capped at the (1 - epsilon)
  lower bound of site j's pull-out strength along boom i's nominal pull direction (from the site
  towards the attachment point), mu(theta) - z_{1-eps} sigma(theta) with the limit surface of
  ``rbmc.models.limit_surface``, taken at the worst (lowest) of the task's nominal poses: a
  boom pulling at most that hard detaches with probability <= epsilon at each nominal pose (the
  site's strength is Gaussian with that mean and stdev). Pairs whose cap is <= 0 (pulled past 90
  degrees, or a weak site) are infeasible.
- ``cone_margin`` (rad, in [0, cone half-angle)): a pair is allowed only if its boom direction is
  at least ``cone_margin`` inside the boom's cone at every nominal pose:
  d . axis >= cos(half_angle - cone_margin) (the cone test of ``problem.build_problem`` with the
  half-angle shrunk by the margin, same round-off slack).
- ``max_reach`` (m, in (0, 1e6]): a pair is allowed only if the boom length |site - attachment|
  is <= max_reach at every nominal pose (the original code's 20 m reach).
- ``pose_confidence`` (in (0, 1)): a cone margin per pair and pose derived from the task's pose
  uncertainty (``pose_margins``), used where it exceeds ``cone_margin``: with probability >=
  pose_confidence over a trial's sampled poses (``rbmc.models.task.sample_task_instances``:
  position + N(0, position_var), rotation by N(0, orientation_var) about a random axis, each pose
  independently), every boom of any stance built from the allowed pairs stays inside its cone at
  every sampled pose.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from rbmc._validate import LIMITS, number
from rbmc.errors import InputError
from rbmc.models import Cave, Robot, Task
from rbmc.plan.stance.problem import CONE_TOL, StanceProblem, _rotation, pair_geometry


@dataclasses.dataclass(frozen=True)
class Margins:
    """The constraint options (module docstring); None / 0 = off."""

    chance_epsilon: float | None = None
    cone_margin: float = 0.0
    max_reach: float | None = None
    pose_confidence: float | None = None

    @property
    def active(self) -> bool:
        return (self.chance_epsilon is not None or self.cone_margin > 0 or self.max_reach is not None
                or self.pose_confidence is not None)

    def key(self) -> dict:
        """What the stance cache's key needs (only called when ``active``)."""
        return {"chance_epsilon": self.chance_epsilon, "cone_margin": self.cone_margin, "max_reach": self.max_reach,
                "pose_confidence": self.pose_confidence}


def check_margins(robot: Robot, chance_epsilon=None, cone_margin=0.0, max_reach=None,
                  pose_confidence=None) -> Margins:
    """Validated ``Margins``; InputError naming the option and its allowed range."""
    if chance_epsilon is not None:
        chance_epsilon = number("chance_epsilon", chance_epsilon, lo=0.0, hi=1.0, lo_open=True, hi_open=True)
    if cone_margin is None:
        cone_margin = 0.0
    cone_margin = number("cone_margin", cone_margin, lo=0.0, hi=float(robot.cone_half_angle), hi_open=True,
                         unit="rad")
    if max_reach is not None:
        max_reach = number("max_reach", max_reach, lo=0.0, hi=LIMITS["length"][1], lo_open=True, unit="m")
    if pose_confidence is not None:
        pose_confidence = number("pose_confidence", pose_confidence, lo=0.0, hi=1.0, lo_open=True, hi_open=True)
    return Margins(chance_epsilon, cone_margin, max_reach, pose_confidence)


def pose_bounds(task: Task, confidence: float) -> tuple[float, float]:
    """(rho m, phi rad): with probability >= confidence, every pose of one sampled trial is
    displaced by |dp| <= rho and rotated by an angle <= phi. Union bound over the n_poses poses
    and, per pose, half the risk to the angle (two-sided normal quantile) and half to the position
    (a two-sided quantile per axis, 3 axes): rho = z_p sqrt(sum position_var),
    phi = min(pi, z_a sqrt(orientation_var))."""
    from rbmc.stats import z_two_sided

    alpha = (1.0 - confidence) / task.n_poses
    z_a = z_two_sided(1.0 - alpha / 2)
    z_p = z_two_sided(1.0 - alpha / 6)
    rho = z_p * math.sqrt(float(np.sum(task.position_var)))
    phi = min(math.pi, z_a * math.sqrt(float(task.orientation_var)))
    return rho, phi


def pose_margins(robot: Robot, cave: Cave, task: Task, confidence: float) -> np.ndarray:
    """Cone margin of every pair at every nominal pose, rad (n_poses, n_booms, n_sites).

    A sampled pose moves the attachment point by dp + (R - I) R0 r (|.| <= rho + 2 sin(phi / 2) |r|,
    ``pose_bounds``) and rotates the cone axis by R (angle <= phi). By the triangle inequality on
    the sphere, the angle between the sampled boom direction and the sampled axis exceeds the
    nominal one by at most phi + asin(min(1, (rho + 2 sin(phi / 2) |r|) / L)), L the nominal boom
    length: a boom that far inside its cone at the nominal pose stays inside (pi when L <= the
    displacement: no margin is enough)."""
    rho, phi = pose_bounds(task, confidence)
    r = np.linalg.norm(robot.attachments, axis=-1)  # (nb,)
    shift = rho + 2.0 * math.sin(phi / 2.0) * r  # (nb,)
    out = np.empty((task.n_poses, robot.n_booms, cave.n_sites))
    for p in range(task.n_poses):
        att = task.positions[p] + robot.attachments @ _rotation(task.quats[p]).T
        L = np.linalg.norm(cave.positions[None] - att[:, None], axis=-1)  # (nb, ns)
        ratio = shift[:, None] / np.maximum(L, 1e-300)
        out[p] = np.where(ratio < 1.0, phi + np.arcsin(np.minimum(ratio, 1.0)), math.pi)
    return out


def chance_caps(robot: Robot, cave: Cave, task: Task, epsilon: float) -> np.ndarray:
    """Tension cap of every (boom, site) pair, N (n_booms, n_sites): the (1 - epsilon) lower bound
    of the site's strength along the boom's pull direction, minimum over the nominal poses (may
    be <= 0)."""
    import jax
    import jax.numpy as jnp

    from rbmc.models import limit_surface as ls

    d, _, _ = pair_geometry(robot, cave, task)  # (P, nb, ns, 3)
    with jax.enable_x64(True):
        theta = ls.pull_angle(jnp.asarray(-d), jnp.asarray(cave.normals)[None, None])
        mu, sigma = ls.strength(theta, cave.normal_force[None, None], cave.transverse_force[None, None],
                                cave.normal_stdev[None, None], cave.transverse_stdev[None, None])
        lcb = np.asarray(ls.lower_bound(mu, sigma, 1.0 - epsilon), dtype=np.float64)
    return np.min(lcb, axis=0)


def reach_lengths(robot: Robot, cave: Cave, task: Task) -> np.ndarray:
    """Boom length of every (boom, site) pair, longest over the nominal poses, m (n_booms, n_sites)."""
    out = np.zeros((robot.n_booms, cave.n_sites))
    for p in range(task.n_poses):
        att = task.positions[p] + robot.attachments @ _rotation(task.quats[p]).T  # (nb, 3)
        out = np.maximum(out, np.linalg.norm(cave.positions[None] - att[:, None], axis=-1))
    return out


def pair_limits(robot: Robot, cave: Cave, task: Task, margins: Margins):
    """(allowed (n_booms, n_sites) bool, cap (n_booms, n_sites) N or None) of the options: which
    pairs the options allow (before the plain cone test) and the chance caps."""
    allowed = np.ones((robot.n_booms, cave.n_sites), bool)
    cap = None
    if margins.pose_confidence is not None:
        _, _, cos = pair_geometry(robot, cave, task)
        m = np.maximum(pose_margins(robot, cave, task, margins.pose_confidence), margins.cone_margin)
        inside = robot.cone_half_angle - m  # the shrunk half-angle per (pose, boom, site)
        lim = np.where(inside >= 0, np.cos(np.maximum(inside, 0.0)) - CONE_TOL, np.inf)
        allowed &= np.all(cos >= lim, axis=0)
    elif margins.cone_margin > 0:
        _, _, cos = pair_geometry(robot, cave, task)
        lim = math.cos(robot.cone_half_angle - margins.cone_margin) - CONE_TOL
        allowed &= np.all(cos >= lim, axis=0)
    if margins.max_reach is not None:
        allowed &= reach_lengths(robot, cave, task) <= margins.max_reach
    if margins.chance_epsilon is not None:
        cap = chance_caps(robot, cave, task, margins.chance_epsilon)
        allowed &= cap > 0
    return allowed, cap


def restrict(prob: StanceProblem, robot: Robot, cave: Cave, task: Task, margins: Margins) -> StanceProblem:
    """``prob`` with the options applied: pairs they forbid removed, tension bounds capped
    (u_e = min(t_max q_e, cap_e)) and qualities lowered to match (q = u / t_max). Returns ``prob``
    itself when no option is on."""
    if not margins.active:
        return prob
    if (prob.n_booms, prob.n_sites) != (robot.n_booms, cave.n_sites):
        raise InputError("restrict: the problem was not built for this robot and cave")
    allowed, cap = pair_limits(robot, cave, task, margins)
    keep = allowed[prob.boom_of, prob.site_of]
    bi, sj = prob.boom_of[keep], prob.site_of[keep]
    quality = np.array(prob.quality, float)
    upper = prob.upper[keep]
    if cap is not None:
        quality = np.minimum(quality, np.maximum(cap, 0.0) / robot.t_max)
        upper = np.minimum(upper, cap[bi, sj])
    return dataclasses.replace(
        prob, pairs=np.ascontiguousarray(prob.pairs[keep]), g=np.ascontiguousarray(prob.g[:, :, keep]),
        upper=np.asarray(upper, float), quality=quality, cone_cos=prob.cone_cos[keep])
