"""Laplace minors vs one SVD per pose for the zonotope facets (the choice in ``rbmc.wrench.zonotope``).

Both build the same H-description of Z = G [0, 1]^n (random 8-boom stances at random poses, as
``bench_wrench.py``) and then take the signed distance of the task wrench:

  - laplace: ``rbmc.wrench.facets`` (all k x k minors level by level, batched over leading axes);
  - svd: G = U S V^T, N = V[:, 6:] spans the null space; the normal of a 5-subset S has the
    "tension-space image" x = G^T a, zero on S and on the n - 5 others the generalised cross
    product of the rows N[c] ((n-5) x (n-6); for 8 booms a 3-D cross product); a = U S^-1 V1^T x,
    hi = sum max(0, x), lo = sum min(0, x). Written per pose and vmapped (the layout in which the
    workspace used it); it is kept here only as the measured alternative.
  - laplace-numpy: ``rbmc.wrench.facets(..., xp=numpy)`` (the stance search's path, float64).

    python experiments/bench_geometry.py [--sizes 1024 16384] [--dtypes float32 float64] [--out PATH]

Writes results/bench/geometry-cpu.json on CPU (geometry-<device>.json elsewhere, or --out), with
rbmc version and commit. Runs on any JAX backend; keep the default sizes under ~2 minutes on CPU.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import jax
import jax.numpy as jnp
import numpy as np

from rbmc.models import cube_corners
from rbmc.results.provenance import provenance
from rbmc.wrench import Facets, facets, signed_distance, subsets, unit_wrenches

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def svd_facets(gen):
    """Facets of one zonotope (6, n >= 7) from one SVD (see module docstring)."""
    n = gen.shape[-1]
    sub = subsets(n)
    comp = np.array([[i for i in range(n) if i not in set(s)] for s in sub], np.int32)  # (m, n - 5)
    u, s, vt = jnp.linalg.svd(gen, full_matrices=True)
    null = vt[6:].T  # (n, n - 6)
    rows = null[comp]  # (m, n - 5, n - 6)
    k = n - 6
    keep = np.array([[r for r in range(k + 1) if r != j] for j in range(k + 1)])
    signs = jnp.asarray([(-1.0) ** j for j in range(k + 1)], gen.dtype)
    xc = signs * jnp.linalg.det(rows[:, keep, :]) if k > 2 else (
        jnp.cross(rows[:, :, 0], rows[:, :, 1]) if k == 2 else jnp.stack([rows[:, 1, 0], -rows[:, 0, 0]], -1))
    m = comp.shape[0]
    x = jnp.zeros((m, n), gen.dtype).at[np.arange(m)[:, None], comp].set(xc)  # a_S . g_i
    a = (x @ vt[:6].T / s) @ u.T
    norm = jnp.linalg.norm(a, axis=-1)
    valid = norm > jnp.finfo(gen.dtype).tiny
    inv = 1.0 / jnp.where(valid, norm, 1.0)
    x = x * inv[:, None]
    return Facets(a * inv[:, None], jnp.sum(jnp.minimum(x, 0.0), -1), jnp.sum(jnp.maximum(x, 0.0), -1), valid,
                  jnp.sum(jnp.linalg.norm(gen, axis=0)))


def laplace_check(gen, w):
    return signed_distance(facets(gen), w)


def svd_check(gen, w):
    return jax.vmap(lambda g, x: signed_distance(svd_facets(g), x))(gen, w)


def inputs(rng, b, dt):
    th = rng.uniform(0, 2 * np.pi, (b, 8))
    sites = np.stack([rng.uniform(-15, 15, (b, 8)), 10 * np.sin(th), -10 * np.cos(th)], -1)
    q = rng.normal(size=(b, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    with jax.enable_x64(True):
        g, _, _ = unit_wrenches(jnp.asarray(cube_corners()), jnp.asarray(sites), jnp.asarray(rng.normal(0, 0.5, (b, 3))),
                                jnp.asarray(q))
        gen = np.asarray(g) * rng.uniform(10, 30, (b, 1, 8))
    return gen.astype(dt), np.tile([0, 0, 37.1, 0, 0, 0], (b, 1)).astype(dt)


def _time(fn, args, repeats):
    out = fn(*args)
    jax.block_until_ready(out)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - t0)
    return min(times), out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[1024, 16384])
    ap.add_argument("--dtypes", nargs="+", default=["float32", "float64"], choices=["float32", "float64"])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", help="output JSON (default results/bench/geometry-<cpu|device>.json)")
    args = ap.parse_args()
    if "float64" in args.dtypes:
        jax.config.update("jax_enable_x64", True)
    rows = []
    for name in args.dtypes:
        rng = np.random.default_rng(0)  # the same stances for every dtype
        for b in args.sizes:
            gen, w = inputs(rng, b, name)
            jg, jw = jnp.asarray(gen), jnp.asarray(w)
            # accuracy reference: the float64 Laplace distances of the same (rounded) inputs
            ref = np.asarray(signed_distance(facets(gen.astype(np.float64), xp=np), w.astype(np.float64), xp=np))
            res = {}
            for method, fn in (("laplace", laplace_check), ("svd", svd_check)):
                t0 = time.perf_counter()
                compiled = jax.jit(fn).lower(jg, jw).compile()
                compile_s = time.perf_counter() - t0
                run_s, out = _time(compiled, (jg, jw), args.repeats)
                res[method] = np.asarray(out, np.float64)
                row = {"method": method, "dtype": name, "batch": b, "compile_s": compile_s, "run_s": run_s,
                       "checks_per_s": b / run_s,
                       "max_rel_err_vs_float64": float(np.max(np.abs(np.asarray(out, np.float64) - ref)
                                                              / np.maximum(np.abs(ref), 1.0)))}
                rows.append(row)
                print(f"{method:13s} {name} batch {b}: {b / run_s:.3g} checks/s (compile {compile_s:.1f} s)", flush=True)
            if name == "float64":
                run_s, out = _time(lambda g, x: signed_distance(facets(g, xp=np), x, xp=np), (gen, w), args.repeats)
                rows.append({"method": "laplace-numpy", "dtype": name, "batch": b, "compile_s": 0.0, "run_s": run_s,
                             "checks_per_s": b / run_s})
                print(f"laplace-numpy {name} batch {b}: {b / run_s:.3g} checks/s", flush=True)
            # the svd row (the last "method" row): its signed distances against laplace's
            row["max_rel_diff_vs_laplace"] = float(np.max(np.abs(res["svd"] - res["laplace"])
                                                          / np.maximum(np.abs(res["laplace"]), 1.0)))
    dev = jax.devices()[0]
    tag = "cpu" if dev.platform == "cpu" else dev.device_kind.replace(" ", "_")
    out = args.out or os.path.join(ROOT, "results", "bench", f"geometry-{tag}.json")
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    with open(out, "w") as f:
        json.dump({"benchmark": "zonotope_facets_laplace_vs_svd", "provenance": provenance(), "rows": rows,
                   "device": dev.device_kind, "backend": jax.default_backend(), "jax": jax.__version__,
                   "machine": {"platform": platform.platform(), "cpu_count": os.cpu_count(),
                               "load_avg": os.getloadavg()}}, f, indent=1)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
