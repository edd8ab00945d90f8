"""The command line answers help and argument errors without importing the heavy stack, every
command and argument has a help line, and missing optional extras get one line saying how to install."""

import json
import subprocess
import sys

import pytest

from rbmc.cli import COMMANDS, build_parser, main

HEAVY = ("jax", "jaxlib", "cvxpy", "mujoco", "pyarrow", "rerun", "ray", "scipy", "numpy", "pydantic")

PROBE = """
import json, sys
from rbmc.cli import build_parser
try:
    build_parser().parse_args(sys.argv[1:])
except SystemExit as e:
    code = e.code
else:
    code = None
print(json.dumps({"code": code, "heavy": sorted(m for m in %r if m in sys.modules)}))
""" % (HEAVY,)


@pytest.mark.parametrize("argv", [["--help"], *[[c, "--help"] for c in COMMANDS],
                                  ["run", "--executor", "spark"], ["summary"], ["nosuchcommand"]])
def test_help_and_argument_errors_import_nothing_heavy(argv):
    # A fresh interpreter: what parsing imports, not what this test session already holds.
    out = subprocess.run([sys.executable, "-c", PROBE, *argv], capture_output=True, text=True, timeout=120)
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert result["code"] == (0 if argv[-1] == "--help" else 2), out.stderr
    assert result["heavy"] == [], f"{argv}: imported {result['heavy']}"


def _subparsers(parser):
    (action,) = [a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction"]
    return action


def test_every_command_and_argument_has_a_one_line_help():
    parser = build_parser()
    assert parser.description and "``" not in parser.description
    sub = _subparsers(parser)
    helps = {a.dest: a.help for a in sub._choices_actions}
    assert sorted(helps) == sorted(COMMANDS)
    for name, sp in sub.choices.items():
        assert helps[name] and "\n" not in helps[name] and "``" not in helps[name], name
        assert sp.description and "``" not in sp.description and ":" != sp.description[-1], name
        for action in sp._actions:
            if action.dest == "help":
                continue
            assert action.help, f"{name} {action.option_strings or action.dest}: no help"
            assert "\n" not in action.help and "``" not in action.help, (name, action.dest)


def test_executor_ray_without_ray_is_one_line_with_the_install_command(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "ray", None)  # as if Ray were not installed
    out = tmp_path / "never"
    code = main(["run", "--executor", "ray", "--output", str(out), "--no-progress"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1, err
    assert 'pip install "rbmc[ray]"' in err[0]
    assert not out.exists()
