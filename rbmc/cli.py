"""The ``rbmc`` command line. Each subcommand lives in ``rbmc/commands/<name>.py`` with
``add_parser(subparsers)`` and ``run(args) -> int``; they are imported lazily so that
``rbmc --help`` stays fast and no solver or viewer is imported unless needed."""

from __future__ import annotations

import argparse
import importlib
import sys

import rbmc  # light: the package's names are imported on first use

COMMANDS = {
    "run": "rbmc.commands.run",
    "summary": "rbmc.commands.summary",
    "plan": "rbmc.commands.plan",
    "workspace": "rbmc.commands.workspace",
    "dashboard": "rbmc.commands.dashboard",
}


DESCRIPTION = ("Plan ReachBot stances and tensions and measure, over many randomised tasks, how often "
               "they fail and why (geometric, stochastic, dynamic).")
EPILOG = "Start with `rbmc run` (the paper's study on the default config); `rbmc COMMAND --help` for details."


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # exit code 2 with one clear line, as argparse does, minus the usage dump
        self.exit(2, f"rbmc: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="rbmc", description=DESCRIPTION, epilog=EPILOG)
    parser.add_argument("--version", action="version", version=f"rbmc {rbmc.__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser, title="commands",
                                metavar="COMMAND")
    for name, module in COMMANDS.items():
        try:
            mod = importlib.import_module(module)
        except ModuleNotFoundError as e:
            if e.name == module:
                continue  # subcommand not installed in this build
            raise
        mod.add_parser(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except ValueError as e:  # bad input anywhere below: one line, exit code 2
        print(f"rbmc: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("rbmc: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
