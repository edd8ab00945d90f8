"""Interrupted and damaged run directories: a sweep killed with SIGKILL resumes to the bytes of an
uninterrupted run; truncated or garbage result files are redone, never read; results of another
format give a clear message; outputs stay inside the run directory."""

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from rbmc.cli import main
from rbmc.config import load_config
from rbmc.mc.run import run
from rbmc.results import SEAL, read_json, read_parquet, seal_problem

TINY = ["caves.count=1", "caves.sites=10", "tasks.trials=20", "tasks.families=['single_pose']",
        "planning.planners=['optimal']", "robot.morphologies=['cable']", "evaluation.chunk_size=32",
        "evaluation.progress=false", "planning.time_limit=30"]
SWEEP = ["sweep.tasks.trials=[20, 24, 28]"]
ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
COUNTS = {"kills": 0, "damaged_files": 0}


def _quiet(*_):
    pass


@pytest.fixture(scope="module")
def clean(tmp_path_factory):
    """An uninterrupted in-process run of the 3-cell sweep (the reference bytes)."""
    out = tmp_path_factory.mktemp("clean") / "run"
    top = run(load_config(None, TINY + SWEEP), str(out), log=_quiet)
    assert top["complete"]
    return out


def _same_as_clean(out, clean):
    assert (out / "summary.json").read_bytes() == (clean / "summary.json").read_bytes()
    for c in range(3):
        cell = f"cells/cell-{c:04d}"
        assert (out / cell / "summary.json").read_bytes() == (clean / cell / "summary.json").read_bytes(), cell
        assert (out / cell / "stances.json").exists()
        a, b = read_parquet(str(out / cell / "records.parquet")), read_parquet(str(clean / cell / "records.parquet"))
        assert a.keys() == b.keys()
        # Outcomes and every integer column are equal; float columns to rounding: a resumed cell may
        # be evaluated in another batch of cells than in the clean run (the tension planner's blocks
        # then hold other instances), as with another chunk size (rbmc.mc.run).
        for k in a:
            if np.issubdtype(np.asarray(a[k]).dtype, np.floating):
                np.testing.assert_allclose(a[k], b[k], rtol=1e-12, atol=1e-12, err_msg=f"{cell} {k}")
            else:
                np.testing.assert_array_equal(a[k], b[k], err_msg=f"{cell} {k}")


def _cli(out):
    return [sys.executable, "-m", "rbmc.cli", "run", "--output", str(out), "--no-progress",
            *[x for t in TINY + SWEEP for x in ("--set", t)]]


