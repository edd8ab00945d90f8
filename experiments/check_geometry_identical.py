"""Stance plans of the paper's Fig. 7 inputs are unchanged by the shared zonotope geometry.

Plans every (cave, family, task, planner) stance of ``configs/paper/fig7.toml`` (the cable model,
as the sweep does; booms reuse the stance) in a child process per source tree, without the stance
cache, and compares: assignments and statuses identical, metric / gap / bound equal to 1e-12
relative. Timings are not compared.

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


def dump(path: str, caves: int) -> None:
    """Plan the stances with the rbmc on sys.path and write them as JSON to ``path``."""
    import rbmc
    from rbmc.config.loader import load_config
    from rbmc.mc.planning import plan_cave
    from rbmc.mc.scenario import build_caves

    cfg = load_config(CONFIG, [f"caves.count={caves}"])
    out = {"rbmc": os.path.dirname(rbmc.__file__), "plans": {}}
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
    ap.add_argument("--caves", type=int, default=10, help="caves of fig7 to plan (1..10, default 10)")
    ap.add_argument("--dump", help="plan with the rbmc on sys.path and write the plans here (child mode)")
    ap.add_argument("--reuse", action="store_true", help="reuse existing before/after dumps in --workdir")
    ap.add_argument("--workdir", default=os.path.join(HERE, "runs", "check_geometry"), help="where dumps go")
    args = ap.parse_args()
    if not 1 <= args.caves <= 10:
        sys.exit(f"--caves: {args.caves}; allowed 1..10")
    if args.dump:
        dump(args.dump, args.caves)
        return
    if not args.before:
        sys.exit("--before: required (the previous source tree)")
    os.makedirs(args.workdir, exist_ok=True)
    paths = {}
    for name, tree in (("before", args.before), ("after", args.after)):
        paths[name] = os.path.join(args.workdir, f"{name}-{args.caves}.json")
        if not (args.reuse and os.path.exists(paths[name])):
            _child(tree, paths[name], args.caves)
    with open(paths["before"]) as fh:
        before = json.load(fh)
    with open(paths["after"]) as fh:
        after = json.load(fh)
    assert before["rbmc"] != after["rbmc"], f"both dumps came from {before['rbmc']}"
    diffs = compare(before["plans"], after["plans"])
    print(f"{len(before['plans'])} stances ({args.caves} caves): before {before['rbmc']}, after {after['rbmc']}")
    for d in diffs:
        print("DIFF", d)
    print("identical" if not diffs else f"{len(diffs)} differences")
    sys.exit(1 if diffs else 0)


if __name__ == "__main__":
    main()
