"""Stance plans of the paper's Fig. 7 inputs are unchanged by the shared zonotope geometry.

Plans every (cave, family, task, planner) stance of ``configs/paper/fig7.toml`` (the cable model,
as the sweep does; booms reuse the stance) in a child process per source tree, without the stance
cache, and compares: assignments and statuses identical, metric / gap / bound equal to 1e-12
relative. Timings are not compared. Also the JAX geometry the Monte-Carlo evaluator runs
(``facets``, ``signed_distance``, ``contains``, cable and boom tension planning, ``stance_metric``,
the workspace's ``shoulder_margin``) in float32 and float64: its jaxprs and its outputs on fixed
random inputs must be identical (bitwise) before and after.

    python experiments/check_geometry_identical.py --before /work/main/.before [--caves 4]
    python experiments/check_geometry_identical.py --dump out.json [--caves 4]   # one tree (child)
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys

HERE = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CONFIG = os.path.join(HERE, "configs", "paper", "fig7.toml")
RTOL = 1e-12
#: Kernels whose jaxpr is expected to change, and why; their outputs are still compared (a
#: difference there is reported, and is a failure only outside this list).
CHANGED = {
    "stance_metric_complete": "the SVD singular values are padded by concatenate instead of .at[].set",
    "shoulder_margin": "the workspace's boom margin now uses the tension planner's Cholesky (workspace only)",
}


def _kernels() -> dict:
    """jaxpr text and output bytes (hex digests) of the evaluator's geometry on fixed inputs."""
    import hashlib

    import jax
    import jax.numpy as jnp
    import numpy as np

    jax.config.update("jax_enable_x64", True)
    from rbmc.plan.tension import solve_tensions, wrench_feasible
    from rbmc.wrench import contains, facets, signed_distance, stance_metric
    try:
        from rbmc.wrench import shoulder_margin
    except ImportError:  # the previous tree kept it in the workspace
        from rbmc.workspace import shoulder_margin

    rng = np.random.default_rng(0)
    out = {}
    for dt in ("float32", "float64"):
        gen = rng.normal(size=(64, 3, 6, 8)).astype(dt) * 20
        w = (gen @ rng.uniform(0, 1, (64, 3, 8, 1)).astype(dt))[..., 0]
        upper = np.full((64, 3, 8), 30.0, dt)
        mu, sigma = np.full((64, 3, 8), 25.0, dt), np.full((64, 3, 8), 5.0, dt)
        unit = gen / np.linalg.norm(gen, axis=-2, keepdims=True)
        att = rng.normal(size=(8, 3)).astype(dt)
        sites = rng.normal(size=(16, 8, 3)).astype(dt) * 8
        pos = rng.normal(size=(3, 3)).astype(dt)
        quat = rng.normal(size=(3, 4)).astype(dt)
        quat /= np.linalg.norm(quat, axis=-1, keepdims=True)
        dirs = (np.concatenate([np.eye(6), -np.eye(6)]) * 0.5).astype(dt)
        fns = {
            "membership": (lambda g, x: (lambda f: (f, signed_distance(f, x), contains(f, x)))(facets(g)), (gen, w)),
            "tensions_cable": (lambda *a: solve_tensions(*a), (unit, w, upper, mu, sigma)),
            "tensions_boom": (lambda *a: solve_tensions(*a, np.full((64, 3), 4.0, dt)), (unit, w, upper, mu, sigma)),
            "phase1_boom": (lambda g, x, u: wrench_feasible(g, x, u, np.full((64, 3), 4.0, dt)), (unit, w, upper)),
            "stance_metric": (lambda s: stance_metric(att, s, upper[0, 0], pos, quat, w[0], dirs), (sites,)),
            "stance_metric_complete": (lambda s: stance_metric(att, s, upper[0, 0], pos, quat, w[0], dirs, complete=True),
                                       (sites,)),
            "shoulder_margin": (lambda g, x: jax.vmap(lambda g, x: shoulder_margin(facets(g), x, 4.0))(g, x),
                                (gen[:, 0], w[:, 0])),
        }
        for name, (fn, args) in fns.items():
            args = tuple(jnp.asarray(a) for a in args)
            jaxpr = str(jax.make_jaxpr(fn)(*args))
            res = jax.tree_util.tree_leaves(jax.jit(fn)(*args))
            out[f"{name}/{dt}"] = {"jaxpr": hashlib.sha256(jaxpr.encode()).hexdigest(),
                                   "out": hashlib.sha256(b"".join(np.asarray(r).tobytes() for r in res)).hexdigest()}
    return out


