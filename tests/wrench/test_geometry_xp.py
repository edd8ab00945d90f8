"""One zonotope geometry for JAX and numpy: every ``rbmc.wrench`` function run with xp=numpy
equals the same function with xp=jax.numpy (float64) on random, degenerate and zero-column
generator sets; the shared SPD solve equals numpy.linalg.solve; the numpy ray extents and exit
facets agree with HiGHS LPs (an independent reference)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from helpers import lp_ray_extent, random_stance
from rbmc.wrench import (
    cholesky_solve, contains, default_tol, exit_facets, facets, is_degenerate, polytope_metric, ray_extent,
    signed_distance, unit_wrenches,
)

jax.config.update("jax_enable_x64", True)

RTOL = 1e-12
DIRS = np.concatenate([np.eye(6), -np.eye(6)]) * np.array([1.0, 1.0, 1.0, 0.3, 0.3, 0.3])


def _random(rng, b, n):
    gens = []
    for _ in range(b):
        att, sites, pos, q, upper = random_stance(rng, n)
        g, _, _ = unit_wrenches(jnp.asarray(att), jnp.asarray(sites), jnp.asarray(pos), jnp.asarray(q))
        gens.append(np.asarray(g) * upper[None, :])
    return np.stack(gens)  # (b, 6, n)


def _generator_sets():
    rng = np.random.default_rng(7)
    out = {"random-8": _random(rng, 32, 8), "random-6": _random(rng, 16, 6), "random-10": _random(rng, 8, 10),
           "gaussian-8": rng.normal(size=(32, 6, 8)) * 30.0}
    flat = _random(rng, 8, 8)
    flat[:, 5] = 0.0  # no z-torque: rank 5
    out["rank-5"] = flat
    out["force-only"] = np.concatenate([rng.normal(size=(8, 3, 8)), np.zeros((8, 3, 8))], axis=1)  # rank 3
    zero = _random(rng, 8, 8)
    zero[:, :, [1, 4]] = 0.0  # detached booms
    out["zero-columns"] = zero
    dup = _random(rng, 8, 8)
    dup[:, :, 3] = dup[:, :, 2]  # two booms on one line of action
    out["parallel-columns"] = dup
    return out


SETS = _generator_sets()


def _close(a, b, scale=1.0):
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    assert a.shape == b.shape
    np.testing.assert_array_equal(np.isfinite(a), np.isfinite(b))
    np.testing.assert_array_equal(a[~np.isfinite(a)], b[~np.isfinite(b)])
    fin = np.isfinite(a)
    np.testing.assert_allclose(a[fin], b[fin], rtol=RTOL, atol=RTOL * scale)


def _wrenches(rng, gen):
    t = rng.uniform(-0.1, 1.1, gen.shape[:1] + gen.shape[-1:])
    return np.einsum("bij,bj->bi", gen, t)


@pytest.mark.parametrize("complete", [False, True])
@pytest.mark.parametrize("name", sorted(SETS))
def test_numpy_and_jax_geometry_are_equal(name, complete):
    gen = SETS[name]
    rng = np.random.default_rng(len(name))
    w = _wrenches(rng, gen)
    fj = facets(jnp.asarray(gen), complete=complete)
    fn = facets(gen, complete=complete, xp=np)
    assert isinstance(fn.normals, np.ndarray) and fn.normals.dtype == np.float64
    np.testing.assert_array_equal(np.asarray(fj.valid), fn.valid)
    scale = float(np.max(np.asarray(fj.scale)))
    for a, b in zip(fj, fn):
        _close(a, b, scale)
    np.testing.assert_array_equal(np.asarray(is_degenerate(jnp.asarray(gen))), is_degenerate(gen, xp=np))
    _close(default_tol(fj), default_tol(fn, xp=np))
    _close(signed_distance(fj, jnp.asarray(w)), signed_distance(fn, w, xp=np), scale)
    np.testing.assert_array_equal(np.asarray(contains(fj, jnp.asarray(w))), contains(fn, w, xp=np))
    for e in DIRS[:4]:
        for widen in (False, True):
            _close(ray_extent(fj, jnp.asarray(w), jnp.asarray(e), widen_exit=widen),
                   ray_extent(fn, w, e, widen_exit=widen, xp=np), scale)
        xj, xn = exit_facets(fj, jnp.asarray(w), jnp.asarray(e)), exit_facets(fn, w, e, xp=np)
        _close(xj.extent, xn.extent, scale)
        np.testing.assert_array_equal(np.asarray(xj.feasible), xn.feasible)
        np.testing.assert_array_equal(np.asarray(xj.exit_finite), xn.exit_finite)
        for field, lower in (("exit", False), ("entry", True)):
            ij, i_n = np.asarray(getattr(xj, field)), getattr(xn, field)
            # The same facet, or (tied facets of degenerate sets) one that bounds the ray equally.
            diff = ij != i_n
            if diff.any():
                assert complete or name in ("rank-5", "force-only", "parallel-columns"), name
                _close(_bound(fn, w, e, ij, lower)[diff], _bound(fn, w, e, i_n, lower)[diff], scale)
    _close(polytope_metric(fj, jnp.asarray(w), jnp.asarray(DIRS)), polytope_metric(fn, w, DIRS, xp=np), scale)


def _bound(f, w, e, idx, lower):
    """The widened ray bound (h(a) + tol - a . w) / (a . e) of oriented facet idx (...) of f (numpy)."""
    a = np.concatenate([f.normals, -f.normals], axis=-2)
    h = np.concatenate([f.hi, -f.lo], axis=-1) + default_tol(f, xp=np)[..., None]
    a_i = np.take_along_axis(a, idx[..., None, None], -2)[..., 0, :]
    h_i = np.take_along_axis(h, idx[..., None], -1)[..., 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (h_i - np.sum(a_i * w, -1)) / (a_i @ e)
    return np.where(np.isfinite(s), s, -np.inf if lower else np.inf)


def test_numpy_ray_extents_and_exit_facets_match_lp():
    gen = SETS["random-8"][:12]
    rng = np.random.default_rng(3)
    w = _wrenches(rng, gen)
    f = facets(gen, xp=np)
    n_feasible = 0
    for i in range(gen.shape[0]):
        fi = type(f)(*(x[i] for x in f))
        for e in DIRS:
            ref = lp_ray_extent(gen[i], w[i], e)
            got = float(ray_extent(fi, w[i], e, xp=np))
            x = exit_facets(fi, w[i], e, xp=np)
            if not np.isfinite(ref):
                assert got == -np.inf and not bool(x.feasible)
                continue
            n_feasible += 1
            assert got == pytest.approx(ref, rel=1e-7, abs=1e-7)
            assert float(x.extent) == pytest.approx(ref, rel=1e-7, abs=1e-7)
            # the exit facet is tight at the exit point: its oriented normal a has a . e > 0 and
            # a . (w + s e) equals its support
            a = np.concatenate([fi.normals, -fi.normals])[int(x.exit)]
            h = np.sum(np.maximum(a @ gen[i], 0.0))
            assert a @ e > 0
            assert a @ (w[i] + ref * e) == pytest.approx(h, rel=1e-7, abs=1e-7)
    assert n_feasible > 30


@pytest.mark.parametrize("k", [1, 2, 4, 7, 13])
def test_cholesky_solve_matches_numpy_solve(k):
    rng = np.random.default_rng(k)
    for _ in range(5):
        a = rng.normal(size=(k, k))
        m = a @ a.T + 0.1 * np.eye(k)
        rhs = rng.normal(size=(k, 3))
        got = np.asarray(cholesky_solve(jnp.asarray(m), jnp.asarray(rhs), 0.0))
        ref = np.linalg.solve(m, rhs)
        np.testing.assert_allclose(got, ref, rtol=1e-10, atol=1e-10 * np.abs(ref).max())


def test_cholesky_solve_floors_a_singular_matrix():
    m = np.diag([4.0, 0.0, 1.0])  # singular: the floored pivot gives a large finite step, never NaN
    x = np.asarray(cholesky_solve(jnp.asarray(m), jnp.asarray(np.ones((3, 1))), 1e-12))
    assert np.all(np.isfinite(x))
    assert x[0, 0] == pytest.approx(0.25) and x[2, 0] == pytest.approx(1.0) and x[1, 0] > 1e10
