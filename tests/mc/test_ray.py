"""The Ray executor against the local one, on a real single-node Ray cluster (2 CPUs, loopback).

A tiny sweep (2 cells x 1 cave x 10 sites x 50 trials, both planners) is run by the local executor
and by Ray; the run directories must agree: summary.json bytes (top level and per cell), config
bytes, every records.parquet column exactly (integers, outcomes and floats bit for bit, NaN where
NaN), the stances, the stance-cache keys (so the Ray stance-planning tasks planned exactly what
the cells needed) and the layout. A barrier actor holds the two stance-planning tasks until both
run, and then the two cell tasks likewise, so two worker processes plan into one shared stance
cache at once and two evaluate cells at once. Worker crashes (os._exit in the first attempt of
each cell task) must be retried by Ray with no trace in the results, a re-run must keep finished
cells, and a worker that imports other rbmc source than the driver must refuse its tasks.
"""

import os

# Ray swaps a loopback address for the host's network address unless "clusters" are disabled;
# with this the test cluster lives on 127.0.0.1 only. Read when ray is imported: set it first.
os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")

import asyncio  # noqa: E402
import shutil  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402

import jax  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

jax.config.update("jax_enable_x64", True)

ray = pytest.importorskip("ray", reason="ray is not installed (pip install 'rbmc[ray]')")

import rbmc  # noqa: E402
from rbmc.config import load_config  # noqa: E402
from rbmc.mc.ray_executor import TOKEN_FILE, _source_digest, code_identity, run_ray  # noqa: E402
from rbmc.mc.run import run as run_local  # noqa: E402
from rbmc.results import read_json, read_parquet  # noqa: E402

OVERRIDES = ["name=raytest", "caves.count=1", "caves.sites=10", "tasks.families=['single_pose']", "tasks.trials=50",
             "robot.morphologies=['cable']", "planning.planners=['naive','optimal']", "evaluation.chunk_size=1024",
             "evaluation.progress=false", "sweep.seed=[3,4]",  # seeds: same shapes, so compiled programs are shared
             # these 10-site caves have no feasible stance under the default limit-surface quality; with
             # unit quality every stance is planned, so real numbers are compared (asserted below)
             "planning.quality=unit",
             # Ray evaluates each cell alone: so does the local reference here, for bit-identical records
             # (batched cells agree with cell-by-cell ones to rounding in float columns, byte for byte in
             # summaries: tests/mc/test_batching.py)
             "evaluation.batch_cells=false"]
CELLS = ["cell-0000", "cell-0001"]
# ray.init spawns its processes with fork+exec from this JAX-threaded process: harmless here.
pytestmark = [pytest.mark.slow, pytest.mark.filterwarnings("ignore:os.fork\\(\\) was called:RuntimeWarning")]


@pytest.fixture(scope="module")
def cfg():
    return load_config(None, OVERRIDES)


@pytest.fixture(scope="module")
def local_run(cfg, tmp_path_factory):
    out = str(tmp_path_factory.mktemp("local") / "run")
    top = run_local(cfg, out, progress=False, log=lambda m: None)
    assert top["complete"]
    return out


@pytest.fixture(scope="module")
def cluster():
    if ray.is_initialized():
        pytest.skip("ray is already initialised in this process")
    temp = tempfile.mkdtemp(prefix="rbr", dir="/tmp")  # short: Ray's socket paths must fit 107 chars
    ray.init(address="local", num_cpus=2, num_gpus=0, include_dashboard=False, log_to_driver=False,
             _temp_dir=temp)
    try:
        yield
    finally:
        ray.shutdown()
        shutil.rmtree(temp, ignore_errors=True)


# The workers cannot import this test module: ship the Barrier class and its helper by value.
ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])


@ray.remote(num_cpus=0)
class Barrier:
    """Holds each stage's tasks until ``quota[stage]`` of them have arrived; records who came and,
    with ``watch``, the (inode, mtime) of every file in that folder as the first cell task arrives."""

    def __init__(self, quota, watch=None):
        self.quota, self.seen, self.full = quota, {k: [] for k in quota}, {k: asyncio.Event() for k in quota}
        self.watch, self.snapshot = watch, None

    async def arrive(self, stage, worker):
        if stage == "cell" and self.watch and self.snapshot is None:
            self.snapshot = _stat_files(self.watch)
        self.seen[stage].append(worker)
        if len(self.seen[stage]) >= self.quota[stage]:
            self.full[stage].set()
        await self.full[stage].wait()

    def arrivals(self):
        return self.seen

    def files_when_cells_began(self):
        return self.snapshot


def _stat_files(folder):
    """name -> (inode, mtime_ns): a re-written file (atomic replace) gets a new inode."""
    return {n: (os.stat(os.path.join(folder, n)).st_ino, os.stat(os.path.join(folder, n)).st_mtime_ns)
            for n in sorted(os.listdir(folder))}


