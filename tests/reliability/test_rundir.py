"""The run directory as a safe store (issue 16, section 4): consistent wherever a run is killed,
never writing into a foreign folder, locked against a second run, refusing another config unless
--overwrite (and then leaving nothing of it), checksummed cells that resume and every reader
verify, and a stance cache whose bad entries are detected, re-planned and reported.

Most tests swap the stance planning (``rbmc.mc.planning.plan_cave``, in this process:
``planning.workers=1``) and the JAX evaluation of the cells (``rbmc.mc.run.evaluate_planned``) for
seeded fakes: they test the run-directory machinery, which is the same whatever computes the
records; the real evaluation through the same paths is tests/reliability/test_resume.py."""

import hashlib
import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

import rbmc.mc.planning as planning
import rbmc.mc.run as mc_run
import rbmc.mc.rundir as rundir
import rbmc.results.io as rio
from rbmc.cli import main
from rbmc.config import load_config
from rbmc.mc.evaluator import CellResult
from rbmc.mc.run import config_hash, run
from rbmc.results import SEAL, read_json, seal_problem

TINY = ["caves.count=1", "caves.sites=10", "tasks.trials=20", "tasks.families=['single_pose']",
        "planning.planners=['optimal']", "robot.morphologies=['cable']", "evaluation.chunk_size=32",
        "evaluation.progress=false", "planning.time_limit=30", "planning.workers=1"]
SWEEP = ["sweep.tasks.trials=[20, 24, 28]"]
ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
CELLS = [f"cell-{c:04d}" for c in range(3)]


def _quiet(*_):
    pass


def _sets(items):
    return [x for t in items for x in ("--set", t)]


def _run_args(out, items, *extra):
    return ["run", "--output", str(out), "--no-progress", *_sets(items), *extra]


def _tree(path) -> dict:
    """Every entry under ``path`` (itself included): kind, mode, mtime (ns) and, for files, sha256."""
    out = {}
    for folder, dirs, files in os.walk(path):
        for name in [None, *files]:
            p = folder if name is None else os.path.join(folder, name)
            st = os.lstat(p)
            digest = None if name is None else hashlib.sha256(open(p, "rb").read()).hexdigest()
            out[os.path.relpath(p, path)] = (st.st_mode, st.st_mtime_ns, st.st_size, digest)
    return out


def fake_evaluate(cfg, *, cache_dir=None, progress=None, placement=None) -> CellResult:
    """Seeded records of the columns the summaries read (a stand-in for the JAX evaluation)."""
    n = cfg.tasks.trials
    rng = np.random.default_rng([cfg.seed, n])
    zeros = np.zeros(n, np.int8)
    rec = {"outcome": rng.integers(0, 3, n).astype(np.int8), "planner": zeros, "morphology": zeros,
           "family": zeros, "tension_status": zeros, "margin": rng.normal(size=n), "p_success": rng.uniform(size=n)}
    stances = [{"cave": 0, "family": "single_pose", "task": 0, "planner": "optimal", "status": "optimal",
                "details": {}}]
    return CellResult(rec, stances, {"planning": 0.0}, "float64", "fake")


@pytest.fixture
def fake(monkeypatch):
    monkeypatch.setattr(planning, "plan_cave", lambda *a, **k: ({}, {}))
    monkeypatch.setattr(mc_run, "evaluate_planned", lambda cells, **kw: [fake_evaluate(c.cfg) for c in cells])


class _Killer:
    """Stands in for ``os`` in rbmc.results.io: the ``kill_at``-th os.replace (the commit of an
    atomic write) raises KeyboardInterrupt instead, as if the process died just before it."""

    def __init__(self, kill_at):
        self.kill_at, self.n = kill_at, 0

    def replace(self, src, dst):
        self.n += 1
        if self.n - 1 == self.kill_at:
            raise KeyboardInterrupt(f"killed before write {self.kill_at}: {dst}")
        os.replace(src, dst)

    def __getattr__(self, name):
        return getattr(os, name)


def _result_bytes(out) -> dict:
    files = {"summary.json": (out / "summary.json").read_bytes()}
    for cell in CELLS:
        for name in ("summary.json", "records.parquet", "stances.json", "config.json"):
            files[f"{cell}/{name}"] = (out / "cells" / cell / name).read_bytes()
    return files


