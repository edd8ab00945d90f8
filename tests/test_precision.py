"""Every float32 matrix product rbmc traces is a true float32 one (rbmc.precision).

On NVIDIA Ampere and later GPUs JAX's default float32 dot is TensorFloat-32 (10-bit mantissa).
These tests read the lowered programs' StableHLO (the same on every device): each dot_general
of a public kernel, of an evaluator program and of a physics rollout must carry HIGHEST
precision, also when the caller's own default is the fastest one ("bfloat16")."""

from __future__ import annotations

import os
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rbmc.mc.programs import ProgramCache
from rbmc.models import cube_corners
from rbmc.plan.tension import solve_tensions
from rbmc.precision import full_precision
from rbmc.wrench import check, contains, facets, shoulder_margin, signed_distance, unit_wrenches

CAVE_FILE = os.path.join(os.path.dirname(os.path.abspath(__file__)), "data", "original-seed0-20-sites.json")
DOT = re.compile(r"stablehlo\.dot_general[^\n]*")


def _dots(lowered_text: str) -> tuple[int, int]:
    """(dot_generals, those with HIGHEST precision on both operands) in a StableHLO module."""
    lines = DOT.findall(lowered_text)
    return len(lines), sum("precision = [HIGHEST, HIGHEST]" in line for line in lines)


def _stance(b: int):
    rng = np.random.default_rng(3)
    th = rng.uniform(0, 2 * np.pi, (b, 8))
    sites = np.stack([rng.uniform(-15, 15, (b, 8)), 10 * np.sin(th), -10 * np.cos(th)], -1)
    q = rng.normal(size=(b, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    f32 = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
    return f32(cube_corners()), f32(sites), f32(rng.normal(0, 0.5, (b, 3))), f32(q)


def _geometry_and_tensions(att, sites, pos, quat):
    g, _, _ = unit_wrenches(att, sites, pos, quat)
    gen = g * 20.0
    w = jnp.broadcast_to(jnp.asarray([0, 0, 37.1, 0, 0, 0], jnp.float32), gen.shape[:-2] + (6,))
    f = facets(gen)
    margin = shoulder_margin(jax.tree_util.tree_map(lambda x: x[0], f), w[0], 5.0).lower
    plan = solve_tensions(g, w, 20.0, 30.0, 6.0, 5.0)
    return check(gen, w).margin, contains(f, w), signed_distance(f, w), margin, plan.t


@pytest.mark.parametrize("caller_default", [None, "bfloat16"])
def test_public_kernels_trace_true_float32_products(caller_default):
    args = _stance(4)
    with jax.default_matmul_precision(caller_default):
        text = jax.jit(_geometry_and_tensions).lower(*args).as_text()
    total, highest = _dots(text)
    assert total >= 10  # rotations, facets, supports, the interior point's Newton systems
    assert highest == total


def test_unwrapped_products_follow_the_callers_default():
    """The control: a product outside rbmc's kernels is left to the caller's setting."""
    a = jnp.ones((3, 3), jnp.float32)
    with jax.default_matmul_precision("bfloat16"):
        plain = jax.jit(lambda x: x @ x).lower(a).as_text()
        wrapped = jax.jit(full_precision(lambda x: x @ x)).lower(a).as_text()
    assert _dots(plain) == (1, 0)
    assert _dots(wrapped) == (1, 1)


def test_evaluator_programs_are_lowered_with_true_float32_products():
    a = jnp.ones((4, 3, 3), jnp.float32)
    cache = ProgramCache()
    with jax.default_matmul_precision("bfloat16"):
        program, _ = cache.get("bmm", lambda x: jnp.einsum("bij,bjk->bik", x, x), (), (a,))
    hlo = program.as_text()
    dots = [line for line in hlo.splitlines() if " dot(" in line]
    assert dots and all("operand_precision={highest,highest}" in line for line in dots)


def test_physics_rollout_traces_true_float32_products():
    """MJX's own products too: the rollout program (planner in the loop) is traced in scope."""
    pytest.importorskip("mujoco")
    from rbmc.models import Cave, Robot

    with jax.enable_x64(False):  # the float32 program, as the evaluator's float32 runs trace it
        _lower_rollout(Cave.load(CAVE_FILE), Robot())


def _lower_rollout(cave, robot):
    from rbmc.models import hold_task
    from rbmc.sim import PhysicsOptions, make_sim_model, make_trials
    from rbmc.sim.rollout import _rollout_batch
    from rbmc.plan.tension import solve_tensions as planner

    opts = PhysicsOptions(duration=0.3, settle_time=0.1, impulse_count=0, impulse_start=0.05, impulse_end=0.2)
    model = make_sim_model(robot, cave, dtype=jnp.float32)
    task = hold_task(robot, wrench_var=np.zeros(6))
    trials = make_trials(model, opts, cave, np.array([4, 9, 12, 7, 15, 11, 14, 0]), task, 2, jax.random.PRNGKey(1),
                         sample_task=False, strength_z=jnp.zeros((2, 8), jnp.float32))
    with jax.default_matmul_precision("bfloat16"):
        text = _rollout_batch.lower(model, trials, opts, planner).as_text()
    total, highest = _dots(text)
    assert total > 0 and highest == total
