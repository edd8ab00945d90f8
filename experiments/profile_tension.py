"""Where the batched tension planner spends its device time: a kernel-by-kernel profile.

    python experiments/profile_tension.py [--size 1000000] [--dtypes float32] [--morphologies cable boom]
        [--reps 3] [--top 25] [--out results/bench/tension-profile.json]

For each (morphology, dtype): the planner of ``bench_tension`` (same instances, jit of
``solve_tensions`` with its defaults) is compiled, warmed up, then run ``--reps`` times under
``jax.profiler.trace(create_perfetto_trace=True)``. The trace's device-side events (CUDA kernels
and memcpys, on the tracks of the ``/device:...`` processes) are summed by kernel name, and the
``--top`` heaviest are written with their share of the device time, their launch count, and the
HLO of the fusion each one runs where the kernel's name matches an instruction of the compiled
module's text (truncated; null where it does not: XLA's GPU kernel names often differ from the
module's instruction names, as in results/bench/tension-profile-h100.json). The wall time of the traced runs is recorded beside
the summed kernel time, so launch gaps show. On a CPU the trace has no device tracks; the script
then records the host-side XLA events instead (their names are the thunks' names; the trace's
own cost per event inflates the wall time, so compare kernels' shares and per-launch times, not
the traced rate, with untraced benchmarks).
"""

from __future__ import annotations

import argparse
import collections
import glob
import gzip
import json
import os
import re
import sys
import tempfile
import time

import jax
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_tension import make_instances  # noqa: E402


def _fusion_hlo(hlo: str, name: str, limit: int = 1500) -> str | None:
    """The text of the fused computation (or instruction) named ``name`` in an optimised HLO module."""
    base = name.split(":")[0].strip()
    # an instruction `%name = ... fusion(...), calls=%fused_computation.N` -> that computation
    m = re.search(r"^\s*%?" + re.escape(base) + r" = .*?calls=%?([\w.\-]+)", hlo, re.M)
    target = m.group(1) if m else base
    m2 = re.search(r"^%?" + re.escape(target) + r" .*?\{\n(.*?)^\}", hlo, re.M | re.S)
    if m2:
        return m2.group(1)[:limit]
    return m.group(0)[:limit] if m else None


def _device_events(trace: dict):
    """(name, duration us) of every complete event on a device track, and whether any was found."""
    events = trace["traceEvents"] if isinstance(trace, dict) else trace
    procs = {e["pid"]: e.get("args", {}).get("name", "") for e in events
             if e.get("ph") == "M" and e.get("name") == "process_name"}
    dev = {pid for pid, n in procs.items() if "/device:" in n and "CPU" not in n.upper()}
    out = [(e["name"], float(e.get("dur", 0.0))) for e in events if e.get("ph") == "X" and e.get("pid") in dev]
    if out:
        return out, True
    # On a CPU each thunk (a fusion, a library call, a copy) is one host event named after its HLO
    # instruction; Python frames ("$file:line ...") and the executor's own spans ("ThunkExecutor::...")
    # are not kernels.
    host = [(e["name"], float(e.get("dur", 0.0))) for e in events if e.get("ph") == "X"
            and re.fullmatch(r"[A-Za-z_][\w.\-]*", e["name"])]
    return host, False


def profile_one(inst, morph: str, dtype, size: int, reps: int, top: int) -> dict:
    from rbmc.plan.tension import solve_tensions

    boom = morph == "boom"
    reps_inst = int(np.ceil(size / len(inst["G"])))
    data = {k: np.concatenate([v] * reps_inst)[:size].astype(dtype) for k, v in inst.items()}
    args = [jax.device_put(data[k]) for k in ("G", "w", "upper", "mu", "sigma", "shoulder")]
    fn = jax.jit(lambda G, w, u, m, s, sh: solve_tensions(G, w, u, m, s, sh if boom else None))
    compiled = fn.lower(*args).compile()
    hlo = compiled.as_text()
    jax.block_until_ready(compiled(*args))
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        with jax.profiler.trace(tmp, create_perfetto_trace=True):
            for _ in range(reps):
                jax.block_until_ready(compiled(*args))
        wall = (time.perf_counter() - t0) / reps
        path = glob.glob(os.path.join(tmp, "**", "perfetto_trace.json.gz"), recursive=True)[0]
        with gzip.open(path) as f:
            trace = json.load(f)
    events, on_device = _device_events(trace)
    total = collections.Counter()
    count = collections.Counter()
    for name, dur in events:
        total[name] += dur
        count[name] += 1
    busy = sum(total.values()) / reps
    rows = []
    for name, dur in total.most_common(top):
        rows.append(dict(kernel=name, ms_per_run=dur / reps / 1e3, share=dur / max(sum(total.values()), 1e-9),
                         launches_per_run=count[name] / reps, us_per_launch=dur / count[name],
                         hlo=_fusion_hlo(hlo, name)))
    return dict(morphology=morph, dtype=np.dtype(dtype).name, batch=size, reps=reps, device_tracks=on_device,
                wall_ms_per_run=wall * 1e3, kernel_ms_per_run=busy / 1e3, distinct_kernels=len(total),
                launches_per_run=sum(count.values()) / reps,
                us_per_launch=sum(total.values()) / max(sum(count.values()), 1), solves_per_s_traced=size / wall,
                top=rows)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--size", type=int, default=1_000_000)
    ap.add_argument("--dtypes", nargs="+", default=["float32"])
    ap.add_argument("--morphologies", nargs="+", default=["cable", "boom"])
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--top", type=int, default=25)
    ap.add_argument("--out", default="results/bench/tension-profile.json")
    args = ap.parse_args(argv)
    if "float64" in args.dtypes:
        jax.config.update("jax_enable_x64", True)
    from rbmc.results import provenance

    inst = make_instances(np.random.default_rng(0), 20000)
    runs = []
    for morph in args.morphologies:
        for dt in args.dtypes:
            r = profile_one(inst, morph, np.dtype(dt).type, args.size, args.reps, args.top)
            print(f"{morph}/{dt}: wall {r['wall_ms_per_run']:.1f} ms, kernels {r['kernel_ms_per_run']:.1f} ms, "
                  f"{r['launches_per_run']:.0f} launches, {r['distinct_kernels']} distinct", flush=True)
            for row in r["top"][:12]:
                print(f"   {row['share']:6.1%} {row['ms_per_run']:8.2f} ms x{row['launches_per_run']:6.0f}  {row['kernel'][:90]}")
            runs.append(r)
    d = jax.devices()[0]
    out = dict(benchmark="tension_profile", provenance=provenance(),
               device=dict(platform=d.platform, kind=d.device_kind), args=vars(args), runs=runs)
    os.makedirs(os.path.dirname(args.out) or ".", exist_ok=True)
    with open(args.out, "w") as f:
        json.dump(out, f, indent=1)


if __name__ == "__main__":
    main()
