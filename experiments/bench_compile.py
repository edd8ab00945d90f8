"""Compile cost of the evaluator's stage programs: trace + lower seconds, XLA compile seconds, size.

    python experiments/bench_compile.py [--label NAME] [--dtypes float64 float32] [--chunk 8192]
        [--out results/bench/compile.json]

For each stage program of ``rbmc.mc.evaluator`` (sampling, geometry, tensions; cables and booms;
the single-pose task (1 step) and pick-and-place (4 steps)), built from the evaluator's own stage
inputs (``rbmc.mc.batch.Batch.arrays`` of one tiny planned cell of the default config, a chunk of
``--chunk // steps`` trials, as ``evaluate_planned`` makes them), it measures:

- ``lower_s``: trace + lower (``jax.jit(f).lower(*args)``);
- ``compile_s``: XLA compile of the lowered module (``.compile()``);
- ``stablehlo_ops``: operations in the lowered StableHLO module (before XLA's optimisations);
- ``hlo_instructions``: instructions of the optimised HLO module XLA compiled (after fusion etc.);
- ``lower_cpu_s``, ``compile_cpu_s``: the same two steps in CPU seconds of this process (all its
  threads), less sensitive than wall seconds to other processes on a shared machine.

JAX's persistent compilation cache is off (RBMC_JAX_CACHE=off, jax_compilation_cache_dir unset),
and every program is a fresh ``jax.jit``, so every row is a real compile. A trivial program is
compiled first, so that XLA's one-time start-up is not charged to the first stage. Each program is
run once after compiling, to give the next stage real inputs. ``--label`` names the code measured
(e.g. "before" / "after"); results of other labels already in ``--out`` are kept, so the same
script run on two source trees leaves both in one file. The float64 re-check of float32 runs
(``evaluator._refine``) compiles the float64 programs again at chunks of 256-4096; not measured here.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import tempfile
import time

os.environ["RBMC_JAX_CACHE"] = "off"

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)  # float64 programs; float32 ones take float32 inputs

import numpy as np  # noqa: E402

from rbmc.config import load_config  # noqa: E402
from rbmc.mc import batch as mc_batch  # noqa: E402
from rbmc.mc.devices import Placement  # noqa: E402
from rbmc.mc.planning import plan_cell  # noqa: E402
from rbmc.mc.programs import ProgramCache  # noqa: E402
from rbmc.mc.progress import NullProgress  # noqa: E402
from rbmc.results import provenance  # noqa: E402

#: A tiny cell of the default config (its shapes are the Fig. 7 study's: 8 booms, 20 sites,
#: both task families); unit quality so that the naive stance is evaluable in every cave.
CELL = ["name=bench_compile", "caves.count=1", "tasks.trials=4", "planning.planners=['naive']",
        "planning.quality=unit", "planning.workers=1", "planning.cache=false", "evaluation.progress=false"]

def stablehlo_ops(text: str) -> int:
    """Operations of a lowered module's StableHLO text (one per line; func/return lines excluded)."""
    return sum(1 for line in text.splitlines()
               if re.search(r"\b(stablehlo|chlo|mhlo)\.[a-z_]+", line) and not line.lstrip().startswith("func"))


def hlo_instructions(text: str) -> int:
    """Instructions of an optimised HLO module's text (lines ``name = type op(...)``)."""
    return sum(1 for line in text.splitlines() if re.match(r"\s*(ROOT )?[%\w.\-]+ = ", line))


def measure(name: str, fn, static: tuple, args: tuple) -> tuple[dict, object]:
    """Lower and compile ``fn(*static, *args)`` as the evaluator's ProgramCache does; run it once."""
    jitted = jax.jit(lambda *a: fn(*static, *a))
    t0, c0 = time.perf_counter(), time.process_time()
    lowered = jitted.lower(*args)
    t1, c1 = time.perf_counter(), time.process_time()
    compiled = lowered.compile()
    t2, c2 = time.perf_counter(), time.process_time()
    out = jax.block_until_ready(compiled(*args))
    t3 = time.perf_counter()
    row = dict(program=name, lower_s=round(t1 - t0, 3), compile_s=round(t2 - t1, 3), total_s=round(t2 - t0, 3),
               lower_cpu_s=round(c1 - c0, 3), compile_cpu_s=round(c2 - c1, 3),
               run_s=round(t3 - t2, 3), stablehlo_ops=stablehlo_ops(lowered.as_text()),
               hlo_instructions=hlo_instructions(compiled.as_text() or ""))
    print(f"{name:46s} lower {row['lower_s']:6.2f} s  compile {row['compile_s']:6.2f} s (cpu {row['compile_cpu_s']:6.2f})  "
          f"stablehlo {row['stablehlo_ops']:6d}  hlo {row['hlo_instructions']:6d}", flush=True)
    return row, out


