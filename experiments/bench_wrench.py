"""Geometric checks per second: the exact zonotope membership test for a batch of random 8-boom
stances at random poses, two implementations side by side on the same batch in one run:

  - facets: ``rbmc.wrench.facets`` + ``signed_distance`` + ``contains`` (every level of minors, all
    56 normals, supports and slacks materialised; the Monte-Carlo kernels' test before issue 21);
  - check: ``rbmc.wrench.check`` (one pass per 5-subset, the same minors, running minimum; trials
    near a decision re-checked by the facets path);
  - exact (float32 rows only, with float64 among the dtypes): the Monte-Carlo evaluator's exact
    path as one timed call: the float32 ``check`` of the whole batch on the device, then the
    trials with |margin| <= --band (the evaluator's ``evaluation.refine_band``, N) re-checked by
    the float64 ``check`` on the same device, in padded pieces of --refine-piece trials, their
    decisions replacing the float32 ones. Its time includes the flags' transfer to the host, the
    gathers and the float64 pieces; its decisions are compared with the float64 facets'.

    python experiments/bench_wrench.py [--sizes 1e4 1e5 1e6] [--dtypes float32 float64]
                                       [--impls facets check exact] [--band N] [--refine-piece N]
                                       [--label TEXT] [--out PATH]

Writes results/bench/wrench[-<device>].json (or --out). One check = one (stance, pose, wrench)
membership test with its margin, the unit of the Monte-Carlo geometric stage. Each "check" row
also records its agreement with the "facets" row of the same batch: decisions_equal (inside
flags identical), max_margin_diff_eps (max |margin difference| in machine epsilons of
scale + |w|) and recomputed_fraction (trials re-checked by the facets path). Every dtype checks
the same batch (drawn once in float64), and with float64 among the dtypes every row also records
decisions_differ_from_float64_facets: its inside flags against the float64 facets' on that batch
(the exact decisions), with the largest |float64 margin| among the trials that differ.
"kernels_full_precision" records whether the imported rbmc traces true float32 products
(rbmc.precision; before it, a float32 dot on an Ampere-or-later GPU was TensorFloat-32), so the
script can measure an earlier tree too: PYTHONPATH=OLD_TREE python experiments/bench_wrench.py."""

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
from rbmc.models import cube_corners
from rbmc.wrench import contains, facets, signed_distance, unit_wrenches
from rbmc.wrench.check import check as fused_check

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _generators(att, sites, pos, quat, upper):
    g, _, _ = unit_wrenches(att, sites, pos, quat)
    return g * upper[..., None, :]


def facets_check(att, sites, pos, quat, upper, w):
    """The reference: (margin, inside, recomputed = False)."""
    f = facets(_generators(att, sites, pos, quat, upper))
    return signed_distance(f, w), contains(f, w), jnp.zeros(w.shape[:-1], bool)


def one_pass_check(att, sites, pos, quat, upper, w):
    return tuple(fused_check(_generators(att, sites, pos, quat, upper), w))


IMPLS = {"facets": facets_check, "check": one_pass_check}


class ExactPath:
    """float32 ``check`` of a batch, then the float64 ``check`` of its trials within ``band`` N of
    the boundary, in padded pieces of ``piece`` trials (one float64 program for any count).
    Called with the float32 inputs; ``inputs64`` are the same inputs in float64 on the device.
    Returns (margin, inside, recomputed) as numpy: float32 margins, exact decisions, and
    ``recomputed`` = re-checked in float64."""

    def __init__(self, args32, inputs64, band: float, piece: int):
        self.f32 = jax.jit(one_pass_check).lower(*args32).compile()
        self.inputs64, self.band, self.piece = inputs64, band, piece
        idx = jnp.zeros(piece, jnp.int32)
        # inputs: [attachments (shared, n x 3), then per-trial arrays]: gather the per-trial ones
        self.gather = jax.jit(lambda xs, i: [xs[0]] + [x[i] for x in xs[1:]])
        self.f64 = jax.jit(one_pass_check).lower(*self.gather(inputs64, idx)).compile()

    def __call__(self, *args32):
        margin, inside, _ = self.f32(*args32)
        margin, inside = np.asarray(margin), np.array(inside)  # waits for the device
        near = np.flatnonzero(np.abs(margin) <= self.band)
        for start in range(0, near.size, self.piece):
            rows = near[start:start + self.piece]
            idx = np.zeros(self.piece, np.int32)
            idx[:rows.size] = rows
            _, ins64, _ = self.f64(*self.gather(self.inputs64, jnp.asarray(idx)))
            inside[rows] = np.asarray(ins64)[:rows.size]
        recomputed = np.zeros(inside.shape, bool)
        recomputed[near] = True
        return margin, inside, recomputed


