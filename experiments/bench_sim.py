"""Benchmark: MJX body-steps per second with the tension planner in the loop.

    python experiments/bench_sim.py                      # CPU default: batches 1e3, 1e4
    python experiments/bench_sim.py --sizes 1000 10000 100000 --duration 1.0   # e.g. on a GPU

Each row times one jitted ``rollout_batch`` over ``size`` trials of the seed-0 20-site cave's
optimal stance (hold task with the default wrench noise, one random impulse and vibration on, so
the planner does real work), after a separate compile. body-steps/s = size * physics steps / run
time (best of ``--repeats``). A second row per size, ``physics_only``, replaces the planner by
constant tensions: the cost of MJX alone. Device-agnostic: runs on whatever JAX's default backend
is (float32). Writes results/bench/sim.json (or --out).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
import typing

import jax
import jax.numpy as jnp
import numpy as np

from rbmc.models import Cave, Robot, hold_task
from rbmc.results.provenance import provenance
from rbmc.sim import PhysicsOptions, make_sim_model, make_trials
from rbmc.sim.controller import default_planner
from rbmc.sim.rollout import _rollout_batch

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CAVE_FILE = os.path.join(ROOT, "tests", "data", "original-seed0-20-sites.json")
OPTIMAL = np.array([4, 9, 12, 7, 15, 11, 14, 0])


class _Plan(typing.NamedTuple):
    t: jax.Array
    tau: jax.Array
    feasible: jax.Array


def constant_planner(G, w, upper, mu, sigma, shoulder=None):
    """Fixed mid-range tensions (no solve): isolates the cost of the physics."""
    return _Plan(0.5 * upper, jnp.zeros(3, G.dtype), jnp.asarray(True))


def versions() -> dict:
    import mujoco

    from rbmc.sim._mjx import mjx  # noqa: F401

    out = {"python": platform.python_version(), "jax": jax.__version__, "mujoco": mujoco.__version__}
    try:
        from importlib.metadata import version

        out["mujoco-mjx"] = version("mujoco-mjx")
        out["jaxlib"] = version("jaxlib")
    except Exception:  # noqa: BLE001 (metadata missing on a carried install)
        pass
    return out


def bench_one(model, options, trials, planner, repeats: int) -> dict:
    t0 = time.perf_counter()
    compiled = _rollout_batch.lower(model, trials, options, planner).compile()
    compile_s = time.perf_counter() - t0
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = compiled(model, trials)
        jax.block_until_ready(out)
        times.append(time.perf_counter() - t0)
    best = min(times)
    n = trials.sites.shape[0]
    return {
        "compile_s": round(compile_s, 3), "run_s": round(best, 4), "run_s_all": [round(t, 4) for t in times],
        "body_steps_per_s": n * options.n_steps / best, "control_steps_per_s": n * options.n_control / best,
        "held_fraction": float(np.mean(np.asarray(out.outcome) == 0)),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[1000, 10000], help="batch sizes (trials)")
    ap.add_argument("--duration", type=float, default=0.5, help="simulated seconds per trial (short horizons)")
    ap.add_argument("--control-rate", type=float, default=60.0, help="Hz (physics at 240 Hz)")
    ap.add_argument("--chunk", type=int, default=None, help="chunk size (default: the batch size, one vmap)")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--no-physics-only", action="store_true", help="skip the constant-tension rows")
    ap.add_argument("--out", default=os.path.join(ROOT, "results", "bench", "sim.json"))
    ap.add_argument("--note", default="", help="free text stored in the JSON (e.g. 'shared 2-core machine')")
    args = ap.parse_args(argv)
    for s in args.sizes:
        if s < 1:
            raise ValueError(f"--sizes: every batch size must be >= 1, got {s}")

    cave = Cave.load(CAVE_FILE)
    robot = Robot()
    model = make_sim_model(robot, cave)
    task = hold_task(robot)
    planner = default_planner()
    rows = []
    for size in args.sizes:
        options = PhysicsOptions(duration=args.duration, control_rate=args.control_rate, settle_time=0.0,
                                 impulse_count=1, impulse_force=2.0, impulse_start=0.0,
                                 vibration_force=0.5, vibration_torque=0.05, chunk_size=args.chunk or size)
        trials = make_trials(model, options, cave, OPTIMAL, task, size, jax.random.PRNGKey(size))
        kinds = [("planner", planner)] + ([] if args.no_physics_only else [("physics_only", constant_planner)])
        for kind, pl in kinds:
            r = bench_one(model, options, trials, pl, args.repeats)
            r = {"kind": kind, "batch": size, "physics_steps": options.n_steps, "control_steps": options.n_control,
                 "chunk_size": options.chunk_size, **r}
            rows.append(r)
            print(f"{kind:13s} batch {size:>7d}: {r['body_steps_per_s']:.3e} body-steps/s "
                  f"(run {r['run_s']:.3f} s, compile {r['compile_s']:.1f} s)", flush=True)
    dev = jax.devices()[0]
    record = {
        "benchmark": "rbmc.sim rollout_batch, MJX free body + tension planner in the loop",
        "provenance": provenance(),
        "note": args.note, "machine": platform.node(), "processor": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(), "backend": jax.default_backend(), "device": str(dev),
        "device_kind": getattr(dev, "device_kind", ""), "n_devices": jax.device_count(), "versions": versions(),
        "dtype": str(jnp.zeros(()).dtype), "physics_dt": 1.0 / 240.0, "control_rate": args.control_rate,
        "duration_s": args.duration, "task": "seed-0 20-site cave, optimal stance, hold task, 1 impulse 2 N s, "
        "vibration 0.5 N / 0.05 Nm at 2 Hz", "rows": rows,
    }
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    with open(args.out, "w") as f:
        json.dump(record, f, indent=1)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