def _read(path):
    with open(path, "rb") as f:
        return f.read()


def _layout(out):
    return sorted(os.path.relpath(os.path.join(d, f), out) for d, _, fs in os.walk(out) for f in fs)


def _assert_same_results(a, b):
    assert _layout(a) == _layout(b)
    assert _read(os.path.join(a, "summary.json")) == _read(os.path.join(b, "summary.json"))
    assert _read(os.path.join(a, "config.json")) == _read(os.path.join(b, "config.json"))
    for cell in CELLS:
        ca, cb = os.path.join(a, "cells", cell), os.path.join(b, "cells", cell)
        assert _read(os.path.join(ca, "summary.json")) == _read(os.path.join(cb, "summary.json"))
        assert _read(os.path.join(ca, "config.json")) == _read(os.path.join(cb, "config.json"))
        _assert_same_records(os.path.join(ca, "records.parquet"), os.path.join(cb, "records.parquet"), cell)
        # the stances themselves (their solve times vary run to run, as between local runs)
        sa, sb = read_json(os.path.join(ca, "stances.json")), read_json(os.path.join(cb, "stances.json"))
        strip = lambda ss: [{k: v for k, v in s.items() if k not in ("solve_time_s", "details")} for s in ss]  # noqa: E731
        assert strip(sa) == strip(sb)


def _assert_same_records(pa, pb, cell):
    """Every column: same dtype and shape, the same values bit for bit (NaN where NaN)."""
    ra, rb = read_parquet(pa), read_parquet(pb)
    assert sorted(ra) == sorted(rb), cell
    for k in ra:
        a, b = np.asarray(ra[k]), np.asarray(rb[k])
        assert a.dtype == b.dtype and a.shape == b.shape, (cell, k)
        # bytes, not ==: -0.0 vs 0.0 and NaN payloads count, and NaN equals NaN
        differ = (a != b) & ~(np.isnan(a) & np.isnan(b)) if a.dtype.kind == "f" else a != b
        assert a.tobytes() == b.tobytes(), f"{cell}: column {k} differs in {int(np.sum(differ))} values"
    assert np.sum(ra["outcome"] != 3) > 0  # some trials were evaluated: real numbers compared


def test_local_path_does_not_import_ray():
    code = ("import sys, rbmc, rbmc.cli, rbmc.mc.run, rbmc.commands.run, rbmc.mc.evaluator; "
            "sys.exit(1 if 'ray' in sys.modules else 0)")
    assert subprocess.run([sys.executable, "-c", code], timeout=120).returncode == 0


def test_bad_arguments_name_the_field(cfg, tmp_path):
    with pytest.raises(ValueError, match="max_retries"):
        run_ray(cfg, str(tmp_path), max_retries=-1)
    with pytest.raises(ValueError, match="gpus_per_cell"):
        run_ray(cfg, str(tmp_path), gpus_per_cell=-1.0)


def test_ray_matches_local_despite_killed_workers_unshared(cfg, local_run, cluster, tmp_path):
    """Every cell task's first attempt kills its worker; Ray retries it. The tasks also work as on
    a node without the shared run directory (files shipped back and written by the driver)."""
    out, faults = str(tmp_path / "run"), str(tmp_path / "faults")
    os.makedirs(faults)
    top = run_ray(cfg, out, log=lambda m: None, _fault_dir=faults, _unshared=True)
    assert sorted(os.listdir(faults)) == [f"{c}.crashed" for c in CELLS]  # each first attempt died
    assert top["complete"] and top["n_cells"] == 2
    assert [c["n_trials"] for c in top["cells"]] == [100, 100]  # 2 planners x 50 trials
    assert not os.path.exists(os.path.join(out, TOKEN_FILE))
    _assert_same_results(local_run, out)


def test_two_workers_share_one_stance_cache_and_match_local(cfg, local_run, cluster, tmp_path):
    """Two worker processes plan the two caves into one stance cache at the same time, then two
    evaluate the two cells at the same time; every file that holds results equals the local run's."""
    out = str(tmp_path / "run")
    barrier = Barrier.remote({"plan": 2, "cell": 2})
    msgs = []
    top = run_ray(cfg, out, log=msgs.append, _barrier=barrier)
    assert top["complete"]
    seen = ray.get(barrier.arrivals.remote())
    for stage in ("plan", "cell"):
        assert len({w["pid"] for w in seen[stage]}) == 2, seen  # two processes at once, each stage
        # the workers ran this worktree's rbmc (PYTHONPATH from the driver), not another install
        assert {w["rbmc"] for w in seen[stage]} == {os.path.dirname(rbmc.__file__)}, seen
    assert sum("stances planned by pid" in m for m in msgs) == 2
    _assert_same_results(local_run, out)
    assert sorted(os.listdir(os.path.join(out, "stance-cache"))) == sorted(
        os.listdir(os.path.join(local_run, "stance-cache")))


