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
    p.add_argument("--overwrite", action="store_true",
                   help="replace the results in --output if they are of another config (or start it afresh); "
                        "never applies to a folder that is not an rbmc run directory")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--dashboard", action="store_true", help="build the Rerun dashboard (.rrd) at the end")
    p.add_argument("--executor", choices=["local", "ray"], default="local", help="where sweep cells run")
    p.add_argument("--address", help="Ray cluster address (with --executor ray)")
    p.set_defaults(func=run)


def run(args) -> int:
    from rbmc.config import load_config
    from rbmc.mc.rundir import RunDirLocked

    cfg = load_config(args.config, args.overrides)
    output = args.output or cfg.output
    try:
        if args.executor == "ray":
            from rbmc.mc.ray_executor import run_ray

            top = run_ray(cfg, output, address=args.address, log=_log, overwrite=args.overwrite)
        else:
            from rbmc.mc.run import run as run_local

            top = run_local(cfg, output, progress=False if args.no_progress else None, log=_log,
                            overwrite=args.overwrite)
    except RunDirLocked as e:  # exit 1, not 2: the input is fine, the same command works once the other run ends
        print(f"rbmc: error: {e}", file=sys.stderr)
        return 1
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
