"""Stage programs (issue 18): compiled once per signature for the life of the process, whatever
the continuous parameters of the cells, and found in the persistent compilation cache by a second
process, which then compiles nothing (0 cache misses)."""

import collections
import json
import os
import subprocess
import sys
import textwrap

import pytest

from rbmc.config import expand_sweep, load_config
from rbmc.mc.evaluator import evaluate_planned
from rbmc.mc.planning import plan_cell
from rbmc.mc.programs import ProgramCache

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
TINY = ["caves.count=1", "caves.sites=10", "tasks.trials=20", "tasks.families=['single_pose']",
        "evaluation.chunk_size=32", "evaluation.progress=false", "planning.time_limit=30", "planning.workers=1",
        "planning.quality=unit", "evaluation.dtype=float64"]
#: sampling (one program for both morphologies: same signature), geometry and tensions per morphology
STAGES = {"sampling": 1, "geometry": 2, "tensions": 2}


def _cells(sweep: str, cache_dir) -> list:
    cfg = load_config(None, TINY + [sweep])
    return [plan_cell(c, str(cache_dir)) for _, c in expand_sweep(cfg)]


def _stage(event: dict) -> str:
    return event["program"].split("[")[0]


def test_a_sweep_over_continuous_parameters_compiles_each_stage_once(tmp_path):
    programs = ProgramCache()
    sweeps = ["sweep.robot.t_max=[25.0, 30.0, 45.0]", "sweep.tasks.wrench_std=[[0.5, 0.5, 0.5, 0.1, 0.1, 0.1], "
              "[2.0, 2.0, 2.0, 0.3, 0.3, 0.3]]", "sweep.robot.shoulder_moment=[0.5, 3.0]"]
    first = _cells(sweeps[0], tmp_path)
    obtained = collections.Counter()  # programs compiled or loaded, by stage
    for k, cell in enumerate(first):  # cell by cell: each later cell reuses every program
        (result,) = evaluate_planned([cell], programs=programs)
        events = result.programs
        assert {_stage(e) for e in events} == set(STAGES), events
        if k > 0:
            assert {e["source"] for e in events} == {"reused"}, (k, events)
        obtained.update(_stage(e) for e in events if e["source"] != "reused")
    assert dict(obtained) == STAGES
    assert len(programs) == sum(STAGES.values())
    # other parameters, evaluated alone and all together (padded to the same shapes): nothing new
    for sweep in sweeps[1:]:
        cells = _cells(sweep, tmp_path)
        results = [evaluate_planned([c], programs=programs)[0] for c in cells]
        results += evaluate_planned(cells, programs=programs)
        assert results[-1].batch_cells == len(cells)
        for r in results:
            assert r.programs and {e["source"] for e in r.programs} == {"reused"}, r.programs
    assert len(programs) == sum(STAGES.values())


SCRIPT = textwrap.dedent("""
    import json, sys
    from rbmc.config import load_config
    from rbmc.mc.run import run
    from rbmc.mc.programs import enable_compilation_cache, persistent_cache_counts
    enable_compilation_cache()  # an entry point's choice, as the CLI makes it
    top = run(load_config(None, json.loads(sys.argv[1])), sys.argv[2], log=lambda *_: None)
    assert top["complete"], top
    print("COUNTS", json.dumps(persistent_cache_counts()))
""")


