"""The cable geometry stage (``kernels.geometry``) decides membership at each trial's sampled pose
exactly as the reference ``facets`` + ``contains`` of its own generators G diag(upper) does, and
its margin is the reference's ``signed_distance`` to a few ulps (float64 and float32)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from helpers import random_stance
from rbmc.mc import kernels
from rbmc.models import cube_corners
from rbmc.wrench import contains, facets, signed_distance

jax.config.update("jax_enable_x64", True)


def _groups(rng, count, n=8):
    att = cube_corners()
    rows = [random_stance(rng, n) for _ in range(count)]
    sites = np.stack([r[1] for r in rows])
    upper = np.stack([r[4] for r in rows])
    axes = np.tile(att / np.linalg.norm(att, axis=1, keepdims=True), (count, 1, 1))
    ones = np.ones((count, n))
    return kernels.Groups(
        task=np.zeros(count, np.int32), sites=sites, normals=-sites / np.linalg.norm(sites, axis=-1, keepdims=True),
        fn=40 * ones, ft=30 * ones, sn=5 * ones, st=4 * ones, upper=upper, attachments=np.tile(att, (count, 1, 1)),
        cone_axes=axes, t_max=np.full(count, 30.0), shoulder=np.zeros(count), cos_cone=np.full(count, 0.0),
        cone_check=np.zeros(count, bool), constant_strength=np.zeros(count, bool), refine_band=np.zeros(count))


@pytest.mark.parametrize("dtype", [np.float64, np.float32])
def test_cable_geometry_matches_reference_at_sampled_poses(dtype):
    rng = np.random.default_rng(21)
    groups = _groups(rng, 8)
    n_trials, steps = 4000, 2
    gi = rng.integers(0, 8, n_trials).astype(np.int32)
    q = np.array([1.0, 0, 0, 0]) + rng.normal(0, 0.05, (n_trials, steps, 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    s = kernels.Samples(positions=rng.normal(0, 0.3, (n_trials, steps, 3)), quats=q,
                        wrenches=np.zeros((n_trials, steps, 6)),
                        z=rng.normal(size=(n_trials, 8)))
    def cast(tree):  # float arrays to dtype, index and flag arrays as they are
        return jax.tree.map(lambda x: jnp.asarray(x, dtype) if np.asarray(x).dtype == np.float64 else x, tree)

    groups, s = cast(groups), cast(s)
    stage = jax.jit(lambda gr, i, smp: kernels.geometry("cable", gr, i, smp))
    # wrenches G diag(upper) t at the sampled pose itself, t partly outside [0, 1]: both outcomes
    gen = stage(groups, jnp.asarray(gi), s).G * groups.upper[gi][:, None, None, :]
    t = jnp.asarray(rng.uniform(-0.15, 1.15, (n_trials, steps, 8)), dtype)
    s = s._replace(wrenches=jnp.einsum("npkb,npb->npk", gen, t))
    g = stage(groups, jnp.asarray(gi), s)
    gen = g.G * g.upper[:, None, None, :]
    f = jax.jit(facets)(gen)
    inside = np.asarray(contains(f, s.wrenches))
    np.testing.assert_array_equal(np.asarray(g.inside), inside)
    assert 0.2 < inside.mean() < 0.8
    ref = np.asarray(signed_distance(f, s.wrenches), np.float64)
    size = np.sum(np.linalg.norm(np.asarray(gen, np.float64), axis=-2), -1) + np.linalg.norm(
        np.asarray(s.wrenches, np.float64), axis=-1)
    err = np.abs(np.asarray(g.margin, np.float64) - ref) / (np.finfo(dtype).eps * size)
    assert err.max() <= 4.0
