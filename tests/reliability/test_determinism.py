"""Determinism: the same config gives the same summary.json bytes whether the trial chunks are
sharded over 4 (host) devices or not, whatever the chunk size (40 trials in chunks of 32 or 12,
padded), and whether one host thread runs the chunks or three side by side (chunks of 4, so
that several are in flight at once); the per-trial decisions are identical and the float
columns agree to 1e-12."""

import os
import subprocess
import sys
import json
import textwrap

import numpy as np
import pytest

from rbmc.results import read_parquet

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
TINY = ["caves.count=1", "caves.sites=10", "tasks.trials=20", "tasks.count=2", "tasks.families=['single_pose']",
        "planning.planners=['optimal']", "robot.morphologies=['cable']", "evaluation.progress=false",
        "planning.time_limit=30"]

SCRIPT = textwrap.dedent("""
    import json, sys, jax
    from rbmc.config import load_config
    from rbmc.mc.run import run
    assert len(jax.devices()) == 4, jax.devices()
    base, out = json.loads(sys.argv[1]), sys.argv[2]
    for name, extra in [("unsharded", ["evaluation.shard=false", "evaluation.chunk_size=32"]),
                        ("sharded", ["evaluation.shard=true", "evaluation.chunk_size=32"]),
                        ("sharded-12", ["evaluation.shard=true", "evaluation.chunk_size=12"]),
                        ("threads-3", ["evaluation.shard=false", "evaluation.chunk_size=4",
                                       "evaluation.host_threads=3"])]:
        top = run(load_config(None, base + extra), f"{out}/{name}", log=lambda *_: None)
        assert top["complete"], top
""")


@pytest.mark.slow
def test_sharded_unsharded_and_chunk_sizes_give_identical_bytes(tmp_path):
    env = {**os.environ, "XLA_FLAGS": "--xla_force_host_platform_device_count=4", "JAX_PLATFORMS": "cpu"}
    res = subprocess.run([sys.executable, "-c", SCRIPT, json.dumps(TINY), str(tmp_path)], cwd=ROOT, env=env,
                         capture_output=True, text=True, timeout=580)
    assert res.returncode == 0, res.stderr[-3000:]
    ref = (tmp_path / "unsharded/summary.json").read_bytes()
    rec_ref = read_parquet(str(tmp_path / "unsharded/cells/cell-0000/records.parquet"))
    assert json.loads((tmp_path / "sharded/cells/cell-0000/timings.json").read_text())["device"].startswith("4 x")
    assert json.loads((tmp_path / "unsharded/cells/cell-0000/timings.json").read_text())["device"].startswith("1 x")
    assert "3 host threads" in json.loads((tmp_path / "threads-3/cells/cell-0000/timings.json").read_text())["device"]
    for name in ("sharded", "sharded-12", "threads-3"):
        assert (tmp_path / name / "summary.json").read_bytes() == ref, name
        rec = read_parquet(str(tmp_path / name / "cells/cell-0000/records.parquet"))
        assert rec.keys() == rec_ref.keys()
        for k in rec:  # decisions exactly; floats to 1e-12 (XLA rounds by batch shape at 1e-15)
            if rec[k].dtype.kind == "f":
                np.testing.assert_allclose(rec[k], rec_ref[k], rtol=1e-12, atol=1e-12, err_msg=f"{name} {k}")
            else:
                np.testing.assert_array_equal(rec[k], rec_ref[k], err_msg=f"{name} {k}")
    assert np.sum(rec_ref["outcome"] != 3) == 40  # both tasks evaluated: real numbers compared
