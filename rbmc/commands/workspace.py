"""``rbmc workspace CONFIG``: run a workspace study (paper Fig. 6) and print its volume table."""

from __future__ import annotations

import os
import sys

from rbmc.errors import InputError


def add_parser(subparsers):
    help_ = ("compute the manipulation-workspace volumes of naive vs optimal (and robust: planning.planners) "
             "stances (paper Fig. 6)")
    p = subparsers.add_parser("workspace", help=help_, description=help_ + ".")
    p.add_argument("config", help="an rbmc config with a [workspace] section, TOML (e.g. configs/paper/fig6.toml)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", dest="overrides",
                   help="override a config value, e.g. --set workspace.samples=100000 or "
                        "--set 'workspace.metrics=[\"ball_radius\"]' (repeatable)")
    p.add_argument("--json", metavar="FILE", help="also write the study's records and summary to this JSON file")
    p.add_argument("--quiet", action="store_true", help="print only the table, no progress lines")
    p.set_defaults(func=run)


def run(args) -> int:
    import jax

    # Entry point, not library: the boom margin's barrier path needs float64 (see shoulder.py).
    jax.config.update("jax_enable_x64", True)
    from rbmc.workspace.study import format_table, load_study, run_study

    if args.json and os.path.isdir(args.json):  # before hours of work
        raise InputError(f"--json {args.json!r}: is a directory, expected a file path")
    cfg = load_study(args.config, args.overrides)
    log = (lambda *a, **k: None) if args.quiet else (lambda msg: print(msg, file=sys.stderr))
    robust = None
    if "robust" in cfg.planning.planners:  # the study's layer is below rbmc.mc: the planner is passed in
        from rbmc.mc.robust import plan_robust as robust
    result = run_study(cfg, log=log, robust_planner=robust)
    print(format_table(result))
    if args.json:
        from rbmc.commands.plan import write_json_file

        write_json_file(args.json, {k: v for k, v in result.items() if k != "grids"}, "--json")
    return 0