@pytest.mark.slow
def test_sigkill_mid_sweep_then_resume_gives_the_uninterrupted_bytes(tmp_path, clean, capsys):
    """Correct wherever the kill lands: it waits (on state) for the first cell's seal, then kills;
    the run may be anywhere from writing cell 1 to having finished. Every assertion is about what
    the run directory holds at the kill, whatever that is (tests/reliability/test_rundir.py kills
    at every single write, deterministically)."""
    out = tmp_path / "killed"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(_cli(out), cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    first = out / "cells/cell-0000" / SEAL
    while not first.exists():  # poll the file system for the state; no deadline (pytest's own timeout)
        assert proc.poll() is None, proc.stderr.read().decode()[-2000:]
        time.sleep(0.02)
    os.kill(proc.pid, signal.SIGKILL)  # a no-op on a process that has already exited
    rc = proc.wait()
    proc.stderr.close()
    assert rc in (-signal.SIGKILL, 0), rc
    COUNTS["kills"] += 1
    # The run directory is consistent: the top summary lists sealed cells only (all but at most
    # the one sealed just before the kill), "complete" only when all three are listed.
    sealed = [c for c in range(3) if seal_problem(str(out / f"cells/cell-{c:04d}")) is None]
    assert sealed[0] == 0 and sealed == list(range(len(sealed)))
    top = json.loads((out / "summary.json").read_text())
    listed = [c["cell"] for c in top["cells"]]
    assert listed == [f"cell-{c:04d}" for c in sealed[: len(listed)]] and len(sealed) - len(listed) in (0, 1)
    assert top["complete"] == (len(listed) == 3)
    capsys.readouterr()
    assert main(["summary", str(out)]) == (0 if top["complete"] else 1)
    if not top["complete"]:
        assert capsys.readouterr().out.strip().splitlines()[-1] == (
            f"{len(listed)} of 3 cells finished; re-run the same command to finish")

    res = subprocess.run(_cli(out), cwd=ROOT, env=env, capture_output=True, text=True, timeout=400)
    assert res.returncode == 0, res.stderr[-3000:]
    for c, trials in enumerate((20, 24, 28)):
        how = "finished earlier, kept" if c in sealed else "evaluating"
        assert f"cell-{c:04d} tasks.trials={trials}: {how}" in res.stderr, res.stderr[-3000:]
    _same_as_clean(out, clean)
    # A second resume finds everything finished and rewrites identical bytes.
    res = subprocess.run(_cli(out), cwd=ROOT, env=env, capture_output=True, text=True, timeout=400)
    assert res.returncode == 0 and res.stderr.count("finished earlier, kept") == 3, res.stderr[-3000:]
    _same_as_clean(out, clean)


def _copy(src, dst):
    import shutil

    shutil.copytree(src, dst)
    return dst


DAMAGE = {
    "summary-truncated": ("summary.json", lambda b: b[: len(b) // 2]),
    "summary-empty": ("summary.json", lambda b: b""),
    "summary-garbage": ("summary.json", lambda b: b"\x00\xff garbage {"),
    "summary-not-a-dict": ("summary.json", lambda b: b"[1, 2, 3]\n"),
    "summary-other-hash": ("summary.json", lambda b: b.replace(b'"hash": "', b'"hash": "0')),
    "summary-other-format": ("summary.json", lambda b: b.replace(b'"format": 2', b'"format": 0', 1)),
    "summary-edited-rate": ("summary.json", lambda b: b.replace(b'"rate": 0.', b'"rate": 0.0', 1)),
    "summary-status-error": ("summary.json", lambda b: b.replace(b'"status": "done"', b'"status": "error"')),
    "records-truncated": ("records.parquet", lambda b: b[: len(b) // 2]),
    "records-garbage": ("records.parquet", lambda b: b"PAR1" + b"\x00" * 64 + b"PAR1"),
    "records-empty": ("records.parquet", lambda b: b""),
    "records-missing": ("records.parquet", None),
    "records-of-another-cell": ("records.parquet", "swap"),
    # The footer (and so the row count and format metadata) intact: only the content hash tells.
    "records-bytes-flipped-mid": ("records.parquet", lambda b: b[: len(b) // 2 - 1000]
                                  + bytes(x ^ 0xFF for x in b[len(b) // 2 - 1000: len(b) // 2 + 1000])
                                  + b[len(b) // 2 + 1000:]),
    "records-same-rows-other-values": ("records.parquet", "rescale"),
    "stances-edited": ("stances.json", lambda b: b.replace(b'"metric": ', b'"metric": 1', 1)),
    "config-edited": ("config.json", lambda b: b.replace(b'"seed": ', b'"seed": 1', 1)),
    "seal-missing": (SEAL, None),
    "seal-of-another-cell": (SEAL, "swap"),
    "seal-garbage": (SEAL, lambda b: b"\x00 not json"),
}


def _rescaled(path):
    """The same records with every margin doubled: same rows, labels and format metadata."""
    import io

    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pq.read_table(path)
    i = table.column_names.index("margin")
    table = table.set_column(i, "margin", pa.compute.multiply(table.column("margin"), 2.0))
    buf = io.BytesIO()
    pq.write_table(table, buf, compression="zstd")
    return buf.getvalue()


@pytest.mark.parametrize("damage", list(DAMAGE))
def test_damaged_cell_files_are_redone_not_read(tmp_path, clean, damage):
    out = _copy(clean, tmp_path / "run")
    name, how = DAMAGE[damage]
    path = out / "cells/cell-0001" / name
    if how is None:
        path.unlink()
    elif how == "swap":
        path.write_bytes((out / "cells/cell-0000" / name).read_bytes())  # 20 rows where 24 belong
    elif how == "rescale":
        path.write_bytes(_rescaled(path))
    else:
        path.write_bytes(how(path.read_bytes()))
    COUNTS["damaged_files"] += 1
    log = []
    top = run(load_config(None, TINY + SWEEP), str(out), log=log.append)
    assert top["complete"]
    assert [m.split(": ", 1)[1].split(" (")[0] for m in log if m.startswith("[")] == [
        "finished earlier, kept", "evaluating", "finished earlier, kept"], log
    if how is not None and name != "summary.json":  # the log says which file made the cell be redone
        assert name in log[1] or SEAL in log[1], log
    _same_as_clean(out, clean)


def test_damaged_top_summary_and_stance_cache_are_not_trusted(tmp_path, clean):
    out = _copy(clean, tmp_path / "run")
    (out / "summary.json").write_bytes(b'{"format": 2, "cells": [')  # killed while... (never: atomic) or disk damage
    (entry,) = list((out / "stance-cache").iterdir())  # the three cells share their one stance
    entry.write_text('{"assignment": [0, 1')  # half-written plan
    COUNTS["damaged_files"] += 2
    for c in (1, 2):
        (out / f"cells/cell-{c:04d}/summary.json").unlink()
    log = []
    top = run(load_config(None, TINY + SWEEP), str(out), log=log.append)
    assert top["complete"]
    _same_as_clean(out, clean)
    # Cell 1 met the bad entry: re-planned, overwritten and reported; cell 2 then hit the good one.
    assert [m for m in log if "stance-cache" in m] == [
        f"  cell-0001: 1 bad stance-cache entries re-planned and overwritten ({entry}: not JSON)"], log
    rejected = [read_json(str(out / f"cells/cell-{c:04d}/timings.json"))["stance_cache_rejected"] for c in (1, 2)]
    assert rejected == [1, 0]
    (stance,) = read_json(str(out / "cells/cell-0001/stances.json"))
    assert stance["details"]["cache_rejected"] == f"{entry}: not JSON" and stance["status"] == "optimal"


def test_no_temporary_files_left_and_everything_inside_the_run_dir(tmp_path, clean):
    files = [os.path.relpath(os.path.join(d, f), clean) for d, _, fs in os.walk(clean) for f in fs]
    assert sorted(f for f in files if os.path.basename(f).startswith(".")) == [".rbmc-lock", ".rbmc-run"], files
    assert sorted(f for f in files if not f.startswith("stance-cache")) == sorted(
        [".rbmc-lock", ".rbmc-run", "config.json", "summary.json"]
        + [f"cells/cell-{c:04d}/{n}" for c in range(3) for n in
           ("config.json", "stances.json", "records.parquet", "timings.json", "summary.json", SEAL)])


@pytest.mark.parametrize("content, needle", [
    ({"format": 1, "cells": []}, "results format 1"),
    ({"format": 99, "cells": []}, "results format 99"),
    ({"cells": []}, "results format None"),
    ([1, 2], "results format None"),
    (None, "not valid JSON"),
])
def test_summary_of_another_version_is_a_clear_error(tmp_path, capsys, content, needle):
    d = tmp_path / "foreign"
    d.mkdir()
    (d / "summary.json").write_text("{ truncated" if content is None else json.dumps(content))
    assert main(["summary", str(d)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0] and "summary.json" in err[0], err
    # ... and `rbmc run` refuses to write into it (not a run directory of this rbmc): nothing touched.
    before = {f: (f.stat().st_mtime_ns, f.read_bytes()) for f in d.iterdir()}
    assert main(["run", "--output", str(d), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    fmt = content.get("format") if isinstance(content, dict) else None
    assert len(err) == 1 and (f"format {fmt}" if fmt else "not an rbmc run directory") in err[0], err
    assert {f: (f.stat().st_mtime_ns, f.read_bytes()) for f in d.iterdir()} == before


def test_summary_of_a_missing_or_empty_dir(tmp_path, capsys):
    assert main(["summary", str(tmp_path / "nope")]) == 2
    assert "no summary.json" in capsys.readouterr().err
    assert main(["summary", str(tmp_path)]) == 2
    assert "no summary.json" in capsys.readouterr().err


def test_output_that_is_a_file_is_a_clear_error(tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("precious")
    assert main(["run", "--output", str(f), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not a directory" in err[0], err
    assert f.read_text() == "precious"


def test_configs_are_data_never_executed(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    marker = tmp_path / "pwned"
    evil = tmp_path / "evil.toml"
    evil.write_text(f'name = "__import__(\'os\').system(\'touch {marker}\')"\n')
    assert main(["run", str(evil), "--no-progress"]) == 2
    assert "name" in capsys.readouterr().err
    py = tmp_path / "evil.py"
    py.write_text(f"import pathlib\npathlib.Path({str(marker)!r}).touch()\n")
    assert main(["run", str(py), "--no-progress"]) == 2
    assert "not valid TOML" in capsys.readouterr().err
    assert main(["run", "--set", f"output=__import__('pathlib').Path({str(marker)!r}).touch()", "--set",
                 "caves.count=0", "--no-progress"]) == 2
    assert not marker.exists() and sorted(os.listdir(tmp_path)) == ["evil.py", "evil.toml"]
