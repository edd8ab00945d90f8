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

    @property
    def active(self) -> bool:
        return self.chance_epsilon is not None or self.cone_margin > 0 or self.max_reach is not None

    def key(self) -> dict:
        """What the stance cache's key needs (only called when ``active``)."""
        return {"chance_epsilon": self.chance_epsilon, "cone_margin": self.cone_margin, "max_reach": self.max_reach}


def check_margins(robot: Robot, chance_epsilon=None, cone_margin=0.0, max_reach=None) -> Margins:
    """Validated ``Margins``; InputError naming the option and its allowed range."""
    if chance_epsilon is not None:
        chance_epsilon = number("chance_epsilon", chance_epsilon, lo=0.0, hi=1.0, lo_open=True, hi_open=True)
    if cone_margin is None:
        cone_margin = 0.0
    cone_margin = number("cone_margin", cone_margin, lo=0.0, hi=float(robot.cone_half_angle), hi_open=True,
                         unit="rad")
    if max_reach is not None:
        max_reach = number("max_reach", max_reach, lo=0.0, hi=LIMITS["length"][1], lo_open=True, unit="m")
    return Margins(chance_epsilon, cone_margin, max_reach)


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
    if margins.cone_margin > 0:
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