def test_a_run_killed_before_any_write_is_consistent_and_resumes_to_the_same_bytes(tmp_path, monkeypatch, fake,
                                                                                    capsys):
    cfg = load_config(None, TINY + SWEEP)
    counter = _Killer(None)
    monkeypatch.setattr(rio, "os", counter)
    ref = tmp_path / "ref"
    assert run(cfg, str(ref), log=_quiet)["complete"]
    n_writes = counter.n
    assert n_writes == 3 + 7 * 3  # marker, config, top; per cell: config, stances, records, timings, summary, seal, top
    reference = _result_bytes(ref)
    for k in range(n_writes):
        out = tmp_path / f"killed-{k:02d}"
        monkeypatch.setattr(rio, "os", _Killer(k))
        with pytest.raises(KeyboardInterrupt):
            run(cfg, str(out), log=_quiet)
        monkeypatch.setattr(rio, "os", os)
        sealed = [c for c in CELLS if seal_problem(str(out / "cells" / c)) is None]
        capsys.readouterr()
        code = main(["summary", str(out)])
        text = capsys.readouterr()
        if not (out / "summary.json").exists():
            # Only a kill before the first top-level summary leaves none: then nothing is finished.
            assert k <= 2 and not sealed and code == 2 and "no summary.json" in text.err, (k, text)
        else:
            top = read_json(str(out / "summary.json"))
            listed = [c["cell"] for c in top["cells"]]
            assert top["complete"] is False and top["n_cells"] == 3, k
            # The top summary lists only sealed cells, in order, with their own summaries; at most
            # the one cell sealed just before the kill is not listed yet.
            assert listed == sealed[: len(listed)] and len(sealed) - len(listed) in (0, 1), (k, listed, sealed)
            for c in top["cells"]:
                assert c == read_json(str(out / "cells" / c["cell"] / "summary.json")), k
            assert code == 1, (k, text)
            assert text.out.strip().splitlines()[-1] == (
                f"{len(listed)} of 3 cells finished; re-run the same command to finish"), (k, text.out)
        log = []
        assert run(cfg, str(out), log=log.append)["complete"], k
        kept = [m.split()[1] for m in log if m.endswith("finished earlier, kept")]
        assert kept == sealed, (k, log)
        assert _result_bytes(out) == reference, k
        left = [f for f in _tree(out) if os.path.basename(f).startswith(".") and os.path.basename(f) not in (
            rundir.MARKER, rundir.LOCK, ".")]
        assert not left, (k, left)


def test_temporaries_of_a_killed_run_are_removed_under_the_lock(tmp_path, fake):
    cfg = load_config(None, TINY)
    out = tmp_path / "r"
    run(cfg, str(out), log=_quiet)
    for p in (out / ".tmp-abc", out / "cells/cell-0000/.tmp-x", out / "stance-cache/.stance-1.tmp"):
        p.parent.mkdir(exist_ok=True)
        p.write_bytes(b"half a write")
    log = []
    run(cfg, str(out), log=log.append)
    assert log == ["[1/1] cell-0000 : finished earlier, kept"]
    assert not [f for f in _tree(out) if ".tmp" in f]


def _foreign(d):
    d.mkdir()
    (d / "config.json").write_text('{"mine": true}')
    (d / "summary.json").write_text("my notes, not JSON")
    (d / "cells").mkdir()
    (d / "cells" / "data.bin").write_bytes(os.urandom(4096))
    (d / "empty").mkdir()
    return d


@pytest.mark.parametrize("extra", [[], ["--overwrite"]])
def test_a_foreign_folder_is_refused_without_touching_a_byte(tmp_path, capsys, extra):
    d = _foreign(tmp_path / "mine")
    before = _tree(d)
    assert main(_run_args(d, TINY, *extra)) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not an rbmc run directory" in err[0] and str(d) in err[0], err
    assert _tree(d) == before


def test_new_and_empty_folders_are_claimed_with_a_marker(tmp_path, fake):
    for out in (tmp_path / "new" / "run", tmp_path / "empty"):
        if out.name == "empty":
            out.mkdir()
        cfg = load_config(None, TINY)
        run(cfg, str(out), log=_quiet)
        assert read_json(str(out / rundir.MARKER)) == {"format": 2, "config_hash": config_hash(cfg)}


