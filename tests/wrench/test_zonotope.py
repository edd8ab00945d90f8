"""The closed-form zonotope wrench space against independent references: HiGHS LPs for
membership and ray extents, Qhull's facets for distances, hand-derived cases for degeneracy."""

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial import ConvexHull

from helpers import lp_contains, lp_ray_extent, random_stance
from rbmc.wrench import contains, facets, is_degenerate, ray_extent, signed_distance, unit_wrenches

# Membership is compared only outside this band around the boundary (LP tolerances are ~1e-9).
BAND = 1e-9
# Ray extents and distances: closed form vs LP/Qhull, float64.
RTOL = 1e-7

_facets = jax.jit(facets)
_dist = jax.jit(lambda g, w: signed_distance(facets(g), w))
_ray = jax.jit(lambda g, w, e: ray_extent(facets(g), w, e))


def _generators(rng, n):
    att, sites, pos, q, upper = random_stance(rng, n)
    g, _, _ = unit_wrenches(jnp.asarray(att), jnp.asarray(sites), jnp.asarray(pos), jnp.asarray(q))
    return np.asarray(g) * upper[None, :]


def test_membership_matches_lp_on_1000_stances():
    rng = np.random.default_rng(1)
    checked = 0
    n_in = 0
    for i in range(1000):
        n = 6 + i % 5  # 6..10 booms
        gen = _generators(rng, n)
        # Mix of interior and exterior wrenches: combinations with coefficients partly outside [0, 1].
        w = gen @ rng.uniform(-0.15, 1.15, n)
        d = float(_dist(gen, w))
        if abs(d) <= BAND:
            continue
        assert (d > 0) == lp_contains(gen, w), (i, d)
        checked += 1
        n_in += d > 0
    assert checked > 950 and 100 < n_in < checked - 100  # both outcomes well represented


def test_ray_extent_matches_lp():
    rng = np.random.default_rng(2)
    for i in range(300):
        n = 6 + i % 5
        gen = _generators(rng, n)
        w = gen @ rng.uniform(-0.1, 1.1, n)
        e = rng.normal(size=6)
        s = float(_ray(gen, w, e))
        ref = lp_ray_extent(gen, w, e)
        if np.isinf(ref):
            # infeasible per LP: the closed form must agree unless w sits on the boundary band
            assert s == -np.inf or abs(float(_dist(gen, w))) < BAND, (i, s)
        else:
            assert s == pytest.approx(ref, rel=RTOL, abs=1e-9), i


def test_signed_distance_matches_qhull_facets():
    # Qhull builds the hull of all 2^n vertex sums independently; inside, the distance to the
    # boundary is min over facets of the offset; outside, both give minus the largest violation.
    rng = np.random.default_rng(3)
    for i in range(40):
        n = 6 + i % 3
        gen = _generators(rng, n)
        verts = np.array([gen @ np.array(b, float) for b in itertools.product([0, 1], repeat=n)])
        hull = ConvexHull(verts)
        for _ in range(5):
            w = gen @ rng.uniform(-0.1, 1.1, n)
            ref = -np.max(hull.equations[:, :6] @ w + hull.equations[:, 6])
            assert float(_dist(gen, w)) == pytest.approx(ref, rel=RTOL, abs=1e-9)


def test_vmap_over_a_batch_of_stances():
    rng = np.random.default_rng(4)
    gens = np.stack([_generators(rng, 8) for _ in range(16)])
    ws = np.einsum("bij,bj->bi", gens, rng.uniform(0, 1, (16, 8)))
    inside = jax.vmap(lambda g, w: contains(facets(g), w))(gens, ws)
    assert inside.shape == (16,) and bool(jnp.all(inside))  # convex combinations lie inside


def test_octahedral_six_cable_stance_analytic():
    # Six unit generators +-e_x, +-e_y, +-e_z in force space with torques along the same axes:
    # g = [e; e] and [-e; e]. Then Z = {sum t_i g_i} and the point w = sum g_i / 2 is its centre.
    e = np.eye(3)
    gen = np.concatenate([np.concatenate([e, -e], 1), np.concatenate([e, e], 1)], 0)  # (6, 6)
    centre = gen.sum(axis=1) / 2
    # A parallelotope: the distance from the centre to facet S = |det| / (2 |a_S|) for the opposite generator.
    inv = np.linalg.inv(gen)
    expected = min(0.5 / np.linalg.norm(inv[k]) for k in range(6))
    assert float(_dist(gen, centre)) == pytest.approx(expected, rel=1e-12)
    assert lp_contains(gen, centre)


def test_degenerate_generators_need_complete_mode():
    rng = np.random.default_rng(5)
    for n in (1, 3, 5):  # fewer than 6 booms: never spans R^6
        gen = _generators(rng, n)
        assert bool(is_degenerate(gen))
        f = facets(gen, complete=True)
        inside = gen @ rng.uniform(0.1, 0.9, n)
        assert bool(contains(f, inside))
        assert lp_contains(gen, inside)
        # In the span but outside the box: t = 1.5 on one generator.
        t = rng.uniform(0.1, 0.9, n)
        t[0] = 1.5
        outside_in_span = gen @ t
        assert not lp_contains(gen, outside_in_span) and not bool(contains(f, outside_in_span))
        off_span = inside + 0.5 * np.linalg.svd(gen, full_matrices=True)[0][:, -1]
        assert not bool(contains(f, off_span))
        assert np.all(np.isfinite(np.asarray(f.normals)))


def test_coplanar_rank_deficient_stance_is_exact():
    # 8 generators all with zero torque: a 3-D zonotope in force space (rank 3 < 6).
    rng = np.random.default_rng(6)
    forces = rng.normal(size=(3, 8))
    gen = np.concatenate([forces, np.zeros((3, 8))], 0)
    assert bool(is_degenerate(gen))
    f = facets(gen, complete=True)
    for _ in range(200):
        w = gen @ rng.uniform(-0.3, 1.3, 8)
        d = float(signed_distance(f, w))
        assert np.isfinite(d) and d <= 1e-12  # no interior in R^6
        if abs(d) > 1e-9:
            assert lp_contains(gen, w) == (d > -1e-9)
    w_torque = np.array([0, 0, 0, 0, 0, 1e-3])
    assert not bool(contains(f, gen @ np.full(8, 0.5) + w_torque))


def test_all_booms_detached_holds_only_zero():
    gen = np.zeros((6, 8))
    f = facets(gen, complete=True)
    assert bool(contains(f, np.zeros(6)))
    assert not bool(contains(f, np.array([0, 0, 1e-6, 0, 0, 0])))
    assert float(ray_extent(f, np.zeros(6), np.eye(6)[2])) == 0.0
    assert np.all(np.isfinite(np.asarray(f.lo))) and np.all(np.isfinite(np.asarray(f.hi)))
