"""Shared test helpers: random stances and independent LP references."""

from __future__ import annotations

import os

import numpy as np
from scipy.optimize import linprog

DATA = os.path.join(os.path.dirname(__file__), "data")
SEED0_SITES = os.path.join(DATA, "original-seed0-20-sites.json")
SEED0_OPTIMAL = [4, 9, 12, 7, 15, 11, 14, 0]
SEED0_NAIVE = [7, 1, 4, 10, 11, 17, 8, 2]


def random_stance(rng: np.random.Generator, n_booms: int, radius: float = 10.0):
    """Random attachments (cube corners, cycled) and sites on a cylinder wall, random pose."""
    corners = 0.5 * np.array([[sx, sy, sz] for sx in (1, -1) for sy in (1, -1) for sz in (1, -1)], float)
    att = corners[np.arange(n_booms) % 8] * rng.uniform(0.7, 1.0, (n_booms, 1))
    theta = rng.uniform(0, 2 * np.pi, n_booms)
    x = rng.uniform(-15, 15, n_booms)
    sites = np.stack([x, radius * np.sin(theta), -radius * np.cos(theta)], 1)
    pos = rng.normal(0, 1.0, 3)
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    upper = rng.uniform(5.0, 30.0, n_booms)
    return att, sites, pos, q, upper


def lp_contains(gen: np.ndarray, w: np.ndarray) -> bool:
    """Is w in {gen @ t : 0 <= t <= 1}? (HiGHS LP feasibility, independent of the facet code)."""
    n = gen.shape[1]
    res = linprog(np.zeros(n), A_eq=gen, b_eq=w, bounds=[(0, 1)] * n, method="highs")
    return res.status == 0


def lp_ray_extent(gen: np.ndarray, w: np.ndarray, e: np.ndarray) -> float:
    """max{s >= 0 : w + s e in Z} by LP (maximise s s.t. gen t - s e = w, 0 <= t <= 1); -inf if infeasible."""
    n = gen.shape[1]
    c = np.zeros(n + 1)
    c[-1] = -1.0
    a_eq = np.concatenate([gen, -e[:, None]], axis=1)
    res = linprog(c, A_eq=a_eq, b_eq=w, bounds=[(0, 1)] * n + [(0, None)], method="highs")
    if res.status == 2:
        return -np.inf
    assert res.status == 0, res.message
    return float(res.x[-1])


def small_case(kind: str, morph: str, n_sites: int, seed: int):
    """A seeded (robot, cave, task) for enumeration tests: a hold, or a pick-and-place from
    (-1, 0, -3) to (1, 0, -3) m."""
    from rbmc.models import Robot, hold_task, pick_and_place_task, sample_cave

    robot = Robot(morphology=morph)
    cave = sample_cave(n_sites, seed)
    task = hold_task(robot) if kind == "hold" else pick_and_place_task(robot, pick=(-1.0, 0.0, -3.0),
                                                                        place=(1.0, 0.0, -3.0))
    return robot, cave, task


def batched_metric():
    """rbmc.wrench.stance_metric jitted and vmapped over (sites, upper) batches."""
    import jax

    from rbmc.wrench import stance_metric

    return jax.jit(jax.vmap(stance_metric, in_axes=(None, 0, 0, None, None, None, None)))