def test_another_config_is_refused_unless_overwrite_which_leaves_nothing_of_it(tmp_path, fake, capsys):
    out = tmp_path / "run"
    assert main(_run_args(out, TINY + SWEEP)) == 0
    (out / "dashboard.rrd").write_bytes(b"the dashboard of the sweep")
    (out / "stance-cache").mkdir()
    (out / "stance-cache" / "stance-kept.json").write_text("{}")
    before = _tree(out)
    capsys.readouterr()
    assert main(_run_args(out, TINY + ["tasks.trials=28"])) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "another config" in err[0] and "--overwrite" in err[0], err
    assert _tree(out) == before

    # Execution-only keys do not make another config: the run resumes, every cell kept.
    assert main(_run_args(out, TINY + SWEEP + ["evaluation.chunk_size=12"])) == 0
    assert capsys.readouterr().err.count("finished earlier, kept") == 3
    assert (out / "dashboard.rrd").exists()  # nothing was redone, so the dashboard still shows these results

    # A redone cell (damaged records) makes the dashboard stale: it is removed.
    rec = out / "cells/cell-0001/records.parquet"
    rec.write_bytes(rec.read_bytes()[::-1])
    assert main(_run_args(out, TINY + SWEEP)) == 0
    err = capsys.readouterr().err
    assert err.count("finished earlier, kept") == 2 and "cell-0001/records.parquet: sha256" in err, err
    assert not (out / "dashboard.rrd").exists()
    (out / "dashboard.rrd").write_bytes(b"rebuilt")

    assert main(_run_args(out, TINY + ["tasks.trials=28"], "--overwrite")) == 0
    left = sorted(_tree(out))
    assert left == sorted([".", rundir.MARKER, rundir.LOCK, "config.json", "summary.json", "cells", "cells/cell-0000",
                           *[f"cells/cell-0000/{n}" for n in (*mc_run.CELL_FILES, SEAL)], "stance-cache",
                           "stance-cache/stance-kept.json"]), left
    assert read_json(str(out / "cells/cell-0000/config.json"))["tasks"]["trials"] == 28
    top = read_json(str(out / "summary.json"))
    assert top["n_cells"] == 1 and top["complete"] and top["cells"][0]["n_trials"] == 28
    # ... and now the sweep is the other config.
    assert main(_run_args(out, TINY + SWEEP)) == 2 and "another config" in capsys.readouterr().err