def test_source_digest_sees_a_one_line_edit(tmp_path):
    """The identity's source hash: equal for a copy of rbmc, different after appending a comment."""
    copy = tmp_path / "rbmc"
    shutil.copytree(os.path.dirname(rbmc.__file__), copy, ignore=shutil.ignore_patterns("__pycache__"))
    assert _source_digest(str(copy)) == code_identity()["rbmc_source_sha256"]
    with open(copy / "mc" / "kernels.py", "a") as f:
        f.write("\n# edited after the driver imported rbmc\n")
    assert _source_digest(str(copy)) != code_identity()["rbmc_source_sha256"]


def test_worker_with_other_code_refuses_its_tasks(cfg, cluster, tmp_path):
    """Driver and workers differ in rbmc source and a library version: every task refuses before
    computing anything; both cells are recorded as errors naming each difference; no records."""
    other = {**code_identity(), "rbmc_source_sha256": "0" * 64,
             "libraries": {**code_identity()["libraries"], "jaxlib": "0.0.1"}}
    out, msgs = str(tmp_path / "run"), []
    top = run_ray(cfg, out, log=msgs.append, _driver_identity=other)
    assert not top["complete"] and [c["status"] for c in top["cells"]] == ["error", "error"]
    mine = code_identity()
    for c in top["cells"]:
        err = c["error"]
        assert "runs other code than the driver" in err and "\n" not in err, err
        assert f"rbmc_source_sha256 {mine['rbmc_source_sha256'][:16]} (driver {'0' * 16})" in err, err
        assert f"jaxlib {mine['libraries']['jaxlib']} (driver 0.0.1)" in err, err
        assert "numpy" not in err  # only what differs is named
        assert not os.path.exists(os.path.join(out, "cells", c["cell"], "records.parquet"))
    assert sum("stance planning task failed" in m for m in msgs) == 2
    cache = os.path.join(out, "stance-cache")
    assert not os.path.isdir(cache) or not os.listdir(cache)  # nothing was planned


def test_ray_resumes_and_matches_local(cfg, local_run, cluster, tmp_path):
    """A run directory whose second cell never finished (a killed driver or worker): Ray keeps the
    first cell untouched, redoes the second one in place, and a further run redoes nothing."""
    out = str(tmp_path / "run")
    shutil.copytree(local_run, out)
    os.unlink(os.path.join(out, "cells", CELLS[1], "summary.json"))
    shutil.rmtree(os.path.join(out, "stance-cache"))  # the ray planning tasks must plan cell 1 again
    kept = os.path.join(out, "cells", CELLS[0], "timings.json")
    before = os.stat(kept).st_mtime_ns
    msgs = []
    barrier = Barrier.remote({"plan": 1, "cell": 1}, watch=os.path.join(out, "stance-cache"))
    top = run_ray(cfg, out, log=msgs.append, _barrier=barrier)
    assert top["complete"]
    assert any(CELLS[0] in m and "finished earlier, kept" in m for m in msgs)
    assert any(CELLS[1] in m and ": done" in m for m in msgs)
    assert os.stat(kept).st_mtime_ns == before
    # the planning task wrote cell 1's two plans before the cell task began, and the cell found
    # them there: no cache file was written again (same inodes), nothing else was added
    before_cells = ray.get(barrier.files_when_cells_began.remote())
    assert len(before_cells) == 2 and before_cells == _stat_files(os.path.join(out, "stance-cache"))
    for cell in CELLS:  # compare with the full local run (stance-cache aside: cell 0's was removed)
        for f in ("summary.json", "config.json"):
            assert _read(os.path.join(out, "cells", cell, f)) == _read(os.path.join(local_run, "cells", cell, f))
    assert _read(os.path.join(out, "summary.json")) == _read(os.path.join(local_run, "summary.json"))
    ra = read_parquet(os.path.join(out, "cells", CELLS[1], "records.parquet"))
    rb = read_parquet(os.path.join(local_run, "cells", CELLS[1], "records.parquet"))
    for k in rb:
        np.testing.assert_array_equal(ra[k], rb[k], err_msg=k)

    msgs.clear()
    stamp = {c: os.stat(os.path.join(out, "cells", c, "timings.json")).st_mtime_ns for c in CELLS}
    top2 = run_ray(cfg, out, log=msgs.append)
    assert top2 == top and all("finished earlier, kept" in m for m in msgs) and len(msgs) == 2
    assert stamp == {c: os.stat(os.path.join(out, "cells", c, "timings.json")).st_mtime_ns for c in CELLS}
