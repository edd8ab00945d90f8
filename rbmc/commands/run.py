"""``rbmc run [CONFIG] [--set key=value ...]``: evaluate a config (the shipped default, the paper's Fig. 7 study, if none)."""

from __future__ import annotations

import os
import sys


def add_parser(sub) -> None:
    p = sub.add_parser("run", help="run the Monte-Carlo evaluation of a config (resumes a finished run directory)")
    p.add_argument("config", nargs="?", help="TOML config (default: the shipped default config = configs/default.toml, the paper's Fig. 7 study)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config key, e.g. --set tasks.trials=100 (sweep axes: --set sweep.caves.sites=[10,20])")
    p.add_argument("--output", help="run directory (default: the config's output)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--dashboard", action="store_true", help="build the Rerun dashboard (.rrd) at the end")
    p.add_argument("--executor", choices=["local", "ray"], default="local", help="where sweep cells run")
    p.add_argument("--address", help="Ray cluster address (with --executor ray)")
    p.set_defaults(func=run)


def run(args) -> int:
    from rbmc.config import load_config

    cfg = load_config(args.config, args.overrides)
    output = args.output or cfg.output
    if args.executor == "ray":
        from rbmc.mc.ray_executor import run_ray

        top = run_ray(cfg, output, address=args.address, log=_log)
    else:
        from rbmc.mc.run import run as run_local

        if args.no_progress or not cfg.evaluation.progress:
            top = run_local(cfg, output, progress=False, log=_log)
        elif sys.stderr.isatty():  # a live rich view; elsewhere one plain line per stage (progress=True)
            from rbmc.commands.progress_view import RichStages

            with RichStages() as view:
                top = run_local(cfg, output, progress=view, log=_log)
        else:
            top = run_local(cfg, output, progress=True, log=_log)
    from rbmc.commands.summary import print_summary

    print_summary(top)
    print(f"results: {os.path.abspath(output)}")
    if args.dashboard:
        from rbmc.dash import build_dashboard

        path = build_dashboard(output)
        print(f"dashboard: {path}  (open with: rerun {path})")
    return 0 if top["complete"] else 1


def _log(msg: str) -> None:
    print(msg, file=sys.stderr)
