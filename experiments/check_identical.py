"""Check that a refactor changed no result: the summaries of configs/smoke.toml and of Fig. 7 (its
three model variants), made by this tree and by an earlier one, byte for byte.

    python experiments/check_identical.py --before .before [--studies smoke fig7] [--out results/bench/identical.json]

``--before`` is the source tree of the earlier revision (e.g. ``git archive <rev> rbmc experiments
configs pyproject.toml | tar -x -C .before``). Each tree runs in its own processes, from an empty
stance cache and an empty compilation cache, so planning is compared too. Every run directory's
summary.json and every cell's summary.json must be equal as bytes; every cell's stances.json must
have the same stances (assignments, statuses exactly; metrics, bounds, gaps, tension bounds to
1e-12 relative; the search statistics and solve times are not compared). The script exits 1 and
lists the files that differ otherwise. The JSON records both revisions, and for each summary.json
that differs the values that do ("changes").
"""

from __future__ import annotations

import argparse
import filecmp
import json
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
COMPARED = ("summary.json", "stances.json")


def _run(tree: str, study: str, out: str) -> float:
    """One study made by ``tree`` into ``out``; returns its wall time, s."""
    env = {**os.environ, "PYTHONPATH": tree, "RBMC_JAX_CACHE": os.path.join(out, "jit")}
    if study == "smoke":
        argv = [sys.executable, "-m", "rbmc.cli", "run", os.path.join(tree, "configs", "smoke.toml"),
                "--output", os.path.join(out, "smoke"), "--no-progress"]
    else:
        argv = [sys.executable, os.path.join(tree, "experiments", "fig7.py"), "--study", "main",
                "--output", os.path.join(out, "fig7"), "--results", os.path.join(out, "fig7-results")]
    t = time.perf_counter()
    p = subprocess.run(argv, cwd=tree, env=env, capture_output=True, text=True)
    if p.returncode not in (0, 1):  # 1: a run with failed cells still writes its summaries
        raise SystemExit(f"{study} in {tree} failed ({p.returncode}):\n{p.stderr[-3000:]}")
    return time.perf_counter() - t


def _files(folder: str) -> list[str]:
    """Relative paths of the compared files under a run folder (the stance cache excluded)."""
    found = []
    for dirpath, dirs, names in os.walk(folder):
        dirs[:] = [d for d in dirs if d not in ("stance-cache", "jit")]
        found += [os.path.relpath(os.path.join(dirpath, n), folder) for n in names if n in COMPARED]
    return sorted(found)


def _same(a: str, b: str) -> bool:
    """summary.json: equal bytes. stances.json: every stance the same (``_same_stance``)."""
    if os.path.basename(a) == "summary.json":
        return filecmp.cmp(a, b, shallow=False)
    with open(a) as fa, open(b) as fb:
        sa, sb = json.load(fa), json.load(fb)
    return len(sa) == len(sb) and all(_same_stance(x, y) for x, y in zip(sa, sb))


#: Stance fields that must be equal exactly, and those equal to RTOL relative (the search's
#: arithmetic may round differently in the last bits; the search statistics in ``details`` and
#: the solve times may differ and are not compared).
EXACT = ("cave", "family", "task", "planner", "assignment", "status", "method", "formulation", "solver",
         "incumbent_source", "quality_model")
CLOSE = ("metric", "gap", "bound", "quality", "upper")
RTOL = 1e-12


def _same_stance(x: dict, y: dict) -> bool:
    if any(x.get(k) != y.get(k) for k in EXACT):
        return False
    for k in CLOSE:
        u, v = x.get(k), y.get(k)
        if (u is None) != (v is None):
            return False
        if u is not None and not np.allclose(u, v, rtol=RTOL, atol=0.0, equal_nan=True):
            return False
    return True


def compare(before: str, after: str) -> dict:
    """Byte comparison of the compared files of two run folders."""
    a, b = _files(before), _files(after)
    common = sorted(set(a) & set(b))
    differ = [f for f in common if not _same(os.path.join(before, f), os.path.join(after, f))]
    changes = {f: _changes(os.path.join(before, f), os.path.join(after, f))
               for f in differ if os.path.basename(f) == "summary.json"}
    return {"files": len(common), "identical": len(common) - len(differ), "differ": differ,
            "changes": changes, "only_before": sorted(set(a) - set(b)), "only_after": sorted(set(b) - set(a))}


def _changes(a: str, b: str, limit: int = 40) -> list[str]:
    """The leaves of two summary.json files that differ, as "path: before -> after" (at most limit)."""
    with open(a) as fa, open(b) as fb:
        x, y = json.load(fa), json.load(fb)
    out: list[str] = []

    def walk(u, v, path):
        if len(out) >= limit:
            return
        if isinstance(u, dict) and isinstance(v, dict):
            for k in sorted(set(u) | set(v)):
                walk(u.get(k), v.get(k), f"{path}/{k}")
        elif isinstance(u, list) and isinstance(v, list) and len(u) == len(v):
            for i, (p, q) in enumerate(zip(u, v)):
                walk(p, q, f"{path}[{i}]")
        elif u != v:
            out.append(f"{path}: {u!r} -> {v!r}")

    walk(x, y, "")
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--before", required=True, help="source tree of the earlier revision")
    ap.add_argument("--studies", nargs="+", choices=["smoke", "fig7"], default=["smoke", "fig7"])
    ap.add_argument("--work", default=None, help="folder for the run directories (default: a temp dir)")
    ap.add_argument("--out", default=os.path.join(ROOT, "results", "bench", "identical.json"))
    args = ap.parse_args(argv)
    sys.path.insert(0, ROOT)
    from rbmc.results import provenance, write_json

    work = args.work or tempfile.mkdtemp(prefix="rbmc-identical-")
    before_tree = os.path.abspath(args.before)
    load = os.getloadavg()
    studies = {}
    for study in args.studies:
        walls = {}
        for label, tree in (("before", before_tree), ("after", ROOT)):
            walls[label] = round(_run(tree, study, os.path.join(work, label)), 1)
        folder = "smoke" if study == "smoke" else "fig7"
        result = compare(os.path.join(work, "before", folder), os.path.join(work, "after", folder))
        result["wall_s"] = walls
        studies[study] = result
        print(f"{study}: {result['identical']}/{result['files']} files identical"
              + (f"; differ: {result['differ']}" if result["differ"] else ""), flush=True)
    before_version = _version(before_tree)
    ok = all(not s["differ"] and not s["only_before"] and not s["only_after"] and s["files"] for s in studies.values())
    write_json(args.out, {"provenance": provenance(), "before": {"tree": os.path.relpath(before_tree, ROOT),
                                                                 "rbmc": before_version},
                          "compared": list(COMPARED), "studies": studies, "identical": ok,
                          "load_average": [round(x, 2) for x in load],
                          "note": "each tree ran in its own processes from empty stance and compilation caches"})
    print(f"identical: {ok}  ({args.out})")
    return 0 if ok else 1


def _version(tree: str) -> str:
    with open(os.path.join(tree, "rbmc", "__init__.py")) as f:
        return next((line.split("=")[1].strip().strip('"') for line in f if line.startswith("__version__")), "?")


if __name__ == "__main__":
    sys.exit(main())
