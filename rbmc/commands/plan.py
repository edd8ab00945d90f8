"""``rbmc plan``: plan stances and print the stance table.

``rbmc plan --sites FILE`` plans for one sites file with the default robot (cables) and the default
single-pose task (hold the 10 kg body against Mars gravity at the origin: w = (0, 0, 37.1, 0, 0, 0),
basis +-I6, unit sigma). ``rbmc plan CONFIG [--set k=v]`` plans every (cave, task family, task, planner) of an experiment
config exactly as ``rbmc run`` does (same caves, tasks, options and plan cache), prints the table
and writes it as JSON (``--json``, default ``<output>/stances.json``).
"""

from __future__ import annotations

import os
import sys

from rbmc.errors import InputError


def add_parser(subparsers) -> None:
    help_ = "plan stances (where each boom grasps) and print the stance table"
    p = subparsers.add_parser(
        "plan", help=help_,
        description=help_ + ": every stance of a config as `rbmc run` plans them, or one stance for a sites file "
                            "(default robot and single-pose hold task).")
    p.add_argument("config", nargs="?", help="experiment config, TOML: plan its stances as `rbmc run` would")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config value (with CONFIG), e.g. --set caves.count=2")
    p.add_argument("--sites", metavar="FILE", help="plan one stance for this sites file (JSON list of sites)")
    # Values are checked by plan_stance (one-line errors naming the field), not by argparse choices.
    p.add_argument("--method", default="optimal", help="stance planner: optimal, naive or heuristic (default optimal)")
    p.add_argument("--formulation", default="fast",
                   help="optimal planner: fast (exact branch and bound) or paper (the paper's MILP) (default fast)")
    p.add_argument("--quality", default="unit",
                   help="site quality: unit (all sites good) or limit-surface (default unit)")
    p.add_argument("--confidence", type=float, default=0.95, metavar="P",
                   help="confidence of the limit-surface strength bound, in (0.5, 1) (default 0.95)")
    p.add_argument("--solver", default="highs",
                   help="MILP solver of the paper formulation and the naive planner: highs or scip (default highs)")
    p.add_argument("--time-limit", type=float, default=300.0, metavar="S",
                   help="planning time limit per stance, seconds (default 300)")
    p.add_argument("--cache-dir", default=None, metavar="DIR", help="reuse and store plans in this folder (default: no cache)")
    p.add_argument("--json", dest="json_out", default=None, metavar="FILE", help="also write the plans as JSON to this file")
    p.set_defaults(func=run)


def write_json_file(path: str, obj, option: str) -> None:
    """Write ``obj`` as JSON to ``path`` atomically (rbmc.results.io: temp file beside it, removed
    on any failure, so nothing partial is left). A directory at ``path`` is an InputError naming
    ``option``; I/O failures are OSErrors naming the path."""
    from rbmc.results.io import write_json

    if os.path.isdir(path):
        raise InputError(f"{option} {path!r}: is a directory, expected a file path")
    try:
        write_json(path, obj)
    except OSError as e:
        if e.filename is not None:
            raise
        raise OSError(e.errno, e.strerror, path) from e  # e.g. ENOSPC from write(): name the file


def run(args) -> int:
    from rbmc.models import Cave, Robot, hold_task
    from rbmc.plan.stance import plan_stance
    from rbmc.plan.stance.table import print_table

    if args.sites is None:
        if args.config is not None:
            return _run_config(args, print_table)
        raise InputError("plan: give a CONFIG or --sites FILE")
    cave = Cave.load(args.sites)
    robot = Robot()
    task = hold_task(robot)
    plan = plan_stance(robot, cave, task, args.method, formulation=args.formulation, quality=args.quality,
                       confidence=args.confidence, solver=args.solver, time_limit=args.time_limit,
                       cache_dir=args.cache_dir)
    d = plan.to_dict()
    if args.json_out:
        write_json_file(args.json_out, d, "--json")
    print_table([{"cave": os.path.basename(args.sites), **d}], file=sys.stdout)
    return 0


def _run_config(args, print_table) -> int:
    from rbmc.config import expand_sweep, load_config
    from rbmc.mc.planning import plan_stances
    from rbmc.scenario import build_caves

    cfg = load_config(args.config, args.overrides)
    out = os.path.abspath(cfg.output)
    rows = []
    for point, cell in expand_sweep(cfg):
        caves = build_caves(cell)
        _, plans = plan_stances(cell, caves, os.path.join(out, "stance-cache") if cell.planning.cache else None)
        tag = " ".join(f"{k}={v}" for k, v in point.items())
        for (ci, fam, ti, planner), plan in plans.items():
            rows.append({"cave": f"{ci} {fam}[{ti}] {tag}".strip(), "family": fam, "task": ti, "point": point,
                         **plan.to_dict()})
    print_table(rows, title=f"Stance plans of {cfg.name}", file=sys.stdout)
    write_json_file(args.json_out or os.path.join(out, "stances.json"), rows, "--json")
    return 0
