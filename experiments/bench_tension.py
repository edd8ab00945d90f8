"""Tension planner throughput: batched JAX solver vs the one-at-a-time cvxpy/scipy references.

    python experiments/bench_tension.py [--sizes 1000 10000 100000] [--dtypes float32 float64]
        [--ref-count 200] [--chunk 100000] [--compact auto|on|off] [--compact-stages K] [--threads T]
        [--before TREE] [--repeats R]
        [--out results/bench/tension.json]

--repeats R: R timed passes over each batch after the warm-up; the fastest is reported
(run_s; every pass in run_s_all).

--threads T: T host threads run the compiled planner side by side, each on its own chunks of
batch / T (default: as the evaluator does, the usable cores on a CPU, one on an accelerator).

--before TREE (an rbmc source tree of an earlier revision, e.g. `git archive main rbmc | tar -x
-C TREE`) measures that tree's planner too, in its own process on the same instances right after
this tree's, and records both (`jax` and `before`) with each plan's agreement (`agreement`:
statuses, objectives) in the one JSON. --ref-count 0 skips the one-at-a-time references.

Device-agnostic (runs on whatever jax.devices()[0] is). Compile time is measured apart from run
time (lower/compile, then block_until_ready on a second, timed call). Instances: random 8-boom
stances of the 1 m cube in the radius-10 cave, feasible wrenches, cables and booms. Batches
larger than --chunk are solved chunk by chunk (same compiled function).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

import jax
import numpy as np

CORNERS = np.array([[sx, sy, sz] for sx in (0.5, -0.5) for sy in (0.5, -0.5) for sz in (0.5, -0.5)])


def make_instances(rng, count, n=8):
    """G (count, 6, n), w (count, 6), upper/mu/sigma (count, n), shoulder (count,)."""
    ang = rng.uniform(0, 2 * np.pi, size=(count, n))
    p = np.stack([rng.uniform(-10, 10, count), *rng.uniform(-3, 3, (2, count))], 1)
    sites = np.stack([p[:, :1] + rng.uniform(-15, 15, (count, n)), 10 * np.cos(ang),
                      10 * np.sin(ang)], -1)
    r = np.broadcast_to(CORNERS, (count, n, 3))
    d = sites - (p[:, None, :] + r)
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    G = np.concatenate([np.swapaxes(d, 1, 2), np.swapaxes(np.cross(r, d), 1, 2)], axis=1)
    upper = 30.0 * rng.uniform(0.5, 1.0, (count, n))
    w = np.einsum("bij,bj->bi", G, upper * rng.uniform(0.1, 0.9, (count, n)))
    return dict(G=G, w=w, upper=upper, mu=rng.uniform(20, 45, (count, n)),
                sigma=rng.uniform(2, 10, (count, n)), shoulder=np.full(count, 1.0 * n))


def loop_kernels(hlo_text: str) -> list[int]:
    """Kernel-launching instructions (fusions, library calls, copies) of each while-loop body of
    an optimised HLO module, innermost loops included, sorted: what one interior-point iteration
    costs in launches (each reads and writes its operands in memory)."""
    import re

    comps, name = {}, None
    for line in hlo_text.splitlines():
        m = re.match(r"^(?:ENTRY )?%?([\w.\-]+) .*\{\s*$", line)
        if m:
            name = m.group(1)
            comps[name] = []
        elif name is not None:
            comps[name].append(line)
    bodies = set(re.findall(r"body=%?([\w.\-]+)", hlo_text))
    kinds = re.compile(r"\s(fusion|custom-call|copy|dot|reduce|sort|scatter|gather|convolution)\(")
    return sorted(sum(1 for ln in comps.get(b, []) if kinds.search(ln)) for b in bodies)


def bench_jax(inst, dtype, size, chunk, boom, compact="auto", keep=None, threads=1, repeats=1):
    """One (morphology, dtype, batch) row; `keep` (dict) receives the first 4096 plans' status and
    log_p for the --before comparison. compact: "auto" / "on" / "off" (trees without the option:
    only "auto"). threads: host threads, each running the compiled planner on its own chunks
    (the chunk is then size / threads), as the evaluator runs its chunks on a CPU."""
    from concurrent.futures import ThreadPoolExecutor

    from rbmc.plan.tension import solve_tensions

    reps = int(np.ceil(size / len(inst["G"])))
    data = {k: np.concatenate([v] * reps)[:size].astype(dtype) for k, v in inst.items()}
    c = min(chunk, -(-size // threads))
    kw = {} if compact == "auto" else dict(compact=compact == "on")
    fn = jax.jit(lambda G, w, u, m, s, sh: solve_tensions(G, w, u, m, s, sh if boom else None, **kw))
    args0 = [jax.device_put(data[k][:c]) for k in ("G", "w", "upper", "mu", "sigma", "shoulder")]
    t0 = time.perf_counter()
    compiled = fn.lower(*args0).compile()
    t_compile = time.perf_counter() - t0
    kernels = loop_kernels(compiled.as_text())
    jax.block_until_ready(compiled(*args0))  # warm-up
    chunks = [[jax.device_put(data[k][i:i + c]) for k in ("G", "w", "upper", "mu", "sigma",
                                                          "shoulder")]
              for i in range(0, size - c + 1, c)]
    runs = []
    for _ in range(repeats):  # the fastest of `repeats` timed passes over the chunks
        t0 = time.perf_counter()
        if threads > 1:
            with ThreadPoolExecutor(threads) as pool:
                outs = list(pool.map(lambda a: jax.block_until_ready(compiled(*a)), chunks))
        else:
            outs = [compiled(*a) for a in chunks]
        jax.block_until_ready(outs)
        runs.append(time.perf_counter() - t0)
    t_run = min(runs)
    solved = c * len(chunks)
    st = np.concatenate([np.asarray(o.status) for o in outs])
    if keep is not None:
        keep["status"] = st[:4096].tolist()
        keep["log_p"] = np.concatenate([np.asarray(o.log_p) for o in outs])[:4096].astype(float).tolist()
    return dict(batch=size, chunk=c, threads=threads, compile_s=t_compile, loop_kernels=kernels,
                run_s=t_run, run_s_all=runs, solves_per_s=solved / t_run,
                optimal_share=float(np.mean(st == 0)),
                status_counts=np.bincount(st, minlength=7).tolist(),
                max_iterations_share=float(np.mean(st == 3)),
                median_iterations=float(np.median(np.concatenate([np.asarray(o.iterations) for o in outs]))),
                max_iterations=int(max(int(np.asarray(o.iterations).max()) for o in outs)))


def bench_reference(inst, count, boom):
    from rbmc.plan.tension import solve_tensions_reference

    t0 = time.perf_counter()
    for i in range(count):
        solve_tensions_reference(inst["G"][i], inst["w"][i], inst["upper"][i], inst["mu"][i],
                                 inst["sigma"][i], inst["shoulder"][i] if boom else None)
    dt = time.perf_counter() - t0
    return dict(count=count, s_per_solve=dt / count, solves_per_s=count / dt)


def bench_paper_baseline(inst, count):
    """The paper's formulation: cvxpy log_normcdf (quadratic approximation), DPP, re-solved."""
    import cvxpy as cp

    n = inst["G"].shape[-1]
    G, w, u = cp.Parameter((6, n)), cp.Parameter(6), cp.Parameter(n, nonneg=True)
    mu_s, inv_sig = cp.Parameter(n), cp.Parameter(n, nonneg=True)  # mu/sigma, 1/sigma (DPP)
    t = cp.Variable(n)
    prob = cp.Problem(cp.Maximize(cp.sum(cp.log_normcdf(mu_s - cp.multiply(inv_sig, t)))),
                      [t >= 0, t <= u, G @ t == w])
    assert prob.is_dcp(dpp=True)
    G.value, w.value, u.value = inst["G"][0], inst["w"][0], inst["upper"][0]
    mu_s.value, inv_sig.value = inst["mu"][0] / inst["sigma"][0], 1 / inst["sigma"][0]
    prob.solve(solver="CLARABEL")  # first solve compiles the problem
    t0 = time.perf_counter()
    for i in range(count):
        G.value, w.value, u.value = inst["G"][i], inst["w"][i], inst["upper"][i]
        mu_s.value, inv_sig.value = inst["mu"][i] / inst["sigma"][i], 1 / inst["sigma"][i]
        prob.solve(solver="CLARABEL")
    dt = time.perf_counter() - t0
    return dict(count=count, solver="CLARABEL", s_per_solve=dt / count, solves_per_s=count / dt)


