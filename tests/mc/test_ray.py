"""The Ray executor against the local one, on a real single-node Ray cluster (2 CPUs, loopback).

A tiny sweep (2 cells x 1 cave x 10 sites x 50 trials, both planners) is run by the local executor
and by Ray; the run directories must agree: summary.json bytes (top level and per cell), config
bytes, records, the stance-cache keys (so the Ray stance-planning tasks planned exactly what the
cells needed) and the layout. Worker crashes (os._exit in the first attempt of each cell task)
must be retried by Ray with no trace in the results, and a re-run must keep finished cells.
"""

import os

# Ray swaps a loopback address for the host's network address unless "clusters" are disabled;
# with this the test cluster lives on 127.0.0.1 only. Read when ray is imported: set it first.
os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")

import shutil  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402

import jax  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

jax.config.update("jax_enable_x64", True)

ray = pytest.importorskip("ray", reason="ray is not installed (pip install 'rbmc[ray]')")

from rbmc.config import load_config  # noqa: E402
from rbmc.mc.ray_executor import TOKEN_FILE, run_ray  # noqa: E402
from rbmc.mc.run import run as run_local  # noqa: E402
from rbmc.results import read_json, read_parquet  # noqa: E402

OVERRIDES = ["name=raytest", "caves.count=1", "caves.sites=10", "tasks.families=['single_pose']", "tasks.trials=50",
             "robot.morphologies=['cable']", "planning.planners=['naive','optimal']", "evaluation.chunk_size=1024",
             "evaluation.progress=false", "sweep.seed=[3,4]"]  # seeds: same shapes, so compiled programs are shared
CELLS = ["cell-0000", "cell-0001"]
# ray.init spawns its processes with fork+exec from this JAX-threaded process: harmless here.
pytestmark = pytest.mark.filterwarnings("ignore:os.fork\\(\\) was called:RuntimeWarning")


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
        ra, rb = read_parquet(os.path.join(ca, "records.parquet")), read_parquet(os.path.join(cb, "records.parquet"))
        assert sorted(ra) == sorted(rb)
        for k in ra:
            np.testing.assert_array_equal(ra[k], rb[k], err_msg=f"{cell}: column {k}")
        # the stances themselves (their solve times vary run to run, as between local runs)
        sa, sb = read_json(os.path.join(ca, "stances.json")), read_json(os.path.join(cb, "stances.json"))
        strip = lambda ss: [{k: v for k, v in s.items() if k not in ("solve_time_s", "details")} for s in ss]  # noqa: E731
        assert strip(sa) == strip(sb)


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
    top = run_ray(cfg, out, log=msgs.append)
    assert top["complete"]
    assert any(CELLS[0] in m and "finished earlier, kept" in m for m in msgs)
    assert any(CELLS[1] in m and ": done" in m for m in msgs)
    assert os.stat(kept).st_mtime_ns == before
    redone = read_json(os.path.join(out, "cells", CELLS[1], "timings.json"))
    assert redone["timings_s"]["planning"] < 1.0  # the cell found its stances in the cache
    assert len(os.listdir(os.path.join(out, "stance-cache"))) == 2  # cell 1's two plans, nothing else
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
