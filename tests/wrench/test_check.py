"""The one-pass membership test (``rbmc.wrench.check``) against the reference ``facets`` +
``signed_distance`` + ``contains``: the same inside/outside decision on every trial (random
8-boom stances at sampled poses, wrenches constructed on a facet +- 1e-9 and at the tolerance
edge, detached and coplanar booms, 6 and 10 booms), the distance to a few ulps, re-checked
trials bitwise; and the decisions against HiGHS LPs (independent of both)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from helpers import lp_contains, random_stance
from rbmc.models import cube_corners
from rbmc.wrench import contains, default_tol, facets, signed_distance, unit_wrenches
from rbmc.wrench.check import check, fused_distance

jax.config.update("jax_enable_x64", True)

ULPS = 4.0  # |margin - reference| <= ULPS eps (scale + |w|) on trials that were not re-checked

_check = jax.jit(check, static_argnames="piece")
_ref = jax.jit(lambda g, w: (signed_distance(facets(g), w), contains(facets(g), w)))


def _sampled_poses(rng, b, n=8, spread=0.3):
    """b trials of 16 random stances, each at a pose sampled about its nominal one (as the
    Monte-Carlo kernels draw them): generators (b, 6, n) float64."""
    stances = [random_stance(rng, n) for _ in range(16)]
    k = rng.integers(0, 16, b)
    att = np.stack([stances[i][0] for i in k])
    sites = np.stack([stances[i][1] for i in k])
    pos = np.stack([stances[i][2] for i in k]) + rng.normal(0, spread, (b, 3))
    q = np.stack([stances[i][3] for i in k]) + rng.normal(0, 0.05, (b, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    upper = np.stack([stances[i][4] for i in k])
    g, _, _ = unit_wrenches(jnp.asarray(att), jnp.asarray(sites), jnp.asarray(pos), jnp.asarray(q))
    return np.asarray(g) * upper[:, None, :]


def _compare(gen, w, dtype, piece=None):
    """Assert check == reference on (gen, w) cast to dtype; returns the Check as numpy. With
    piece = the batch, the re-checked trials ran the reference at the batch's own shape: their
    margins must then be its bits (XLA's rounding varies with the shape, see rbmc.wrench.check)."""
    gen, w = jnp.asarray(gen, dtype), jnp.asarray(w, dtype)
    out = jax.tree.map(np.asarray, _check(gen, w, piece=piece))
    m_ref, in_ref = map(np.asarray, _ref(gen, w))
    np.testing.assert_array_equal(out.inside, in_ref)
    size = np.sum(np.linalg.norm(np.asarray(gen, float), axis=-2), -1) + np.linalg.norm(np.asarray(w, float), axis=-1)
    eps = np.finfo(dtype).eps
    both_inf = np.isinf(m_ref) & (m_ref == out.margin)
    err = np.where(both_inf, 0.0, np.abs(out.margin.astype(float) - m_ref.astype(float)) / (eps * size))
    assert np.max(err, initial=0.0) <= ULPS, np.max(err)
    if piece == len(w):
        np.testing.assert_array_equal(out.margin[out.recomputed], m_ref[out.recomputed])
    return out


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_same_decisions_on_a_large_batch_of_sampled_poses(dtype):
    rng = np.random.default_rng(11)
    b = 20000
    gen = _sampled_poses(rng, b)
    w = np.einsum("bkn,bn->bk", gen, rng.uniform(-0.15, 1.15, (b, 8)))  # about 3/4 inside
    out = _compare(gen, w, dtype)
    assert 0.5 < out.inside.mean() < 0.9
    if dtype == np.float64:
        assert out.recomputed.sum() == 0  # nothing that close to a decision at random
    else:
        assert 0 < out.recomputed.mean() < 0.02  # boundary trials (band ~1e-2 N) go the reference path


def _on_facets(rng, count):
    """Wrenches constructed on a facet of random 8-boom zonotopes: w = G t with t_i = 1 where
    a . g_i > 0, 0 where < 0, and t_i in (0.2, 0.8) on the facet's 5 generators; the facet's unit
    normal a and the reference tolerance. Returns gen (count, 6, 8), w, a (count, 6), tol (count,)."""
    gen = _sampled_poses(rng, count)
    f = facets(gen, xp=np)
    pick = np.array([rng.choice(np.flatnonzero(v)) for v in f.valid])
    a = f.normals[np.arange(count), pick]
    proj = np.einsum("bk,bkn->bn", a, gen)
    t = (proj > 0).astype(float)
    on = np.abs(proj) < 1e-9 * np.abs(proj).max(-1, keepdims=True)  # the facet's own generators
    assert np.all(on.sum(-1) == 5)
    t = np.where(on, rng.uniform(0.2, 0.8, t.shape), t)
    return gen, np.einsum("bkn,bn->bk", gen, t), a, np.asarray(default_tol(f, xp=np))


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_same_decisions_on_constructed_boundary_wrenches(dtype):
    rng = np.random.default_rng(12)
    gen, w, a, tol = _on_facets(rng, 400)
    scale = tol / (64 * np.finfo(np.float64).eps)
    tol_d = (64 * np.finfo(dtype).eps * scale)[:, None]
    offsets = [np.zeros((400, 1)), 1e-9 * np.ones((400, 1)), -1e-9 * np.ones((400, 1)),
               tol_d, tol_d * (1 + 1e-3), tol_d * (1 - 1e-3), 3 * tol_d]  # outward along the normal
    for off in offsets:
        _compare(gen, w + off * a, dtype, piece=len(w))


def test_edge_of_the_tolerance_is_re_checked():
    # On the facet pushed out by exactly the tolerance the decision is rounding: every such trial
    # must be flagged and decided by the reference.
    rng = np.random.default_rng(13)
    gen, w, a, tol = _on_facets(rng, 200)
    out = _compare(gen, w + tol[:, None] * a, np.float64, piece=len(w))
    assert out.recomputed.all()


def test_re_check_in_several_pieces():
    # 50 trials on the tolerance edge, re-checked 7 at a time. There the reference's own decision is
    # rounding, and XLA's rounding varies with the batch shape (see rbmc.wrench.check), so the
    # reference here is evaluated on the same pieces: rows 0-6, 7-13, .., 49 padded with itself.
    rng = np.random.default_rng(14)
    gen, w, a, tol = _on_facets(rng, 50)
    w = w + tol[:, None] * a
    out = jax.tree.map(np.asarray, _check(jnp.asarray(gen), jnp.asarray(w), piece=7))
    assert out.recomputed.all()
    rows = np.minimum(np.arange(56), 49).reshape(8, 7)
    for r in rows:
        m_ref, in_ref = map(np.asarray, _ref(jnp.asarray(gen[r]), jnp.asarray(w[r])))
        np.testing.assert_array_equal(out.inside[r], in_ref)
        np.testing.assert_array_equal(out.margin[r], m_ref)


@pytest.mark.parametrize("n", [5, 6, 10])
def test_other_boom_counts(n):
    rng = np.random.default_rng(15 + n)
    gen = _sampled_poses(rng, 2000, n)
    w = np.einsum("bkn,bn->bk", gen, rng.uniform(-0.15, 1.15, (2000, n)))
    _compare(gen, w, np.float64, piece=len(w))


def test_detached_and_coplanar_booms():
    rng = np.random.default_rng(16)
    gen = _sampled_poses(rng, 3000)
    gen[:1000, :, 6:] = 0.0  # two booms detached
    gen[1000:2000, 5, :] = 0.0  # no z-torque: rank 5, no interior
    gen[2000:, :, 1] = gen[2000:, :, 0] * 0.5  # two parallel generators
    w = np.einsum("bkn,bn->bk", gen, rng.uniform(-0.15, 1.15, (3000, 8)))
    w[1000:1500] = 0.0  # the origin: a vertex of every zonotope
    _compare(gen, w, np.float64, piece=len(w))
    _compare(gen, w, np.float32, piece=len(w))


def test_leading_axes_and_broadcast_wrench():
    rng = np.random.default_rng(17)
    gen = _sampled_poses(rng, 60).reshape(3, 20, 6, 8)
    w = np.array([0.0, 0.0, 20.0, 0.0, 0.0, 0.0])
    out = _check(jnp.asarray(gen), jnp.asarray(w))
    assert out.margin.shape == out.inside.shape == (3, 20)
    m_ref, in_ref = _ref(jnp.asarray(gen), jnp.broadcast_to(jnp.asarray(w), (3, 20, 6)))
    np.testing.assert_array_equal(np.asarray(out.inside), np.asarray(in_ref))
    np.testing.assert_allclose(np.asarray(out.margin), np.asarray(m_ref), rtol=0, atol=1e-11)


def test_decisions_match_lp():
    rng = np.random.default_rng(18)
    gen = _sampled_poses(rng, 300)
    w = np.einsum("bkn,bn->bk", gen, rng.uniform(-0.15, 1.15, (300, 8)))
    margin, _ = map(np.asarray, jax.jit(fused_distance)(jnp.asarray(gen), jnp.asarray(w)))
    out = _check(jnp.asarray(gen), jnp.asarray(w))
    clear = np.abs(margin) > 1e-9  # LP tolerances are ~1e-9
    assert clear.sum() > 290
    for i in np.flatnonzero(clear):
        assert bool(out.inside[i]) == lp_contains(gen[i], w[i]), i


def test_bad_shape_names_the_argument():
    with pytest.raises(ValueError, match="generators"):
        check(jnp.zeros((4, 6, 4)), jnp.zeros((4, 6)))
