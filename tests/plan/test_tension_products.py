"""The interior point's tiny per-instance products (`ipm.mv`, `tmv`, `vdot`, `gram`) in both of
their traced forms, `dot` and the CPU's summed form (`ipm.narrow_lanes`; `gram` sums float64 by
rows and float32 by a reduce), against numpy."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rbmc.plan.tension import ipm


@pytest.mark.parametrize("dtype,tol", [("float64", 1e-13), ("float32", 1e-5)])
@pytest.mark.parametrize("narrow", [False, True])
@pytest.mark.parametrize("p,q", [(8, 5), (8, 2), (3, 5), (1, 1)])
def test_products_match_numpy(narrow, p, q, dtype, tol):
    rng = np.random.default_rng(p * 10 + q)
    lanes = 7
    M = rng.normal(size=(lanes, p, q))
    w = rng.uniform(0.0, 3.0, size=(lanes, p))
    w[:, 0] = 0.0  # a detached boom's zero weight
    z = rng.normal(size=(lanes, q))
    y = rng.normal(size=(lanes, p))

    def products(M, w, z, y):
        return ipm.mv(M, z), ipm.tmv(M, y), ipm.vdot(y, y), ipm.gram(M, w), ipm.gram(M)

    with jax.enable_x64(True):
        args = [jnp.asarray(a, dtype) for a in (M, w, z, y)]
        if narrow:
            with ipm.narrow_lanes():  # the form is chosen when traced
                got = jax.jit(jax.vmap(products)).lower(*args).compile()(*args)
        else:
            got = jax.jit(jax.vmap(products))(*args)
    want = (np.einsum("bij,bj->bi", M, z), np.einsum("bij,bi->bj", M, y), np.einsum("bi,bi->b", y, y),
            np.einsum("bki,bk,bkj->bij", M, w, M), np.einsum("bki,bkj->bij", M, M))
    for g, e in zip(got, want):
        assert g.dtype == dtype
        np.testing.assert_allclose(np.asarray(g), e, rtol=tol, atol=tol)