def dump(path: str, caves: int) -> None:
    """Plan the stances with the rbmc on sys.path and write them as JSON to ``path``."""
    import rbmc
    from rbmc.config.loader import load_config
    from rbmc.mc.planning import plan_cave
    from rbmc.scenario import build_caves

    out = {"rbmc": os.path.dirname(rbmc.__file__), "plans": {}}
    if caves == 0:  # the JAX kernels only
        out["kernels"] = _kernels()
        with open(path, "w") as fh:
            json.dump(out, fh, indent=1, sort_keys=True)
        return
    cfg = load_config(CONFIG, [f"caves.count={caves}"])
    for ci, cave in enumerate(build_caves(cfg)):
        _, plans = plan_cave(cfg, cave, ci, None)
        for key, plan in plans.items():
            d = plan.to_dict()
            out["plans"]["/".join(map(str, key))] = {k: d[k] for k in ("assignment", "status", "metric", "gap", "bound",
                                                                       "incumbent_source")}
        print(f"cave {ci}: {len(plans)} stances", file=sys.stderr, flush=True)
    with open(path, "w") as fh:
        json.dump(out, fh, indent=1, sort_keys=True)


def _close(a, b) -> bool:
    if a is None or b is None:
        return a is None and b is None
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    return a == b or abs(a - b) <= RTOL * max(abs(a), abs(b))


def compare(before: dict, after: dict) -> list[str]:
    diffs = []
    if before.keys() != after.keys():
        diffs.append(f"stance keys differ: {sorted(before.keys() ^ after.keys())[:5]}")
    for key in sorted(before.keys() & after.keys()):
        b, a = before[key], after[key]
        for field in ("assignment", "status", "incumbent_source"):
            if b[field] != a[field]:
                diffs.append(f"{key} {field}: {b[field]} -> {a[field]}")
        for field in ("metric", "gap", "bound"):
            if not _close(b[field], a[field]):
                diffs.append(f"{key} {field}: {b[field]!r} -> {a[field]!r}")
    return diffs


def _child(tree: str, path: str, caves: int) -> None:
    env = dict(os.environ, PYTHONPATH=tree)
    subprocess.run([sys.executable, os.path.abspath(__file__), "--dump", path, "--caves", str(caves)], env=env,
                   check=True, cwd=tree)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--before", help="source tree of the previous rbmc (e.g. /work/main/.before)")
    ap.add_argument("--after", default=HERE, help="source tree of the new rbmc (default: this tree)")
    ap.add_argument("--caves", type=int, default=10, help="caves of fig7 to plan (0..10, default 10; 0: kernels only)")
    ap.add_argument("--dump", help="plan with the rbmc on sys.path and write the plans here (child mode)")
    ap.add_argument("--reuse", action="store_true", help="reuse existing before/after dumps in --workdir")
    ap.add_argument("--workdir", default=os.path.join(HERE, "runs", "check_geometry"), help="where dumps go")
    args = ap.parse_args()
    if not 0 <= args.caves <= 10:
        sys.exit(f"--caves: {args.caves}; allowed 0..10 (0: the JAX kernels only)")
    if args.dump:
        dump(args.dump, args.caves)
        return
    if not args.before:
        sys.exit("--before: required (the previous source tree)")
    os.makedirs(args.workdir, exist_ok=True)
    loaded = {}
    for name, tree in (("before", args.before), ("after", args.after)):
        loaded[name] = {}
        for caves in sorted({0, args.caves}):
            path = os.path.join(args.workdir, f"{name}-{caves}.json")
            if not (args.reuse and os.path.exists(path)):
                _child(tree, path, caves)
            with open(path) as fh:
                part = json.load(fh)
            loaded[name].update({k: v for k, v in part.items() if v or k not in loaded[name]})
    before, after = loaded["before"], loaded["after"]
    assert before["rbmc"] != after["rbmc"], f"both dumps came from {before['rbmc']}"
    diffs = compare(before["plans"], after["plans"])
    notes = []
    for key in sorted(before["kernels"]):
        b, a = before["kernels"][key], after["kernels"][key]
        name = key.split("/")[0]
        for part in ("jaxpr", "out"):
            if b[part] != a[part]:
                msg = f"kernel {key}: {part} differs"
                (notes if name in CHANGED else diffs).append(msg + (f" (expected: {CHANGED[name]})" if name in CHANGED else ""))
    print(f"{len(before['plans'])} stances ({args.caves} caves), {len(before['kernels'])} kernels")
    print(f"stances: before {before['rbmc']}, after {after['rbmc']}")
    for d in notes:
        print("NOTE", d)
    for d in diffs:
        print("DIFF", d)
    print("identical" if not diffs else f"{len(diffs)} differences")
    sys.exit(1 if diffs else 0)


if __name__ == "__main__":
    main()
