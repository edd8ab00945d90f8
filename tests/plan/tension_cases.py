"""Random tension-planner instances for tests/plan/test_tension.py (seeded numpy, no JAX).

Geometry: the 1 m cube body (corners (+-0.5)^3; extra attachment points on its faces for more
than 8 booms), a random pose in the cave, grasp sites on the radius-10 cylinder wall (half of the
instances) or along random directions (the other half). Wrenches are made feasible by
construction (w = G t + [0; tau] with t strictly inside the box), then pushed towards or past
the boundary by the caller for near-infeasible cases.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

CORNERS = np.array([[sx, sy, sz] for sx in (0.5, -0.5) for sy in (0.5, -0.5) for sz in (0.5, -0.5)])
N_PAD = 12


def attachment_points(rng, n):
    pts = CORNERS[rng.permutation(8)][: min(n, 8)]
    if n > 8:
        extra = rng.uniform(-0.5, 0.5, size=(n - 8, 3))
        face = rng.integers(0, 3, size=n - 8)
        extra[np.arange(n - 8), face] = rng.choice([-0.5, 0.5], size=n - 8)
        pts = np.concatenate([pts, extra])
    return pts


def wrench_basis(rng, n, cylinder: bool):
    """G (6, n) for a random pose: columns [d_i; r_i x d_i], world frame."""
    R = Rotation.random(random_state=rng).as_matrix()
    p = np.array([rng.uniform(-10, 10), *rng.uniform(-4, 4, size=2)])
    r = attachment_points(rng, n) @ R.T  # attachment minus body origin, world frame
    if cylinder:
        ang = rng.uniform(0, 2 * np.pi, size=n)
        sites = np.stack([p[0] + rng.uniform(-15, 15, size=n), 10 * np.cos(ang), 10 * np.sin(ang)], 1)
        d = sites - (p + r)
    else:
        d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return np.concatenate([d.T, np.cross(r, d).T], axis=0)


def instances(seed: int, count: int, boom: bool, n_detached_max: int = 0):
    """dict of stacked arrays padded to N_PAD booms (padding = detached, upper 0)."""
    rng = np.random.default_rng(seed)
    out = {k: [] for k in ("G", "w", "upper", "mu", "sigma", "shoulder", "n")}
    for k in range(count):
        n = int(rng.integers(6, 13))
        G = wrench_basis(rng, n, cylinder=(k % 2 == 0))
        upper = 30.0 * rng.uniform(0.3, 1.0, size=n)
        n_det = int(rng.integers(0, n_detached_max + 1)) if n_detached_max else 0
        if n_det:
            upper[rng.choice(n, size=n_det, replace=False)] = 0.0
        n_att = int(np.sum(upper > 0))
        shoulder = 1.0 * n_att
        t_in = upper * rng.uniform(0.05, 0.95, size=n)
        w = G @ t_in
        if boom:
            tau = rng.normal(size=3)
            w[3:] += tau / np.linalg.norm(tau) * shoulder * rng.uniform(0, 0.9)
        pad = N_PAD - n
        out["G"].append(np.pad(G, ((0, 0), (0, pad))))
        out["w"].append(w)
        out["upper"].append(np.pad(upper, (0, pad)))
        out["mu"].append(np.pad(rng.uniform(15, 45, size=n), (0, pad), constant_values=30.0))
        out["sigma"].append(np.pad(rng.uniform(2, 10, size=n), (0, pad), constant_values=6.0))
        out["shoulder"].append(shoulder)
        out["n"].append(n)
    return {k: np.asarray(v) for k, v in out.items()}
