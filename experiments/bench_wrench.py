"""Geometric checks per second: the exact zonotope membership test (facets from all 5-subsets,
support function, signed distance) for a batch of random 8-boom stances at random poses.

    python experiments/bench_wrench.py [--sizes 1e4 1e5 1e6] [--dtypes float32 float64]

Writes results/bench/wrench[-<device>].json. One check = one (stance, pose, wrench) membership test
with its margin, the unit of the Monte-Carlo geometric stage."""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import jax
import jax.numpy as jnp
import numpy as np

from rbmc.results.provenance import provenance
from rbmc.wrench import facets, signed_distance, unit_wrenches
from rbmc.models import cube_corners

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def check(att, sites, pos, quat, upper, w):
    g, _, _ = unit_wrenches(att, sites, pos, quat)
    return signed_distance(facets(g * upper[..., None, :]), w)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=float, nargs="+", default=[1e4, 1e5])
    ap.add_argument("--dtypes", nargs="+", default=["float32", "float64"])
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    if "float64" in args.dtypes:
        jax.config.update("jax_enable_x64", True)
    rng = np.random.default_rng(0)
    rows = []
    fn = jax.jit(check)
    for name in args.dtypes:
        dt = jnp.dtype(name)
        for size in args.sizes:
            b = int(size)
            th = rng.uniform(0, 2 * np.pi, (b, 8))
            sites = np.stack([rng.uniform(-15, 15, (b, 8)), 10 * np.sin(th), -10 * np.cos(th)], -1)
            q = rng.normal(size=(b, 4))
            q /= np.linalg.norm(q, axis=1, keepdims=True)
            args_ = [jnp.asarray(cube_corners(), dt), jnp.asarray(sites, dt), jnp.asarray(rng.normal(0, 0.5, (b, 3)), dt),
                     jnp.asarray(q, dt), jnp.asarray(rng.uniform(10, 30, (b, 8)), dt),
                     jnp.asarray(np.tile([0, 0, 37.1, 0, 0, 0], (b, 1)), dt)]
            t0 = time.perf_counter()
            compiled = fn.lower(*args_).compile()
            compile_s = time.perf_counter() - t0
            jax.block_until_ready(compiled(*args_))
            times = []
            for _ in range(args.repeats):
                t0 = time.perf_counter()
                jax.block_until_ready(compiled(*args_))
                times.append(time.perf_counter() - t0)
            best = min(times)
            rows.append({"dtype": name, "batch": b, "compile_s": compile_s, "run_s": best, "checks_per_s": b / best})
            print(f"{name} batch {b}: {b / best:.3g} checks/s (compile {compile_s:.1f} s)")
    dev = jax.devices()[0]
    out = os.path.join(ROOT, "results", "bench",
                       "wrench.json" if dev.platform == "cpu" else f"wrench-{dev.device_kind.replace(' ', '_')}.json")
    with open(out, "w") as f:
        json.dump({"benchmark": "wrench_geometric_checks", "provenance": provenance(), "rows": rows, "device": dev.device_kind,
                   "backend": jax.default_backend(), "jax": jax.__version__,
                   "machine": {"platform": platform.platform(), "cpu_count": os.cpu_count(),
                               "load_avg": os.getloadavg()}}, f, indent=1)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
