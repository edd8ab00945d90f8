"""Test-session settings: float64 for the reference paths (the GPU float32 path is checked
against it separately) and a fixed hypothesis profile so CI runs are bounded and repeatable."""

import gc
import os

import jax
import pytest
from hypothesis import HealthCheck, settings

jax.config.update("jax_enable_x64", True)

settings.register_profile(
    "rbmc", deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow], max_examples=60
)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "rbmc"))

DATA = os.path.join(os.path.dirname(__file__), "data")


@pytest.fixture(autouse=True, scope="module")
def _release_compiled_programs():
    """Drop every compiled program after each test module. The evaluator keeps its stage
    programs for the life of the process (rbmc.mc.programs.PROGRAMS) and JAX keeps its own jit
    caches; over the ~1000 tests of one pytest process they added up to over 5 GB of host memory,
    and twice here the whole-suite process died near its end (a segfault in the C++ unwinder, then
    a crash without a traceback) while every module passed on its own. Tests that check reuse do
    it within one module."""
    yield
    from rbmc.mc.programs import PROGRAMS

    PROGRAMS.clear()
    jax.clear_caches()
    gc.collect()