def stage_rows(cell, dtype_name: str, chunk: int) -> list[dict]:
    placement = Placement.create(False)
    batch = mc_batch.Batch([cell], dtype_name, placement, ProgramCache(), NullProgress(), mc_batch.capacity_of([cell]))
    rows, sampled = [], {}
    for block in batch.blocks():
        family, morphology = block.family, block.morphology
        if not block.entries:
            raise SystemExit(f"bench_compile: no evaluable stance for {family}; change CELL")
        data = batch.arrays(block, batch.dtype, refine=False)
        n_steps = data.n_steps
        per_chunk = placement.round(max(1, chunk // n_steps))
        gi = placement.shard(np.zeros(per_chunk, np.int32))
        tj = placement.shard(np.arange(per_chunk, dtype=np.int32) % cell.cfg.tasks.trials)
        tag = f"[{family}, {dtype_name}, {per_chunk} x {n_steps}]"
        groups, tasks = data.groups, data.tasks
        dtype = groups.sites.dtype.type
        n_booms = groups.sites.shape[1]
        if family not in sampled:  # sampling does not depend on the morphology: once per family
            row, sampled[family] = measure(f"sampling{tag}", mc_batch._sample, (n_booms, dtype),
                                           (tasks, groups.task, gi, tj))
            rows.append(dict(row, stage="sampling", family=family, morphology=None, dtype=dtype_name,
                             trials=per_chunk, steps=n_steps))
        samples = sampled[family]
        row, geo = measure(f"geometry/{morphology}{tag}", mc_batch._geometry, (morphology,), (groups, gi, samples))
        rows.append(dict(row, stage="geometry", family=family, morphology=morphology, dtype=dtype_name,
                         trials=per_chunk, steps=n_steps))
        compact = batch.compaction(block.group_of.size, n_steps)  # the evaluator's choice for this pass
        row, _ = measure(f"tensions/{morphology}{tag}", mc_batch._tensions, (morphology, compact),
                         (groups, gi, geo, samples))
        rows.append(dict(row, stage="tensions", family=family, morphology=morphology, dtype=dtype_name,
                         trials=per_chunk, steps=n_steps))
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--label", default="current", help="name of the code measured (kept apart in --out)")
    ap.add_argument("--dtypes", nargs="+", default=["float64", "float32"], choices=["float64", "float32"])
    ap.add_argument("--chunk", type=int, default=8192, help="instances (trials x steps) per chunk")
    ap.add_argument("--out", default="results/bench/compile.json")
    args = ap.parse_args(argv)
    if jax.config.jax_compilation_cache_dir is not None:
        raise SystemExit("bench_compile: the persistent compilation cache is configured; unset it")
    load0 = [round(x, 2) for x in os.getloadavg()]
    cfg = load_config(None, CELL + [f"evaluation.chunk_size={args.chunk}"])
    t = time.perf_counter()
    with tempfile.TemporaryDirectory() as cache:
        cell = plan_cell(cfg, cache, workers=1)
    planning_s = time.perf_counter() - t
    jax.jit(lambda x: x + 1).lower(np.zeros(3)).compile()  # XLA start-up, not charged to a stage
    rows = []
    for dtype_name in args.dtypes:
        rows += stage_rows(cell, dtype_name, args.chunk)
    totals = {}
    for r in rows:
        key = f"{r['stage']}/{r['dtype']}"
        totals[key] = round(totals.get(key, 0.0) + r["total_s"], 3)
    result = dict(
        label=args.label, chunk=args.chunk, backend=jax.default_backend(), jax_version=jax.__version__,
        load_average_before=load0, load_average_after=[round(x, 2) for x in os.getloadavg()],
        planning_s=round(planning_s, 2), persistent_cache=None, programs=rows, totals_s=totals,
        provenance=provenance())
    print("totals (trace + lower + compile, s):", json.dumps(totals), flush=True)
    data = {}
    if os.path.exists(args.out):
        with open(args.out) as f:
            data = json.load(f)
    data.setdefault("runs", {})[args.label] = result
    data["about"] = __doc__.split("\n\n")[0].strip()
    data["provenance"] = result["provenance"]  # of the latest run written (tests/test_results_fresh.py)
    os.makedirs(os.path.dirname(args.out) or ".", exist_ok=True)
    with open(args.out, "w") as f:
        json.dump(data, f, indent=1)


if __name__ == "__main__":
    main()