def _run_before(args, tree: str) -> dict:
    """This script's rows for the planner of `tree`, in a child process (PYTHONPATH=tree)."""
    import subprocess
    import sys
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "before.json")
        cmd = [sys.executable, os.path.abspath(__file__), "--sizes", *map(str, args.sizes), "--dtypes",
               *args.dtypes, "--morphologies", *args.morphologies, "--chunk", str(args.chunk),
               "--ref-count", "0", "--repeats", str(args.repeats), "--out", out, "--keep-plans"]
        env = dict(os.environ, PYTHONPATH=os.path.abspath(tree))
        p = subprocess.run(cmd, env=env, capture_output=True, text=True)
        print(p.stdout, end="", flush=True)
        if p.returncode:
            raise RuntimeError(f"before: exit {p.returncode}\n{p.stderr[-3000:]}")
        with open(out) as f:
            return json.load(f)


def _agreement(now: dict, before: dict) -> dict:
    """Per (morphology/dtype, batch): plans (first 4096) whose status differs, the differing
    (before, now) status pairs, and max |log_p difference|."""
    out = {}
    for key, rows in now.items():
        for r, b in zip(rows, before.get(key, [])):
            if "plans" not in r or "plans" not in b:
                continue
            sa, sb = np.array(b["plans"]["status"]), np.array(r["plans"]["status"])
            la, lb = np.array(b["plans"]["log_p"]), np.array(r["plans"]["log_p"])
            diff = sa != sb
            out[f"{key}/{r['batch']}"] = dict(
                n=int(len(sa)), status_differs=int(diff.sum()),
                pairs=sorted({f"{x}->{y}" for x, y in zip(sa[diff].tolist(), sb[diff].tolist())}),
                max_abs_log_p_diff=float(np.max(np.abs(la - lb))))
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[1000, 10000, 100000])
    ap.add_argument("--dtypes", nargs="+", default=["float32", "float64"])
    ap.add_argument("--morphologies", nargs="+", default=["cable", "boom"])
    ap.add_argument("--ref-count", type=int, default=200)
    ap.add_argument("--chunk", type=int, default=100000)
    ap.add_argument("--out", default="results/bench/tension.json")
    ap.add_argument("--compact", choices=["auto", "on", "off"], default="auto",
                    help="lane compaction of this tree's planner (solve_tensions(compact=...))")
    ap.add_argument("--compact-stages", type=int, default=0,
                    help="compaction stages (rbmc.plan.tension.solver.COMPACT_STAGES; 0: the tree's own), "
                         "each compiles its own copy of the iteration: the compile-time vs throughput trade")
    ap.add_argument("--before", default=None, help="source tree of an earlier rbmc revision to measure too")
    ap.add_argument("--threads", type=int, default=0,
                    help="host threads running chunks side by side (0: as the evaluator, "
                         "rbmc.mc.devices.host_threads: the usable cores on a CPU, 1 on an accelerator)")
    ap.add_argument("--repeats", type=int, default=1,
                    help="timed passes over the batch; the fastest is reported (all in run_s_all)")
    ap.add_argument("--keep-plans", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    load_start = os.getloadavg()
    if args.compact_stages:
        from rbmc.plan.tension import solver
        solver.COMPACT_STAGES = args.compact_stages  # read when a program is traced
    if "float64" in args.dtypes:
        jax.config.update("jax_enable_x64", True)  # the benchmark's choice, not the library's
    rng = np.random.default_rng(0)
    inst = make_instances(rng, 4096)
    dev = jax.devices()[0]
    if args.threads < 1:
        try:
            from rbmc.mc.devices import host_threads
            args.threads = host_threads(dev.platform)
        except ImportError:  # a --before tree from before host threads: one
            args.threads = 1
    result = dict(
        machine=dict(platform=platform.platform(), processor=platform.processor(),
                     cpu_count=os.cpu_count(), python=platform.python_version()),
        device=dict(platform=dev.platform, device_kind=dev.device_kind,
                    count=len(jax.devices())),
        jax_version=jax.__version__, n_booms=8, jax={}, reference={}, paper_baseline=None)
    for morph in args.morphologies:
        boom = morph == "boom"
        for dt in args.dtypes:
            rows = []
            for size in args.sizes:
                keep = {} if (args.keep_plans or args.before) else None
                r = bench_jax(inst, np.dtype(dt), size, args.chunk, boom, args.compact, keep, args.threads,
                              args.repeats)
                if keep is not None:
                    r["plans"] = keep
                rows.append(r)
                print(f"jax {morph:5s} {dt} batch {size:>8d}: compile {r['compile_s']:.1f} s, "
                      f"loop kernels {r.get('loop_kernels')}, "
                      f"{r['solves_per_s']:.3g} solves/s ({r['optimal_share']:.3f} optimal)",
                      flush=True)
            result["jax"][f"{morph}/{dt}"] = rows
        if args.ref_count > 0:
            ref = bench_reference(inst, args.ref_count, boom)
            result["reference"][morph] = ref
            print(f"reference {morph}: {ref['s_per_solve'] * 1e3:.2f} ms/solve", flush=True)
    result["compact"] = args.compact
    from rbmc.plan.tension import solver
    result["compact_stages"] = getattr(solver, "COMPACT_STAGES", None)
    if args.before:
        print(f"== before: {args.before}", flush=True)
        before = _run_before(args, args.before)
        result["before"] = before["jax"]
        result["before_tree"] = os.path.basename(os.path.abspath(args.before))
        result["agreement"] = _agreement(result["jax"], before["jax"])
        for key, rows in result["jax"].items():
            for r, b in zip(rows, before["jax"].get(key, [])):
                print(f"{key} batch {r['batch']:>8d}: {b['solves_per_s']:.3g} -> {r['solves_per_s']:.3g} solves/s "
                      f"(x{r['solves_per_s'] / b['solves_per_s']:.2f})", flush=True)
        for key, a in result["agreement"].items():
            print(f"agreement {key}: {a['status_differs']}/{a['n']} statuses differ {a['pairs']}, "
                  f"max |d log_p| {a['max_abs_log_p_diff']:.2g}", flush=True)
    if args.ref_count > 0:
        result["paper_baseline"] = bench_paper_baseline(inst, args.ref_count)
        print(f"paper baseline (cvxpy log_normcdf DPP, Clarabel): "
              f"{result['paper_baseline']['s_per_solve'] * 1e3:.2f} ms/solve")
        best = max(r["solves_per_s"] for rows in result["jax"].values() for r in rows)
        result["headline"] = dict(best_jax_solves_per_s=best,
                                  speedup_vs_paper_baseline=best * result["paper_baseline"]["s_per_solve"])
        print(f"headline: {best:.3g} solves/s, {result['headline']['speedup_vs_paper_baseline']:.0f}x "
              "the paper-style cvxpy re-solve")
    result["load_avg"] = dict(start=load_start, end=os.getloadavg())
    if not args.keep_plans:  # the plans only serve the agreement above
        for rows in list(result["jax"].values()) + list(result.get("before", {}).values()):
            for r in rows:
                r.pop("plans", None)
    try:
        from rbmc.results.provenance import provenance

        result = {"provenance": provenance(), **result}
    except ImportError:  # an older tree (the --before child)
        pass
    os.makedirs(os.path.dirname(args.out) or ".", exist_ok=True)
    with open(args.out, "w") as f:
        json.dump(result, f, indent=1)


if __name__ == "__main__":
    main()
