"""Test-session settings: float64 for the reference paths (the GPU float32 path is checked
against it separately) and a fixed hypothesis profile so CI runs are bounded and repeatable."""

import os

import jax
from hypothesis import HealthCheck, settings

jax.config.update("jax_enable_x64", True)

settings.register_profile(
    "rbmc", deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow], max_examples=60
)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "rbmc"))

DATA = os.path.join(os.path.dirname(__file__), "data")
