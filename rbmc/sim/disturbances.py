"""Disturbance models (pure JAX, seeded): random impulses and band-limited vibration wrenches.

Impulses: ``impulse_count`` per trial, each a linear impulse of ``impulse_force`` N s and an angular
impulse of ``impulse_torque`` N m s about the body centre, in independent uniformly random
directions, at a time uniform in the options' impulse window. The rollout applies an impulse J as
the wrench J / physics_dt during the one physics step that contains its time.

Vibration: per axis, a first-order low-pass (Ornstein-Uhlenbeck) process x advanced at the
control rate, x' = a x + sqrt(1 - a^2) s n with a = exp(-2 pi f_c dt_c), n ~ N(0, 1): stationary
stdev s, -3 dB bandwidth f_c; held between control steps. Its noise is drawn from
fold_in(trial key, control step index), so a trial's vibration does not depend on the batch.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from rbmc.models.physics import PhysicsOptions


def _unit(key, shape, dtype):
    v = jax.random.normal(key, shape + (3,), dtype)
    return v / jnp.maximum(jnp.linalg.norm(v, axis=-1, keepdims=True), 1e-30)


def sample_impulses(key, options: PhysicsOptions, dtype=jnp.float32):
    """Random impulses of one trial.

    Returns:
      times: s (impulse_count,); impulses: (impulse_count, 6) = (linear N s; angular N m s), world.
    """
    k_t, k_f, k_m = jax.random.split(key, 3)
    n = options.impulse_count
    lo, hi = options.impulse_window
    times = jax.random.uniform(k_t, (n,), dtype, lo, hi)
    lin = options.impulse_force * _unit(k_f, (n,), dtype)
    ang = options.impulse_torque * _unit(k_m, (n,), dtype)
    return times, jnp.concatenate([lin, ang], axis=-1)


def impulse_wrench(step, times, impulses, physics_dt):
    """Wrench (6,) of the impulses whose time falls in physics step ``step`` (int)."""
    hit = jnp.floor(times / physics_dt).astype(jnp.int32) == step
    return jnp.sum(jnp.where(hit[:, None], impulses, 0.0), axis=0) / physics_dt


def vibration_scale(options: PhysicsOptions, dtype=jnp.float32):
    """(a, b (6,)) of the OU update x' = a x + b n at the control rate."""
    a = math.exp(-2.0 * math.pi * options.vibration_bandwidth * options.control_dt)
    std = jnp.array([options.vibration_force] * 3 + [options.vibration_torque] * 3, dtype)
    return jnp.asarray(a, dtype), math.sqrt(1.0 - a * a) * std


def vibration_init(key, options: PhysicsOptions, dtype=jnp.float32):
    """Stationary initial vibration wrench (6,), N / Nm."""
    std = jnp.array([options.vibration_force] * 3 + [options.vibration_torque] * 3, dtype)
    return std * jax.random.normal(jax.random.fold_in(key, -1 & 0x7FFFFFFF), (6,), dtype)


def vibration_step(x, key, control_index, a, b):
    """Advance the vibration wrench x (6,) by one control step."""
    n = jax.random.normal(jax.random.fold_in(key, control_index), (6,), x.dtype)
    return a * x + b * n
