"""The stance-planning instance in plain numpy: candidate (boom, site) pairs after the cone test,
their unit wrenches at every task pose, tension bounds and the task polytope.

Every planner (paper MILP, fast exact search, naive MILP, heuristic) works from one
``StanceProblem``, so they all see the same pruned pairs and the same numbers.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from rbmc.errors import InputError
from rbmc.models import Cave, Robot, Task

#: Slack on the cone test d.n >= cos(half angle): a pair exactly on the cone boundary is allowed
#: (the original's (d.n) A >= cos(angle) A admits it), float round-off must not flip that.
CONE_TOL = 1e-12


def _rotation(q: np.ndarray) -> np.ndarray:
    """Rotation matrix of a unit wxyz quaternion (4,) -> (3, 3) (numpy twin of rbmc.rotations)."""
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def pair_geometry(robot: Robot, cave: Cave, task: Task):
    """Directions, unit wrenches and cone cosines of every (boom, site) pair at every task pose.

    Returns:
      d: unit directions attachment -> site, world (n_poses, n_booms, n_sites, 3).
      g: unit wrenches [d; r x d], world, torque about the body origin (n_poses, n_booms, n_sites, 6).
      cos: d . (cone axis in the world) (n_poses, n_booms, n_sites).
    """
    n_poses = task.n_poses
    nb, ns = robot.n_booms, cave.n_sites
    d = np.empty((n_poses, nb, ns, 3))
    g = np.empty((n_poses, nb, ns, 6))
    cos = np.empty((n_poses, nb, ns))
    for p in range(n_poses):  # a handful of poses; the pair axes are vectorised
        rot = _rotation(task.quats[p])
        r = robot.attachments @ rot.T  # (nb, 3)
        delta = cave.positions[None, :, :] - (task.positions[p] + r)[:, None, :]
        dp = delta / np.linalg.norm(delta, axis=-1, keepdims=True)
        d[p] = dp
        g[p, ..., :3] = dp
        g[p, ..., 3:] = np.cross(np.broadcast_to(r[:, None, :], dp.shape), dp)
        cos[p] = np.einsum("bsk,bk->bs", dp, robot.cone_axes @ rot.T)
    return d, g, cos


@dataclasses.dataclass(frozen=True)
class StanceProblem:
    """One stance-planning instance (numpy, float64).

    Attributes:
      n_booms, n_sites: sizes.
      pairs: allowed (boom, site) pairs after the cone test at every pose, sorted by boom then site
        (n_pairs, 2) int.
      g: unit wrench of each pair at each pose (n_poses, 6, n_pairs).
      upper: tension bound t_max q of each pair, N (n_pairs,).
      quality: site quality q of every (boom, site) pair, in [0, 1] (n_booms, n_sites).
      cone_cos: d . n of each pair at the first pose (the naive objective) (n_pairs,).
      wrenches: task wrench per pose, N / Nm (n_poses, 6).
      directions: task polytope directions E_k (n_basis, 6).
      symmetric: every direction's negative is also a direction (then one kappa serves all k).
    """

    n_booms: int
    n_sites: int
    pairs: np.ndarray
    g: np.ndarray
    upper: np.ndarray
    quality: np.ndarray
    cone_cos: np.ndarray
    wrenches: np.ndarray
    directions: np.ndarray
    symmetric: bool

    @property
    def n_pairs(self) -> int:
        return int(self.pairs.shape[0])

    @property
    def n_poses(self) -> int:
        return int(self.g.shape[0])

    @property
    def boom_of(self) -> np.ndarray:
        return self.pairs[:, 0]

    @property
    def site_of(self) -> np.ndarray:
        return self.pairs[:, 1]

    def candidates(self, boom: int) -> np.ndarray:
        """Pair indices of one boom (its allowed sites in increasing order)."""
        return np.flatnonzero(self.pairs[:, 0] == boom)

    def pair_index(self) -> np.ndarray:
        """(n_booms, n_sites) int: pair index of (i, j), -1 where forbidden."""
        idx = -np.ones((self.n_booms, self.n_sites), dtype=np.int64)
        idx[self.pairs[:, 0], self.pairs[:, 1]] = np.arange(self.n_pairs)
        return idx

    def generators(self, assignment) -> np.ndarray:
        """Scaled generators u_i g_i of an assignment (site per boom) (n_poses, 6, n_booms)."""
        idx = self.pair_index()[np.arange(self.n_booms), np.asarray(assignment)]
        if np.any(idx < 0):
            raise InputError("assignment: uses a (boom, site) pair outside its cone")
        return self.g[:, :, idx] * self.upper[idx]

    def incidence(self) -> tuple[np.ndarray, np.ndarray]:
        """Boom-by-pair (n_booms, n_pairs) and site-by-pair (n_sites, n_pairs) 0/1 matrices."""
        n = self.n_pairs
        inc_b = np.zeros((self.n_booms, n))
        inc_b[self.boom_of, np.arange(n)] = 1.0
        inc_s = np.zeros((self.n_sites, n))
        inc_s[self.site_of, np.arange(n)] = 1.0
        return inc_b, inc_s


def is_symmetric(directions: np.ndarray, tol: float = 1e-12) -> bool:
    """True when -E_k is among the directions for every k."""
    diff = directions[:, None, :] + directions[None, :, :]
    return bool(np.all(np.min(np.max(np.abs(diff), axis=-1), axis=1) <= tol))


def build_problem(robot: Robot, cave: Cave, task: Task, quality: np.ndarray) -> StanceProblem:
    """Prune forbidden pairs (cone test at every task pose) and tabulate the rest.

    Args:
      quality: site quality per (boom, site) pair, in [0, 1] (n_booms, n_sites).
    """
    d, g, cos = pair_geometry(robot, cave, task)
    allowed = np.all(cos >= math.cos(robot.cone_half_angle) - CONE_TOL, axis=0)
    bi, sj = np.nonzero(allowed)  # row-major: sorted by boom, then site
    pairs = np.stack([bi, sj], axis=1).astype(np.int64)
    gp = np.ascontiguousarray(np.transpose(g[:, bi, sj, :], (0, 2, 1)))  # (P, 6, n_pairs)
    upper = robot.t_max * quality[bi, sj]
    return StanceProblem(
        n_booms=robot.n_booms, n_sites=cave.n_sites, pairs=pairs, g=gp, upper=np.asarray(upper, float),
        quality=np.asarray(quality, float), cone_cos=cos[0, bi, sj], wrenches=np.asarray(task.wrenches, float),
        directions=np.asarray(task.directions, float), symmetric=is_symmetric(task.directions),
    )