def test_an_overwrite_killed_while_clearing_is_finished_by_the_next_run(tmp_path, fake, monkeypatch, capsys):
    out = tmp_path / "run"
    assert main(_run_args(out, TINY + SWEEP)) == 0

    def killed(path, *a, **k):
        raise KeyboardInterrupt("killed while clearing")

    real = shutil.rmtree
    monkeypatch.setattr(rundir.shutil, "rmtree", killed)
    assert main(_run_args(out, TINY, "--overwrite")) == 130  # the CLI's "interrupted"
    monkeypatch.setattr(rundir.shutil, "rmtree", real)
    assert (out / "cells/cell-0002").exists()  # the kill left the old cells
    assert main(_run_args(out, TINY)) == 0  # same (new) config, no --overwrite needed: the clear is finished
    assert sorted(os.listdir(out / "cells")) == ["cell-0000"]
    assert read_json(str(out / rundir.MARKER)) == {"format": 2, "config_hash": config_hash(load_config(None, TINY))}


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs POSIX FIFOs")
def test_a_second_run_is_refused_while_the_first_holds_the_lock_and_a_sigkill_releases_it(tmp_path, capsys):
    fifo = str(tmp_path / "hold")
    os.mkfifo(fifo)
    out = tmp_path / "run"
    env = {**os.environ, rundir.HOLD_ENV: fifo}
    holder = subprocess.Popen([sys.executable, "-m", "rbmc.cli", *_run_args(out, TINY)], cwd=ROOT, env=env,
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    held = fifo + ".held"
    while not os.path.exists(held):  # state: the holder has claimed the directory and now blocks on the FIFO
        assert holder.poll() is None, holder.stderr.read().decode()[-2000:]
        time.sleep(0.05)
    assert read_json(held)["pid"] == holder.pid
    before = _tree(out)
    for extra in ([], _sets(["tasks.trials=24"]), ["--overwrite"]):  # same config, another, --overwrite
        assert main(_run_args(out, TINY, *extra)) == 1
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "in use by another rbmc run" in err[0] and f"pid {holder.pid} " in err[0], err
    assert _tree(out) == before

    holder.kill()  # SIGKILL: no cleanup runs; the lock file stays, the kernel drops the lock
    assert holder.wait() == -signal.SIGKILL
    holder.stderr.close()
    assert (out / rundir.LOCK).exists()
    # The next run gets the lock: another config is now refused for its config (exit 2), not the lock.
    assert main(_run_args(out, TINY + ["tasks.trials=24"])) == 2
    assert "another config" in capsys.readouterr().err
    with rundir.claim(str(out), config_hash(load_config(None, TINY))) as fresh:
        assert fresh is False  # the holder's marker: same config, resumed


def test_the_dashboard_reader_refuses_damaged_or_swapped_records(tmp_path):
    from rbmc.dash.data import load_run
    from rbmc.dash.synthetic import write_synthetic_run

    path = tmp_path / "syn"
    write_synthetic_run(str(path), n_trials=400)
    run_ = load_run(str(path))
    assert [c.n_trials for c in run_.cells] == [c["n_trials"] for c in read_json(str(path / "summary.json"))["cells"]]

    swapped = tmp_path / "swapped"
    shutil.copytree(path, swapped)
    a, b = swapped / "cells/cell-0000/records.parquet", swapped / "cells/cell-0001/records.parquet"
    ba, bb = a.read_bytes(), b.read_bytes()
    a.write_bytes(bb)
    b.write_bytes(ba)
    with pytest.raises(ValueError, match=r"cell-0000/records.parquet: sha256 .* another cell"):
        load_run(str(swapped))

    flipped = tmp_path / "flipped"
    shutil.copytree(path, flipped)
    f = flipped / "cells/cell-0001/records.parquet"
    data = bytearray(f.read_bytes())
    mid = len(data) // 2
    data[mid - 1000: mid + 1000] = bytes(x ^ 0xFF for x in data[mid - 1000: mid + 1000])
    f.write_bytes(bytes(data))
    with pytest.raises(ValueError, match=r"cell-0001/records.parquet: sha256"):
        load_run(str(flipped))

    edited = tmp_path / "edited"
    shutil.copytree(path, edited)
    s = edited / "cells/cell-0000/summary.json"
    s.write_text(s.read_text().replace('"n_trials": ', '"n_trials": 1', 1))
    with pytest.raises(ValueError, match=r"cell-0000/summary.json: sha256"):
        load_run(str(edited))


@pytest.mark.parametrize("damage, needle", [
    ("folder", "summary.json: Is a directory or not a regular file"),
    ("no-cells", "field cells is missing"),
    ("no-n_cells", "field n_cells is missing"),
    ("cell-not-object", "cells[0] is not an object"),
    ("no-groups", "field cells[0].groups is missing"),
    ("group-no-margin", "field cells[0].groups[0].margin is missing"),
    ("rate-string", "field cells[0].groups[0].success.rate is str"),
    ("ci-short", "cells[0].groups[0].success.ci95 is not two numbers"),
    ("stances-list", "field cells[0].stances is not an object"),
    ("too-many-cells", "more than n_cells"),
])
def test_summary_of_a_malformed_summary_is_one_line(tmp_path, fake, capsys, damage, needle):
    out = tmp_path / "r"
    run(load_config(None, TINY), str(out), log=_quiet)
    path = out / "summary.json"
    top = read_json(str(path))
    cell, group = top["cells"][0], top["cells"][0]["groups"][0]
    if damage == "folder":
        path.unlink()
        path.mkdir()
    else:
        if damage == "no-cells":
            del top["cells"]
        elif damage == "no-n_cells":
            del top["n_cells"]
        elif damage == "cell-not-object":
            top["cells"][0] = "cell-0000"
        elif damage == "no-groups":
            del cell["groups"]
        elif damage == "group-no-margin":
            del group["margin"]
        elif damage == "rate-string":
            group["success"]["rate"] = "0.5"
        elif damage == "ci-short":
            group["success"]["ci95"] = [0.1]
        elif damage == "stances-list":
            cell["stances"] = ["optimal:optimal"]
        elif damage == "too-many-cells":
            top["cells"] = [cell, cell]
        path.write_text(json.dumps(top))
    capsys.readouterr()
    assert main(["summary", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0] and str(path) in err[0], err


# ---------------------------------------------------------------------------------------------
# Stance cache: checksummed entries, validated as inputs


@pytest.fixture(scope="module")
def planned(tmp_path_factory):
    """The problem of TINY's one stance, its plan, and the cache entry (name, bytes) it wrote."""
    from rbmc.scenario import build_caves, build_robot, build_tasks
    from rbmc.plan.stance import plan_stance

    cfg = load_config(None, TINY)
    robot = build_robot(cfg, "cable")
    cave = build_caves(cfg)[0]
    task = build_tasks(cfg, robot, "single_pose", 0)[0]
    cache = tmp_path_factory.mktemp("cache")
    clean = plan_stance(robot, cave, task, "optimal", time_limit=30, cache_dir=cache)
    (path,) = list(cache.iterdir())
    return (robot, cave, task), clean, path.name, path.read_bytes()


def _resum(entry):
    from rbmc.plan.stance.cache import _checksum

    entry["sha256"] = _checksum(entry["plan"])
    return entry


def _edit(field, value):
    def f(raw):
        e = json.loads(raw)
        e["plan"][field] = value(e["plan"]) if callable(value) else value
        return json.dumps(_resum(e)).encode()
    return f


BAD_ENTRIES = {
    "random-bytes": (lambda raw: os.urandom(len(raw)), "not JSON"),
    "empty-object": (lambda raw: b"{}", "not a stance-cache entry"),
    "truncated": (lambda raw: raw[: len(raw) // 2], "not JSON"),
    "checksum-mismatch": (lambda raw: raw.replace(b'"metric": ', b'"metric": 1', 1), "checksum mismatch"),
    "other-key": (lambda raw: json.dumps({**json.loads(raw), "key": "0" * 64}).encode(), "another key"),
    "all-booms-on-one-site": (_edit("assignment", lambda p: [p["assignment"][0]] * len(p["assignment"])),
                              "distinct sites"),
    "site-out-of-range": (_edit("assignment", lambda p: [10] + p["assignment"][1:]), "site indices must be in [0, 9]"),
    "one-boom-short": (_edit("assignment", lambda p: p["assignment"][:-1]), "one per boom"),
    "unknown-status": (_edit("status", "splendid"), "status 'splendid'"),
    "error-status": (_edit("status", "error"), "status 'error'"),
    "nan-metric": (_edit("metric", float("nan")), "metric nan"),
    "tension-bound-above-t_max": (_edit("upper", lambda p: [1e294] * len(p["upper"])), "tension bounds"),
    "other-method": (_edit("method", "naive"), "made by naive"),
    "missing-field": (lambda raw: json.dumps(_resum({**json.loads(raw), "plan": {
        k: v for k, v in json.loads(raw)["plan"].items() if k != "upper"}})).encode(), "KeyError"),
}


@pytest.mark.parametrize("damage", list(BAD_ENTRIES))
def test_a_bad_stance_cache_entry_is_detected_replanned_overwritten_and_reported(tmp_path, planned, damage, caplog):
    from rbmc.plan.stance import cache as stance_cache
    from rbmc.plan.stance import plan_stance

    (robot, cave, task), clean, name, good = planned
    assert clean.status == "optimal" and not clean.cached and "cache_rejected" not in clean.details
    how, needle = BAD_ENTRIES[damage]
    path = tmp_path / "cache" / name
    path.parent.mkdir()
    path.write_bytes(how(good))
    with caplog.at_level("WARNING", logger="rbmc.stance"):
        again = plan_stance(robot, cave, task, "optimal", time_limit=30, cache_dir=path.parent)
    assert not again.cached and needle in again.details["cache_rejected"], again.details.get("cache_rejected")
    assert str(path) in again.details["cache_rejected"]
    assert any(needle in r.getMessage() and "re-planned and overwritten" in r.getMessage() for r in caplog.records)
    assert again.assignment.tolist() == clean.assignment.tolist() and again.metric == clean.metric
    assert again.status == clean.status
    # Overwritten with a valid entry of the same plan (solve time and solver details aside) ...
    entry, ref = json.loads(path.read_bytes()), json.loads(good)
    assert entry["key"] == ref["key"] and stance_cache.load(path.parent, ref["key"]) == entry["plan"]
    assert {k: v for k, v in entry["plan"].items() if k not in ("solve_time_s", "details")} == {
        k: v for k, v in ref["plan"].items() if k not in ("solve_time_s", "details")}
    # ... so the next call is a hit, with no report.
    hit = plan_stance(robot, cave, task, "optimal", time_limit=30, cache_dir=path.parent)
    assert hit.cached and hit.assignment.tolist() == clean.assignment.tolist() and "cache_rejected" not in hit.details


def test_a_valid_stance_cache_entry_is_a_hit(tmp_path, planned):
    from rbmc.plan.stance import plan_stance

    (robot, cave, task), clean, name, good = planned
    (tmp_path / name).write_bytes(good)
    hit = plan_stance(robot, cave, task, "optimal", time_limit=30, cache_dir=tmp_path)
    assert hit.cached and hit.assignment.tolist() == clean.assignment.tolist() and hit.metric == clean.metric
    assert math.isfinite(hit.metric) and (tmp_path / name).read_bytes() == good
