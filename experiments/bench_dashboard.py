"""Benchmark: build_dashboard on a synthetic 1e6-trial run directory (same schema as rbmc.mc.run:
records.parquet, stances.json, summary.json, config.json), timing the build and the .rrd size.

    python experiments/bench_dashboard.py [--trials 1000000] [--out results/bench/dashboard.json]

Targets (issue 7): under 30 s on 2 cores and under 50 MB for 1e6 trials. The build runs in a
fresh subprocess so that import time (rerun, pyarrow, rbmc) is counted as a user sees it.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=1_000_000)
    ap.add_argument("--out", default=os.path.join(ROOT, "results", "bench", "dashboard.json"))
    ap.add_argument("--repeats", type=int, default=2)
    args = ap.parse_args(argv)
    sys.path.insert(0, ROOT)
    import numpy as np
    import pyarrow
    import rerun

    from rbmc.dash.synthetic import write_synthetic_run
    from rbmc.results.provenance import provenance

    with tempfile.TemporaryDirectory(prefix="rbmc-bench-dash-") as tmp:
        run_dir = os.path.join(tmp, "run")
        t = time.perf_counter()
        write_synthetic_run(run_dir, n_trials=args.trials, sweep_sites=(20,), n_caves=10, seed=0, rollouts=True)
        t_synth = time.perf_counter() - t
        records = os.path.join(run_dir, "cells", "cell-0000", "records.parquet")
        import pyarrow.parquet as pq

        n_rows = pq.read_metadata(records).num_rows
        code = ("import time, json; t = time.perf_counter(); from rbmc.dash import build_dashboard; "
                f"p = build_dashboard({run_dir!r}); print(json.dumps({{'s': time.perf_counter() - t, 'path': p}}))")
        runs = []
        for _ in range(args.repeats):
            t = time.perf_counter()
            out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True)
            wall = time.perf_counter() - t
            inner = json.loads(out.stdout.strip().splitlines()[-1])
            runs.append({"process_wall_s": wall, "build_dashboard_s_incl_imports": inner["s"]})
        size = os.path.getsize(inner["path"])
        parquet_bytes = os.path.getsize(records)
    result = {
        "provenance": provenance(),
        "benchmark": "build_dashboard on a synthetic run (1 cell, 10 caves x 2 families x 2 planners x 2 "
                     "morphologies, 8 booms, 16 rollouts x 50 steps)",
        "n_trials": int(n_rows), "records_parquet_bytes": parquet_bytes,
        "runs": runs, "best_build_s": min(r["build_dashboard_s_incl_imports"] for r in runs),
        "best_process_wall_s": min(r["process_wall_s"] for r in runs),
        "rrd_bytes": size, "rrd_mb": size / 1e6, "synthesis_s": t_synth,
        "targets": {"build_s": 30, "rrd_mb": 50},
        "machine": {"platform": platform.platform(), "processor": platform.processor() or platform.machine(),
                    "cpu_count": os.cpu_count(), "note": "shared 2-core CPU machine, other jobs running"},
        "device": "cpu", "versions": {"python": platform.python_version(), "rerun-sdk": rerun.__version__,
                                      "numpy": np.__version__, "pyarrow": pyarrow.__version__},
    }
    result["pass"] = result["best_build_s"] < 30 and result["rrd_mb"] < 50
    os.makedirs(os.path.dirname(args.out), exist_ok=True)
    with open(args.out, "w") as f:
        json.dump(result, f, indent=1)
        f.write("\n")
    print(json.dumps(result, indent=1))
    return 0 if result["pass"] else 1


if __name__ == "__main__":
    sys.exit(main())
