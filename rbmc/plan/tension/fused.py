"""The tension planner's interior-point loop as ONE GPU kernel (Pallas, Triton), float32.

Under XLA each iteration of the vmapped loop is some tens of kernels, each reading and writing
its operands for the whole batch in GPU memory, and the loop runs to the batch's slowest
instance (lane compaction, `solver._compacted_loop`, re-packs the unfinished ones at the price
of one compiled copy of the iteration per stage). Here a kernel program takes `BLOCK` instances,
keeps their problem data and iterate in registers, and runs `lanes.masked_step` until every one
of them has converged, frozen or spent `max_iter`: memory is touched once on entry and once on
exit, and a block stops at its own slowest instance, so the work follows the instances' own
iteration counts at the granularity of a block. The step is `rbmc.plan.tension.lanes`'s, the
unrolled form of `ipm.step` (same formulas; tests/plan/test_tension_fused.py holds the two to
the same iterates and plans).

`interior_point` is a drop-in for the batched loop of `solver` (array form in and out, one
leading batch axis). Elsewhere than on a GPU it runs in Pallas' interpreter (tests only: slow).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from rbmc.plan.tension import lanes
from rbmc.plan.tension.ipm import Problem, State, Tol, running

BLOCK = 128
"""Instances per kernel program (one per GPU thread at `NUM_WARPS` warps)."""
NUM_WARPS = 4


def interior_point(d: Problem, st: State, *, phase1: bool, boom: bool, max_iter: int, tol: Tol,
                   interpret: bool | None = None) -> State:
    """`ipm.interior_point` over a batch (d, st: array form, one leading batch axis B), every
    block of `BLOCK` instances iterated in one kernel program; the finished State, array form.

    interpret: run Pallas' interpreter (default: unless the default backend is a GPU)."""
    from jax.experimental import pallas as pl
    from jax.experimental.pallas import triton as pl_triton

    if interpret is None:
        interpret = jax.default_backend() != "gpu"
    B = st.it.shape[0]
    Bp = -(-B // BLOCK) * BLOCK
    ud, us = lanes.unroll(d), lanes.unroll(st)
    us = us._replace(done=us.done.astype(jnp.int32), converged=us.converged.astype(jnp.int32))
    d_leaves, d_tree = jax.tree_util.tree_flatten(ud)
    s_leaves, s_tree = jax.tree_util.tree_flatten(us)
    nd, ns = len(d_leaves), len(s_leaves)

    def pad(a):  # copies of the last instance: valid data, discarded below
        return jnp.pad(a, (0, Bp - B), mode="edge") if Bp > B else a

    def kernel(*refs):
        dk = jax.tree_util.tree_unflatten(d_tree, [r[...] for r in refs[:nd]])
        sk = jax.tree_util.tree_unflatten(s_tree, [r[...] for r in refs[nd:nd + ns]])
        sk = sk._replace(done=sk.done != 0, converged=sk.converged != 0)

        def go(s):  # any instance of the block still running (Triton has no reduce_or)
            return jnp.max(running(s, max_iter).astype(jnp.int32)) > 0

        sk = jax.lax.while_loop(
            go, lambda s: lanes.masked_step(dk, s, phase1=phase1, boom=boom, tol=tol, max_iter=max_iter), sk)
        sk = lanes.finish(dk, sk, phase1=phase1, boom=boom, tol=tol)
        sk = sk._replace(done=sk.done.astype(jnp.int32), converged=sk.converged.astype(jnp.int32))
        for r, v in zip(refs[nd + ns:], jax.tree_util.tree_leaves(sk)):
            r[...] = v

    spec = pl.BlockSpec((BLOCK,), lambda i: (i,))
    out = pl.pallas_call(
        kernel,
        out_shape=[jax.ShapeDtypeStruct((Bp,), a.dtype) for a in s_leaves],
        grid=(Bp // BLOCK,),
        in_specs=[spec] * (nd + ns),
        out_specs=[spec] * ns,
        compiler_params=pl_triton.CompilerParams(num_warps=NUM_WARPS, num_stages=1),
        interpret=interpret,
        name=f"tension_ipm_phase{1 if phase1 else 2}_{'boom' if boom else 'cable'}",
    )(*[pad(a) for a in d_leaves], *[pad(a) for a in s_leaves])
    fin = jax.tree_util.tree_unflatten(s_tree, [a[:B] for a in out])
    fin = fin._replace(done=fin.done != 0, converged=fin.converged != 0)
    return lanes.roll_state(fin)
