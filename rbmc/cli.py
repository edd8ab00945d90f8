"""The ``rbmc`` command line. Each subcommand lives in ``rbmc/commands/<name>.py`` with
``add_parser(subparsers)`` and ``run(args) -> int``; they are imported lazily so that
``rbmc --help`` stays fast and no solver or viewer is imported unless needed."""

from __future__ import annotations

import argparse
import errno
import importlib
import sys

import rbmc  # light: the package's names are imported on first use
from rbmc.errors import InputError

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


#: OSErrors that mean the user named the wrong thing (bad input, exit 2); every other OSError
#: (permission denied, read-only file system, disk full, ...) is the environment (exit 1).
INPUT_ERRNOS = {errno.ENOENT, errno.EISDIR, errno.ENOTDIR, errno.ENAMETOOLONG, errno.ELOOP}


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def os_error_line(e: OSError) -> str:
    """'PATH: cause' of an OSError (both paths of a rename), without the errno noise."""
    cause = e.strerror or str(e)
    paths = [p for p in (e.filename, e.filename2) if p is not None]
    return _one_line(f"{' -> '.join(str(p) for p in paths)}: {cause}" if paths else cause)


def exit_code(e: OSError) -> int:
    return 2 if e.errno in INPUT_ERRNOS else 1


def main(argv: list[str] | None = None) -> int:
    """Run one subcommand. Bad input (``InputError``) and I/O errors become one line on stderr:
    exit 2 for bad input (including a missing path or a directory where a file belongs), exit 1
    for the environment (permissions, read-only or full disk). Any other exception, an internal
    ValueError included, is a bug and keeps its traceback."""
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except InputError as e:  # a validation error: it names the field or file
        print(f"rbmc: error: {_one_line(e)}", file=sys.stderr)
        return 2
    except OSError as e:
        print(f"rbmc: error: {os_error_line(e)}", file=sys.stderr)
        return exit_code(e)
    except KeyboardInterrupt:
        print("rbmc: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
