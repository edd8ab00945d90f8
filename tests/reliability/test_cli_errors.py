"""I/O and decode errors at the CLI boundary (issue 16, section 6): one line naming the path and
the cause, exit 2 for bad input, 1 for the environment, no partial files; internal errors keep
their traceback; keys that cannot be swept are refused. Each test runs the real CLI
(``rbmc.cli.main`` in-process, so that the environment faults can be injected)."""

from __future__ import annotations

import builtins
import errno
import json
import os

import pytest

from rbmc.cli import main
from rbmc.models import sample_cave


def _sites(tmp_path) -> str:
    path = tmp_path / "sites.json"
    path.write_text(json.dumps(sample_cave(10, 0).to_sites()))
    return str(path)


def _run(capsys, argv):
    code = main(argv)
    cap = capsys.readouterr()
    return code, cap.err.strip().splitlines()


def _assert_line(code, err, want_code, *needles):
    assert code == want_code and len(err) == 1 and err[0].startswith("rbmc: error: "), (code, err)
    for n in needles:
        assert n in err[0], (n, err[0])


def _files(folder) -> list[str]:
    return sorted(os.path.relpath(os.path.join(d, f), folder) for d, _, fs in os.walk(folder) for f in fs)


# ------------------------------------------------------------------ bad input: exit 2
def test_plan_sites_is_a_directory(tmp_path, capsys):
    code, err = _run(capsys, ["plan", "--sites", str(tmp_path)])
    _assert_line(code, err, 2, str(tmp_path), "is a directory")


@pytest.mark.parametrize("text,cause", [
    ("[" + "1" + "0" * 400 + "]", "too large"),
    ("[" * 100_000 + "]" * 100_000, "nested too deeply"),
])
def test_plan_sites_undecodable_json(tmp_path, capsys, text, cause):
    path = tmp_path / "sites.json"
    path.write_text(text)
    code, err = _run(capsys, ["plan", "--sites", str(path)])
    _assert_line(code, err, 2, str(path), cause)


def test_plan_json_is_a_directory_leaves_no_temp_file(tmp_path, capsys):
    sites = _sites(tmp_path)
    out = tmp_path / "out"
    out.mkdir()
    before = _files(tmp_path)
    code, err = _run(capsys, ["plan", "--sites", sites, "--method", "naive", "--json", str(out)])
    _assert_line(code, err, 2, "--json", str(out), "is a directory")
    assert _files(tmp_path) == before


def test_workspace_config_is_a_directory(tmp_path, capsys):
    code, err = _run(capsys, ["workspace", str(tmp_path)])
    _assert_line(code, err, 2, str(tmp_path), "is a directory")


def test_workspace_config_with_caves_not_a_table(tmp_path, capsys):
    path = tmp_path / "ws.toml"
    path.write_text("caves = 5\n")
    code, err = _run(capsys, ["workspace", str(path)])
    _assert_line(code, err, 2, "caves", "expected a table")


def test_workspace_boolean_mass(tmp_path, capsys):
    path = tmp_path / "ws.toml"
    path.write_text("[robot]\nmass = true\n")
    code, err = _run(capsys, ["workspace", str(path)])
    _assert_line(code, err, 2, "robot.mass", "expected a number")


def test_summary_json_that_is_a_directory(tmp_path, capsys):
    (tmp_path / "summary.json").mkdir()
    code, err = _run(capsys, ["summary", str(tmp_path)])
    _assert_line(code, err, 2, "summary.json", "Is a directory")


def test_dashboard_of_a_directory_without_a_run(tmp_path, capsys):
    pytest.importorskip("rerun")
    code, err = _run(capsys, ["dashboard", str(tmp_path)])
    _assert_line(code, err, 2, str(tmp_path))


@pytest.mark.parametrize("override,needle", [
    ("sweep=5", "sweep"),
    ('sweep.output=["a", "b"]', "sweep.output: cannot be a sweep axis"),
    ("sweep.evaluation.chunk_size=[64, 128]", "sweep.evaluation.chunk_size: cannot be a sweep axis"),
    ('sweep.name=["a", "b"]', "sweep.name: cannot be a sweep axis"),
])
def test_run_rejects_keys_that_cannot_be_swept(tmp_path, capsys, override, needle):
    out = tmp_path / "run"
    code, err = _run(capsys, ["run", "--set", override, "--output", str(out), "--no-progress"])
    _assert_line(code, err, 2, needle)
    assert not out.exists()


