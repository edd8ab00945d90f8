"""Run the README's test command several times in a row and record each run's wall time, outcome
counts and the machine's load (results/bench/suite.json).

    python experiments/bench_suite.py [--runs 3] [--label loaded] [-- PYTEST_ARGS ...]

Used for the README's statement of how long the suite takes and for the record that it passes
repeatedly on a loaded machine (run it beside another heavy process and say so with --label).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time
import xml.etree.ElementTree as ET

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)

from rbmc.results import provenance  # noqa: E402

#: tests/reliability files -> the README's reliability categories
CATEGORIES = {
    "test_inputs": "bad input (configs, TOML files at the CLI, API calls)",
    "test_extremes": "extreme values at every entry point",
    "test_cli_errors": "I/O and decode errors at the CLI",
    "test_rundir": "run-directory hazards (foreign folders, locks, other configs, damage)",
    "test_resume": "kills and damaged files, resumed",
    "test_faults": "solver faults",
    "test_determinism": "determinism",
    "test_numerics": "degenerate and badly scaled numerics",
}
COUNTS = re.compile(r"(\d+) (passed|failed|skipped|xfailed|xpassed|errors?|deselected)")


def reliability_counts(junit: str) -> dict:
    """Per category of tests/reliability: test cases tried and clean (passed), from pytest's JUnit XML."""
    out = {}
    if not os.path.exists(junit):
        return out
    for case in ET.parse(junit).iter("testcase"):
        module = case.get("classname", "").rsplit(".", 1)[-1]
        if not case.get("classname", "").startswith("tests.reliability.") or module not in CATEGORIES:
            continue
        entry = out.setdefault(module, {"category": CATEGORIES[module], "tried": 0, "clean": 0, "skipped": 0})
        entry["tried"] += 1
        bad = case.find("failure") is not None or case.find("error") is not None
        skipped = case.find("skipped") is not None
        entry["skipped"] += skipped
        entry["clean"] += not bad and not skipped
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--label", default="", help="what else ran on the machine meanwhile (free text)")
    ap.add_argument("--out", default=os.path.join(ROOT, "results", "bench", "suite.json"))
    ap.add_argument("pytest_args", nargs="*", help="extra pytest arguments (after --)")
    args = ap.parse_args()
    runs = []
    for i in range(args.runs):
        load0 = os.getloadavg()
        t0 = time.perf_counter()
        junit = os.path.join(tempfile.mkdtemp(prefix="rbmc-suite-"), "junit.xml")
        proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "--junitxml", junit,
                               *args.pytest_args], cwd=ROOT, capture_output=True, text=True)
        wall = time.perf_counter() - t0
        last = [ln for ln in proc.stdout.strip().splitlines() if COUNTS.search(ln)][-1:]
        counts = {k.rstrip("s") if k.startswith("error") else k: int(n) for n, k in COUNTS.findall(last[0])} if last else {}
        runs.append({"run": i + 1, "wall_s": round(wall, 1), "returncode": proc.returncode, "counts": counts,
                     "load_average_start": [round(x, 2) for x in load0],
                     "load_average_end": [round(x, 2) for x in os.getloadavg()], "summary_line": last[0] if last else "",
                     "reliability": reliability_counts(junit)})
        print(f"run {i + 1}: rc {proc.returncode}, {wall:.0f} s, {counts}", flush=True)
        if proc.returncode != 0:
            print(proc.stdout[-6000:], proc.stderr[-3000:], sep="\n")
    result = {"benchmark": "suite", "command": "python -m pytest " + " ".join(args.pytest_args), "label": args.label,
              "runs": runs, "all_passed": all(r["returncode"] == 0 for r in runs), "provenance": provenance()}
    os.makedirs(os.path.dirname(args.out), exist_ok=True)
    with open(args.out, "w") as f:
        json.dump(result, f, indent=1)
    print(f"wrote {args.out}")
    return 0 if result["all_passed"] else 1


if __name__ == "__main__":
    sys.exit(main())
