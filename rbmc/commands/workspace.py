"""``rbmc workspace CONFIG``: run a workspace study (paper Fig. 6) and print its volume table."""

from __future__ import annotations

import json
import sys


def add_parser(subparsers):
    help_ = "compute the manipulation-workspace volumes of naive vs optimal stances (paper Fig. 6)"
    p = subparsers.add_parser("workspace", help=help_, description=help_ + ".")
    p.add_argument("config", help="workspace-study config, TOML (e.g. configs/paper/fig6.toml)")
    p.add_argument("--json", metavar="FILE", help="also write the study's records and summary to this JSON file")
    p.add_argument("--quiet", action="store_true", help="print only the table, no progress lines")
    p.set_defaults(func=run)


def run(args) -> int:
    import jax

    # Entry point, not library: the boom margin's barrier path needs float64 (see shoulder.py).
    jax.config.update("jax_enable_x64", True)
    from rbmc.workspace.study import format_table, load_config, run_study

    cfg = load_config(args.config)
    log = (lambda *a, **k: None) if args.quiet else (lambda msg: print(msg, file=sys.stderr))
    result = run_study(cfg, log=log)
    print(format_table(result))
    if args.json:
        out = {k: v for k, v in result.items() if k != "grids"}
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1)
    return 0