def _inputs(rng, b):
    """One batch in float64 (numpy); every dtype's rows check the same stances, poses and wrench."""
    th = rng.uniform(0, 2 * np.pi, (b, 8))
    sites = np.stack([rng.uniform(-15, 15, (b, 8)), 10 * np.sin(th), -10 * np.cos(th)], -1)
    q = rng.normal(size=(b, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return [np.asarray(cube_corners(), np.float64), sites, rng.normal(0, 0.5, (b, 3)), q, rng.uniform(10, 30, (b, 8)),
            np.tile([0.0, 0, 37.1, 0, 0, 0], (b, 1))]


def _kernels_full_precision() -> bool:
    """Whether the rbmc imported traces its kernels with true float32 products (rbmc.precision)."""
    a = jnp.ones((1, 8, 3), jnp.float32)
    text = jax.jit(unit_wrenches).lower(a[0], a, a[:, 0], jnp.ones((1, 4), jnp.float32)).as_text()
    return "HIGHEST" in text


def _time(compiled, args, repeats):
    """(best seconds, outputs as numpy); a call's time ends when its outputs are on the host side
    of the device (``block_until_ready``; the exact path returns numpy, already there)."""
    out = jax.block_until_ready(compiled(*args))
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(compiled(*args))
        times.append(time.perf_counter() - t0)
    return min(times), [np.asarray(x) for x in out]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=float, nargs="+", default=[1e4, 1e5])
    ap.add_argument("--dtypes", nargs="+", default=["float32", "float64"], choices=["float32", "float64"])
    ap.add_argument("--impls", nargs="+", default=[*IMPLS, "exact"], choices=[*IMPLS, "exact"])
    ap.add_argument("--band", type=float, default=1e-2,
                    help="exact path: float64 re-check of |float32 margin| <= band, N (evaluation.refine_band)")
    ap.add_argument("--refine-piece", type=int, default=4096, help="exact path: trials per float64 piece")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--label", default="", help="what this run measures (e.g. the rbmc tree it imports)")
    ap.add_argument("--out", help="output JSON (default results/bench/wrench[-<device>].json)")
    args = ap.parse_args()
    if "float64" in args.dtypes:
        jax.config.update("jax_enable_x64", True)
    rng = np.random.default_rng(0)
    rows = []
    batches = {int(size): _inputs(rng, int(size)) for size in args.sizes}
    exact = {}  # batch -> float64 facets' (margin, inside): the decisions every row is compared with
    if "float64" in args.dtypes:
        for b, inputs in batches.items():
            f64 = [jnp.asarray(x, jnp.float64) for x in inputs]
            margin, inside, _ = (np.asarray(x) for x in jax.jit(facets_check)(*f64))
            exact[b] = (margin, inside)
    for name in args.dtypes:
        dt = jnp.dtype(name)
        for b, inputs in batches.items():
            args_ = [jnp.asarray(x, dt) for x in inputs]
            size_ = None
            ref = None
            for impl in args.impls:
                if impl == "exact" and (name != "float32" or b not in exact):
                    continue  # the exact path is float32 with a float64 re-check
                t0 = time.perf_counter()
                if impl == "exact":
                    compiled = ExactPath(args_, [jnp.asarray(x, jnp.float64) for x in inputs], args.band,
                                         args.refine_piece)
                else:
                    compiled = jax.jit(IMPLS[impl]).lower(*args_).compile()
                compile_s = time.perf_counter() - t0
                best, (margin, inside, recomputed) = _time(compiled, args_, args.repeats)
                row = {"impl": impl, "dtype": name, "batch": b, "compile_s": compile_s, "run_s": best,
                       "checks_per_s": b / best, "inside_fraction": float(inside.mean()),
                       "recomputed_fraction": float(recomputed.mean())}
                if impl == "exact":
                    row.update({"band_N": args.band, "refine_piece": args.refine_piece})
                if b in exact:  # against the float64 facets on the same batch
                    differ = inside != exact[b][1]
                    row.update({"decisions_differ_from_float64_facets": int(differ.sum()),
                                "max_abs_float64_margin_where_differ": float(np.max(np.abs(exact[b][0][differ]),
                                                                                    initial=0.0))})
                if ref is None:
                    ref = (impl, margin, inside)
                    gen = np.asarray(jax.jit(_generators)(*args_[:5]), np.float64)
                    w64 = np.asarray(args_[5], np.float64)
                    size_ = np.sum(np.linalg.norm(gen, axis=-2), -1) + np.linalg.norm(w64, axis=-1)
                else:
                    diff = np.abs(margin.astype(np.float64) - ref[1].astype(np.float64))
                    diff = np.where(margin == ref[1], 0.0, diff)  # equal infinities
                    row.update({"compared_with": ref[0], "decisions_equal": bool(np.array_equal(inside, ref[2])),
                                "max_margin_diff_eps": float(np.max(diff / (np.finfo(dt).eps * size_))),
                                "margin_bitwise_fraction": float(np.mean(margin == ref[1]))})
                rows.append(row)
                extra = "" if "decisions_equal" not in row else (
                    f"; vs {ref[0]}: decisions equal {row['decisions_equal']}, max margin diff"
                    f" {row['max_margin_diff_eps']:.2g} eps, recomputed {row['recomputed_fraction']:.2%}")
                if b in exact:
                    extra += f"; {row['decisions_differ_from_float64_facets']} decisions differ from float64 facets"
                print(f"{impl:6s} {name} batch {b}: {b / best:.3g} checks/s (compile {compile_s:.1f} s){extra}",
                      flush=True)
    dev = jax.devices()[0]
    tag = "" if dev.platform == "cpu" else "-" + dev.device_kind.replace(" ", "_")
    out = args.out or os.path.join(ROOT, "results", "bench", f"wrench{tag}.json")
    os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
    with open(out, "w") as f:
        json.dump({"benchmark": "wrench_geometric_checks", "provenance": provenance(), "label": args.label,
                   "caller_matmul_precision": str(jax.config.jax_default_matmul_precision),
                   "kernels_full_precision": _kernels_full_precision(), "rows": rows, "device": dev.device_kind,
                   "backend": jax.default_backend(), "jax": jax.__version__,
                   "machine": {"platform": platform.platform(), "cpu_count": os.cpu_count(),
                               "load_avg": os.getloadavg()}}, f, indent=1)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