def test_sweep_table_with_an_execution_key_in_a_config_file(tmp_path, capsys):
    path = tmp_path / "c.toml"
    path.write_text('[sweep]\n"evaluation.progress" = [true, false]\n')
    code, err = _run(capsys, ["plan", str(path)])
    _assert_line(code, err, 2, "sweep.evaluation.progress")


# ------------------------------------------------------------------ environment: exit 1
def _deny_writes_under(monkeypatch, folder):
    """Simulate a read-only folder (the tests may run as root, where chmod does not stop writes):
    every open for writing of a path under ``folder`` raises PermissionError naming the path."""
    folder = os.path.abspath(folder)
    real_open, real_os_open = builtins.open, os.open

    def under(path):
        try:
            return os.path.abspath(os.fspath(path)).startswith(folder + os.sep)
        except TypeError:
            return False

    def fake_open(file, mode="r", *a, **k):
        if under(file) and any(c in mode for c in "wax+"):
            raise PermissionError(errno.EACCES, "Permission denied", os.fspath(file))
        return real_open(file, mode, *a, **k)

    def fake_os_open(path, flags, *a, **k):
        if under(path) and flags & (os.O_WRONLY | os.O_RDWR | os.O_CREAT):
            raise PermissionError(errno.EACCES, "Permission denied", os.fspath(path))
        return real_os_open(path, flags, *a, **k)

    monkeypatch.setattr(builtins, "open", fake_open)
    monkeypatch.setattr(os, "open", fake_os_open)


def test_plan_json_into_a_read_only_folder(tmp_path, capsys, monkeypatch):
    sites = _sites(tmp_path)
    ro = tmp_path / "ro"
    ro.mkdir()
    _deny_writes_under(monkeypatch, ro)
    code, err = _run(capsys, ["plan", "--sites", sites, "--method", "naive", "--json", str(ro / "plan.json")])
    _assert_line(code, err, 1, str(ro), "Permission denied")
    assert _files(ro) == []


def test_plan_json_on_a_full_disk_leaves_nothing(tmp_path, capsys, monkeypatch):
    """ENOSPC from the write itself (no file name in the error): the line names the target file."""
    import rbmc.results.io as io

    sites = _sites(tmp_path)
    out = tmp_path / "out"
    out.mkdir()

    def full(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(io.os, "fsync", full)
    code, err = _run(capsys, ["plan", "--sites", sites, "--method", "naive", "--json", str(out / "plan.json")])
    _assert_line(code, err, 1, str(out / "plan.json"), "No space left on device")
    assert _files(out) == []


def test_dashboard_out_in_a_read_only_folder(tmp_path, capsys, monkeypatch):
    pytest.importorskip("rerun")
    from rbmc.dash.synthetic import write_synthetic_run

    run = tmp_path / "run"
    write_synthetic_run(str(run), n_trials=50, sweep_sites=(10,), n_caves=1)
    ro = tmp_path / "ro"
    ro.mkdir()
    _deny_writes_under(monkeypatch, ro)
    code, err = _run(capsys, ["dashboard", str(run), "--out", str(ro / "d.rrd")])
    _assert_line(code, err, 1, str(ro / "d.rrd"), "Permission denied")
    assert _files(ro) == []


def test_config_file_permission_denied(tmp_path, capsys, monkeypatch):
    path = tmp_path / "c.toml"
    path.write_text("")
    real_open = builtins.open

    def deny(file, mode="r", *a, **k):
        if os.fspath(file) == str(path):
            raise PermissionError(errno.EACCES, "Permission denied", str(path))
        return real_open(file, mode, *a, **k)

    monkeypatch.setattr(builtins, "open", deny)
    code, err = _run(capsys, ["plan", str(path)])
    _assert_line(code, err, 1, str(path), "Permission denied")


# ------------------------------------------------------------------ internal errors are bugs
def test_internal_value_error_keeps_its_traceback(tmp_path, monkeypatch):
    """Only InputError is 'bad input'; a ValueError from inside rbmc propagates (today's main
    printed it as one 'bad input' line with exit 2)."""
    import rbmc.plan.stance as stance

    def broken(*a, **k):
        raise ValueError("internal: shapes (3,) and (4,) not aligned")

    monkeypatch.setattr(stance, "plan_stance", broken)
    with pytest.raises(ValueError, match="internal"):
        main(["plan", "--sites", _sites(tmp_path)])
