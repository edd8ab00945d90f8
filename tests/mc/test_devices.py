"""Placement defaults: the chunk size and host threads that evaluation.chunk_size = 0 and
evaluation.host_threads = 0 resolve to, and what a run records of them."""

import os

import jax
import numpy as np

from rbmc.config import load_config
from rbmc.mc.devices import AUTO_CHUNK, AUTO_CHUNK_ACCELERATOR, Placement, host_threads
from rbmc.mc.evaluator import evaluate_cell


def test_auto_chunk_and_threads_follow_the_platform():
    p = Placement.create(shard=False, platform="cpu")
    assert p.platform == "cpu"
    assert p.chunk_poses(0) == AUTO_CHUNK["cpu"] == 8192
    assert p.chunk_poses(97) == 97  # a configured size is kept
    assert p.threads == host_threads("cpu") == len(os.sched_getaffinity(0))
    assert host_threads("gpu") == 1 and AUTO_CHUNK_ACCELERATOR == 65536
    assert Placement.create(shard=False, platform="cpu", threads=3).threads == 3
    assert "3 host threads" in Placement.create(shard=False, platform="cpu", threads=3).describe()


def test_default_chunks_and_threads_give_the_records_of_one_thread_and_one_chunk(tmp_path):
    """The defaults (auto chunk of 8192 poses: 2 chunks of 2048 4-pose trials here, 2 threads)
    against one thread and one chunk holding every trial: identical records (float64)."""
    over = ["caves.count=1", "caves.sites=10", "tasks.trials=2500", "tasks.families=['pick_and_place']",
            "robot.morphologies=['cable']", "planning.planners=['optimal']", "evaluation.progress=false"]
    auto = evaluate_cell(load_config(None, over + ["evaluation.host_threads=2"]), cache_dir=str(tmp_path))
    one = evaluate_cell(load_config(None, over + ["evaluation.chunk_size=16384", "evaluation.host_threads=1"]),
                        cache_dir=str(tmp_path))
    assert auto.dtype == one.dtype == "float64"
    n = auto.records["outcome"].size
    assert n == 2500 and np.sum(auto.records["outcome"] == 0) > 100  # real trials, many successes
    for k in one.records:  # decisions exactly; floats to 1e-12 (XLA rounds by lane position, see test_determinism)
        if one.records[k].dtype.kind == "f":
            np.testing.assert_allclose(auto.records[k], one.records[k], rtol=1e-12, atol=1e-12, err_msg=k)
        else:
            np.testing.assert_array_equal(auto.records[k], one.records[k], err_msg=k)
    assert jax.default_backend() != "cpu" or "2 host threads" in auto.device
