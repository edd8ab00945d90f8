"""True float32 matrix products on every device, without touching process-wide JAX state.

JAX's default precision for a float32 ``dot`` / ``einsum`` / ``@`` is the device's fastest: on
NVIDIA Ampere and later GPUs (A100, H100, H200) that is TensorFloat-32, which rounds each operand
to a 10-bit mantissa (relative error ~1e-3) before the product. rbmc's kernels are not neural
networks: a rotation applied to the attachment points, a facet normal against a wrench, or an
interior-point Newton step done in TF32 moves margins by ~1e-3 N per N and makes float32 GPU
outcomes differ from float32 CPU outcomes (where every product is a true float32 one). So every
rbmc kernel is traced with ``precision="highest"`` (true float32 on GPUs, the 6-pass bfloat16
algorithm on TPUs; float64 products are unaffected everywhere).

``full_precision`` wraps the function that is traced, so the setting holds inside any caller's
``jax.jit`` and whatever ``jax_default_matmul_precision`` the caller has chosen; nothing outside
the wrapped call changes. The evaluator's programs (``rbmc.mc.programs``) are lowered inside
``matmul_scope()`` as well."""

from __future__ import annotations

import functools
from typing import Callable, TypeVar

import jax

MATMUL_PRECISION = "highest"

F = TypeVar("F", bound=Callable)


def matmul_scope():
    """A context in which every traced float32 product is a true float32 product."""
    return jax.default_matmul_precision(MATMUL_PRECISION)


def full_precision(fn: F) -> F:
    """``fn`` traced with true float32 products (``matmul_scope``); same signature and result."""

    @functools.wraps(fn)
    def wrapped(*args, **kwargs):
        with matmul_scope():
            return fn(*args, **kwargs)

    return wrapped  # type: ignore[return-value]