@pytest.mark.slow
def test_a_second_process_loads_every_program_from_the_persistent_cache(tmp_path):
    env = {**os.environ, "RBMC_JAX_CACHE": str(tmp_path / "jax-cache"), "JAX_PLATFORMS": "cpu"}
    base = TINY + ["robot.morphologies=['cable']", "planning.planners=['optimal']"]
    counts, programs = [], []
    for k in range(2):
        out = tmp_path / f"run-{k}"
        res = subprocess.run([sys.executable, "-c", SCRIPT, json.dumps(base), str(out)], cwd=ROOT, env=env,
                             capture_output=True, text=True, timeout=580)
        assert res.returncode == 0, res.stderr[-3000:]
        (line,) = [x for x in res.stdout.splitlines() if x.startswith("COUNTS ")]
        counts.append(json.loads(line[len("COUNTS "):]))
        programs.append(json.loads((out / "cells/cell-0000/timings.json").read_text())["programs"])
    assert counts[0]["misses"] > 0 and {e["source"] for e in programs[0]} == {"compiled"}, (counts, programs)
    assert counts[1]["misses"] == 0 and counts[1]["hits"] == counts[1]["requests"] > 0, counts
    assert {_stage(e) for e in programs[1]} == {"sampling", "geometry", "tensions"}
    assert {e["source"] for e in programs[1]} <= {"loaded", "reused"}, programs[1]
    assert os.listdir(tmp_path / "jax-cache")


def test_program_cache_keeps_the_most_recently_used_programs():
    """A bounded cache: the least recently used program is dropped, a reused one is kept, and a
    dropped signature is compiled again (a new executable), not served stale."""
    import jax.numpy as jnp

    from rbmc.mc.programs import ProgramCache

    cache = ProgramCache(max_programs=2)
    double = lambda k, x: x * k  # noqa: E731
    args = lambda n: (jnp.zeros(n),)  # noqa: E731
    p1, e1 = cache.get("double", double, (2.0,), args(1))
    cache.get("double", double, (2.0,), args(2))
    assert cache.get("double", double, (2.0,), args(1))[1].source == "reused"  # 1 is now the most recent
    cache.get("double", double, (2.0,), args(3))  # drops 2, the least recently used
    assert len(cache) == 2
    assert cache.has("double", double, (2.0,), args(1)) and cache.has("double", double, (2.0,), args(3))
    assert not cache.has("double", double, (2.0,), args(2))
    p2, e2 = cache.get("double", double, (2.0,), args(2))
    assert e2.source != "reused" and float(p2(jnp.ones(2))[1]) == 2.0


def test_the_tension_stage_compacts_by_the_pass_size_and_gives_the_same_records(tmp_path, monkeypatch):
    """Batch.compaction: never on a CPU, on an accelerator from COMPACT_MIN_SOLVES plans per pass;
    the decision is part of the tension program's signature, and a compacted tension stage gives
    the uncompacted one's records (forced here on the CPU)."""
    from types import SimpleNamespace

    import numpy as np

    from rbmc.mc import batch as batch_module

    gpu = SimpleNamespace(placement=SimpleNamespace(platform="gpu"))
    cpu = SimpleNamespace(placement=SimpleNamespace(platform="cpu"))
    n = batch_module.COMPACT_MIN_SOLVES
    assert batch_module.Batch.compaction(gpu, n // 4, 4) and not batch_module.Batch.compaction(gpu, n // 4 - 1, 4)
    assert not batch_module.Batch.compaction(cpu, 10 * n, 4)

    (cell,) = _cells("sweep.robot.t_max=[30.0]", tmp_path)
    plain = ProgramCache()
    (ref,) = evaluate_planned([cell], programs=plain)
    monkeypatch.setattr(batch_module.Batch, "compaction", lambda self, trials, n_steps: True)
    compacted = ProgramCache()
    (out,) = evaluate_planned([cell], programs=compacted)
    assert len(compacted) == len(plain) == sum(STAGES.values())
    statics = lambda cache: {k[2] for k in cache._programs if k[0] == "tensions"}  # noqa: E731
    assert statics(plain) == {("cable", False), ("boom", False)}
    assert statics(compacted) == {("cable", True), ("boom", True)}
    a, b = ref.records, out.records
    np.testing.assert_array_equal(a["outcome"], b["outcome"])
    np.testing.assert_array_equal(a["tension_status"], b["tension_status"])
    np.testing.assert_allclose(a["log_p"], b["log_p"], rtol=0, atol=1e-8)
