"""Benchmark the Monte-Carlo evaluator end to end on the paper's Fig. 7 study, cold and warm.

Runs configs/paper/fig7.toml (10 caves x 1000 tasks x {naive, optimal} x {cable, boom} x
{single-pose, pick-and-place} = 80,000 trials; ``--trials-total`` rescales) in fresh processes:
    cold   an empty JAX compilation cache (every stage program compiled),
    warm   a second process with the cache the cold one filled (programs loaded, none compiled),
and, with ``--before TREE`` (an rbmc source tree of an earlier revision, e.g. from ``git archive``),
the same cold run of that tree's own bench_mc.py, so old and new are measured in one run on one
machine. Stances come from ``--cache-dir`` (planned first if empty; planning is not timed here
unless ``--uncached``). Each run reports its wall time (the evaluate_cell call; the process start
and imports are reported apart), the time of each stage, the persistent-cache hits and misses and
how each stage program was obtained. Writes results/bench/mc[-<device>].json.

    python experiments/bench_mc.py [--trials-total 1e6] [--cache-dir DIR] [--before TREE] [--set k=v ...]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _config(args):
    from rbmc.config import load_config

    over = args.overrides + ["evaluation.progress=false"]
    cfg = load_config(args.config, over)
    groups = (cfg.caves.count * cfg.tasks.count * len(cfg.tasks.families) * len(cfg.planning.planners)
              * len(cfg.robot.morphologies))
    if args.trials_total:
        cfg = load_config(args.config, over + [f"tasks.trials={max(1, int(args.trials_total) // groups)}"])
    return cfg, groups


def child(args) -> None:
    """One evaluation in this process; prints one JSON line."""
    t_start = time.perf_counter()
    import jax

    jax.config.update("jax_enable_x64", True)
    from rbmc.mc.evaluator import evaluate_cell
    from rbmc.mc.programs import enable_compilation_cache, persistent_cache_counts

    enable_compilation_cache()  # the entry point's choice (the library leaves it alone)

    cfg, _ = _config(args)
    t_imports = time.perf_counter() - t_start
    t0 = time.perf_counter()
    res = evaluate_cell(cfg, cache_dir=args.cache_dir)
    wall = time.perf_counter() - t0
    t = res.timings
    n = int(res.records["outcome"].size)
    # the chunk loops' wall time (compile excluded); trees before it had one thread: the stage sum
    kernels = t["evaluating"] if "evaluating" in t else t["sampling"] + t["geometry"] + t["tensions"] + t["transfer"]
    print("RESULT " + json.dumps({
        "wall_s": wall, "imports_s": t_imports, "n_trials": n, "timings_s": t, "trials_per_s_end_to_end": n / wall,
        "trials_per_s_kernels": n / max(kernels, 1e-12), "compile_share": t["compile"] / wall,
        "persistent_cache": persistent_cache_counts(), "programs": res.programs, "dtype": res.dtype,
        "device": res.device, "n_stances": len(res.stances)}), flush=True)


def _spawn(argv, env, label) -> dict:
    t = time.perf_counter()
    p = subprocess.run(argv, cwd=ROOT, env=env, capture_output=True, text=True)
    took = time.perf_counter() - t
    if p.returncode != 0:
        raise RuntimeError(f"{label}: exit {p.returncode}\n{p.stderr[-3000:]}")
    line = [x for x in p.stdout.splitlines() if x.startswith("RESULT ")][-1]
    row = json.loads(line[len("RESULT "):])
    row["process_s"] = took
    print(f"{label}: {row['n_trials']} trials, {row['wall_s']:.1f} s (compile {row['timings_s']['compile']:.1f} s, "
          f"kernels {row['n_trials'] / row['trials_per_s_kernels']:.1f} s), process {took:.1f} s, "
          f"persistent cache {row.get('persistent_cache')}", flush=True)
    return row


def _before(args, tree: str, env: dict) -> dict:
    """The earlier revision's own bench_mc.py (its cold and warm runs; cached stances, an empty
    compilation cache of its own): {"cold": row, "warm": row}."""
    out = tempfile.mktemp(suffix=".json")
    argv = [sys.executable, os.path.join(tree, "experiments", "bench_mc.py"), "--config", args.config,
            "--cache-dir", args.cache_dir, "--out", out]
    argv += [x for o in args.overrides for x in ("--set", o)]
    if args.trials_total:
        argv += ["--trials-total", str(args.trials_total)]
    t = time.perf_counter()
    # that tree first on the path, in place of this one (other entries, e.g. an offline host's
    # site folder, kept)
    path = [tree] + [x for x in env.get("PYTHONPATH", "").split(os.pathsep) if x and os.path.abspath(x) != ROOT]
    p = subprocess.run(argv, cwd=tree, env={**env, "PYTHONPATH": os.pathsep.join(path)}, capture_output=True,
                       text=True)
    took = time.perf_counter() - t
    if p.returncode != 0:
        raise RuntimeError(f"before: exit {p.returncode}\n{p.stderr[-3000:]}")
    with open(out) as f:
        runs = json.load(f)["runs"]
    rows = {k: runs[k] for k in ("cold", "warm")}
    for k, row in rows.items():
        print(f"before {k}: {row['n_trials']} trials, {row['wall_s']:.1f} s (compile "
              f"{row['timings_s']['compile']:.1f} s, {row['trials_per_s_kernels']:.3g} trials/s in the kernels)",
              flush=True)
    rows["script_s"] = took
    return rows



def _revision(tree: str | None) -> str | None:
    """The revision an earlier tree was archived from (its REVISION file, as run_all.sh's .before)."""
    path = tree and os.path.join(tree, "REVISION")
    return open(path).read().strip() if path and os.path.exists(path) else None

def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default=os.path.join(ROOT, "configs", "paper", "fig7.toml"))
    ap.add_argument("--trials-total", type=float, default=None,
                    help="total trials (spread over the config's groups); default: the config's")
    ap.add_argument("--cache-dir", default=None, help="stance cache (default: a fresh temp dir, planned first)")
    ap.add_argument("--before", default=None, help="source tree of an earlier rbmc revision to measure too")
    ap.add_argument("--uncached", action="store_true", help="also a run that plans (empty stance cache)")
    ap.add_argument("--set", dest="overrides", action="append", default=[])
    ap.add_argument("--out", default=None)
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    args.config = os.path.abspath(args.config)
    if args.child:
        return child(args)
    own_cache = args.cache_dir is None
    args.cache_dir = os.path.abspath(args.cache_dir or tempfile.mkdtemp(prefix="rbmc-bench-stances-"))
    base = [sys.executable, os.path.abspath(__file__), "--child", "--config", args.config, "--cache-dir",
            args.cache_dir] + [x for o in args.overrides for x in ("--set", o)]
    if args.trials_total:
        base += ["--trials-total", str(args.trials_total)]
    load_before = os.getloadavg()
    runs = {}
    jit_root = tempfile.mkdtemp(prefix="rbmc-bench-jit-")
    env = {**os.environ}
    if args.uncached or own_cache:
        # plans the stances (and fills a throw-away compilation cache): the "uncached" run
        env["RBMC_JAX_CACHE"] = os.path.join(jit_root, "plan")
        runs["uncached"] = _spawn(base, env, "uncached (plans the stances)")
    env["RBMC_JAX_CACHE"] = os.path.join(jit_root, "new")
    runs["cold"] = _spawn(base, env, "cold")
    runs["warm"] = _spawn(base, env, "warm")
    if args.before:
        env["RBMC_JAX_CACHE"] = os.path.join(jit_root, "before")
        runs["before"] = _before(args, os.path.abspath(args.before), env)
    shutil.rmtree(jit_root, ignore_errors=True)
    if own_cache:
        shutil.rmtree(args.cache_dir, ignore_errors=True)

    import jax

    from rbmc.mc.run import _versions
    from rbmc.results.provenance import provenance

    cfg, groups = _config(args)
    dev = jax.devices()[0]
    out = args.out or os.path.join(ROOT, "results", "bench",
                                   "mc.json" if dev.platform == "cpu" else f"mc-{dev.device_kind.replace(' ', '_')}.json")
    os.makedirs(os.path.dirname(out), exist_ok=True)
    with open(out, "w") as f:
        json.dump({"benchmark": "mc", "provenance": provenance(), "config": os.path.relpath(args.config, ROOT),
                   "overrides": args.overrides, "trials_per_group": cfg.tasks.trials, "groups": groups, "runs": runs,
                   "before_tree": args.before and os.path.basename(os.path.abspath(args.before)),
                   "before_revision": _revision(args.before),
                   "machine": {"platform": platform.platform(), "cpu_count": os.cpu_count(),
                               "load_avg_before": load_before, "load_avg_after": os.getloadavg()},
                   "device": dev.device_kind, "backend": jax.default_backend(), "versions": _versions(),
                   "note": ("every run in its own process; cold: empty JAX compilation cache; warm: the cache the "
                            "cold run filled; wall_s is the evaluate_cell call (stances read from the stance "
                            "cache), process_s includes interpreter start and imports")},
                  f, indent=1)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
