"""``rbmc run [CONFIG] [--set key=value ...]``: evaluate a config (the shipped default, the paper's Fig. 7 study, if none)."""

from __future__ import annotations

import importlib.util
import os
import sys

from rbmc.commands.summary import FORMATS  # light: the table code imports rich only when it prints
from rbmc.errors import InputError


def add_parser(sub) -> None:
    help_ = "evaluate a config: plan stances, run the trials, print the failure table"
    p = sub.add_parser("run", help=help_, description=help_ + "; finished cells of an earlier run are kept.")
    p.add_argument("config", nargs="?", help="experiment config, TOML (default: the shipped default, configs/default.toml: the paper's Fig. 7 study)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config value, e.g. --set tasks.trials=100 or --set sweep.caves.sites=[10,20]")
    p.add_argument("--output", metavar="DIR", help="run directory (default: the config's output, e.g. runs/default)")
    p.add_argument("--overwrite", action="store_true",
                   help="replace the results in --output if they are of another config (never applies to a folder "
                        "that is not an rbmc run directory)")
    p.add_argument("--no-progress", action="store_true", help="do not show the stage progress")
    p.add_argument("--format", choices=FORMATS, default="table",
                   help="final table: table (terminal), markdown or csv (default table)")
    p.add_argument("--dashboard", action="store_true", help="also build the Rerun dashboard (.rrd) at the end")
    p.add_argument("--executor", choices=["local", "ray"], default="local",
                   help="run sweep cells here (local) or on a Ray cluster (ray; needs rbmc[ray]) (default local)")
    p.add_argument("--address", metavar="ADDR", help="Ray cluster address, e.g. auto or HOST:6379 (with --executor ray)")
    p.set_defaults(func=run)


def run(args) -> int:
    from rbmc.config import load_config
    from rbmc.mc.rundir import RunDirLocked

    if args.executor == "ray":
        _require_ray()
    cfg = load_config(args.config, args.overrides)
    output = args.output or cfg.output
    try:
        if args.executor == "ray":
            from rbmc.mc.ray_executor import run_ray

            top = run_ray(cfg, output, address=args.address, log=_log, overwrite=args.overwrite)
        else:
            from rbmc.mc.programs import enable_compilation_cache
            from rbmc.mc.run import run as run_local

            enable_compilation_cache()  # the CLI's choice (RBMC_JAX_CACHE), not the library's

            if args.no_progress or not cfg.evaluation.progress:
                top = run_local(cfg, output, progress=False, log=_log, overwrite=args.overwrite)
            elif sys.stderr.isatty():  # a live rich view; elsewhere one plain line per stage (progress=True)
                from rbmc.commands.progress_view import RichStages

                with RichStages() as view:
                    top = run_local(cfg, output, progress=view, log=_log, overwrite=args.overwrite)
            else:
                top = run_local(cfg, output, progress=True, log=_log, overwrite=args.overwrite)
    except RunDirLocked as e:  # exit 1, not 2: the input is fine, the same command works once the other run ends
        print(f"rbmc: error: {e}", file=sys.stderr)
        return 1
    from rbmc.commands.summary import print_summary

    print_summary(top, args.format)
    print(f"results: {os.path.abspath(output)}")
    if args.dashboard:
        from rbmc.dash import build_dashboard

        path = build_dashboard(output)
        print(f"dashboard: {path}  (open with: rerun {path})")
    return 0 if top["complete"] else 1


def _require_ray() -> None:
    """--executor ray without Ray installed: one line saying how to install it."""
    if importlib.util.find_spec("ray") is None:
        raise InputError('--executor ray: Ray is not installed; install it with: pip install "rbmc[ray]"')


def _log(msg: str) -> None:
    print(msg, file=sys.stderr)
