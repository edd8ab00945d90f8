"""Batched cells (issue 18): a sweep evaluated with ``evaluation.batch_cells = true`` (the trials of
all its cells in shared chunks, every stance carrying its cell's parameters as data) writes the
same cells/*/summary.json and summary.json bytes as the cell-by-cell path, for sweeps over every
continuous parameter the old evaluator baked into its programs, and over trial and stance counts
(cells of different sizes in one batch: padding). The records agree: decisions exactly, floats to
rounding.

Rounding: XLA's CPU code computes the last lanes of a chunk (the vector loop's remainder, 4 of 32
with AVX-512, 8 with AVX2) with other instructions than the rest (fused multiply-adds), so a trial
rounds differently depending on its lane, which batching changes: measured 1e-14 in float64, which
the tension interior point can amplify up to its stopping tolerance (gap 1e-10, residual 2e-9:
tension 1.7e-10 N seen), and 1e-2 N with flipped tension statuses in float32. Hence the float64
tolerances below, and the float32 case runs in a subprocess limited to SSE4.2
(--xla_cpu_max_isa=SSE4_2: no FMA, every lane the same code), where batching must not change a bit.
"""

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from rbmc.config import load_config
from rbmc.mc import run as run_module
from rbmc.vocab import StaticOutcome
from rbmc.mc.planning import StancePlanner
from rbmc.results import read_parquet

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
TINY = ["caves.count=1", "caves.sites=10", "tasks.trials=20", "tasks.families=['single_pose']",
        "evaluation.chunk_size=32", "evaluation.progress=false", "planning.time_limit=30", "planning.workers=1",
        "planning.quality=unit"]

#: One sweep per parameter that used to be a compile-time constant (each value must change results).
SWEEPS = {
    # t_max caps the plans' tensions (upper = t_max q) and is the constant strength model's mean
    "t_max": ["sweep.robot.t_max=[25.0, 30.0, 45.0]", "sweep.evaluation.strength=['constant', 'limit-surface']"],
    "shoulder_moment": ["sweep.robot.shoulder_moment=[0.2, 1.0, 5.0]"],
    "cone_half_angle": ["evaluation.cone_check=true", "tasks.orientation_std_deg=10.0", "tasks.position_std=0.3",
                        "sweep.robot.cone_half_angle_deg=[70.0, 80.0, 90.0]"],
    "wrench_std": ["sweep.tasks.wrench_std=[[0.5, 0.5, 0.5, 0.1, 0.1, 0.1], [3.0, 3.0, 3.0, 0.5, 0.5, 0.5]]"],
    "strength": ["sweep.evaluation.strength=['constant', 'limit-surface']"],
    "cone_check": ["robot.cone_half_angle_deg=70.0", "tasks.orientation_std_deg=10.0", "tasks.position_std=0.3",
                   "sweep.evaluation.cone_check=[true, false]"],
    # cells of 20 and 37 trials, 1 and 2 caves (1 or 2 stances; 6 in the batch, padded to 8 rows)
    "trials_and_caves": ["planning.planners=['optimal']", "sweep.tasks.trials=[20, 37]", "sweep.caves.count=[1, 2]"],
}

#: |batched - cell by cell| allowed in float64 (see the module docstring): 1e-12 (relative and
#: absolute) but for the planned tensions and what derives from them, to the interior point's tolerance.
ATOL = {"tension": 1e-9, "strength_slack": 1e-9}


class AllAtOnce(StancePlanner):
    """Hands every cell out in the first ``ready()``, so that all cells form one batch (with
    planning.workers = 1 the planner hands them out one by one, and nothing would be batched)."""

    def ready(self):
        cells = []
        while more := super().ready():
            cells += more
        return cells


def _quiet(*_):
    pass


def _run_both(tmp_path, monkeypatch, extra):
    monkeypatch.setattr(run_module, "StancePlanner", AllAtOnce)
    out = {}
    for batch in ("true", "false"):
        out[batch] = tmp_path / f"batch-{batch}"
        top = run_module.run(load_config(None, TINY + extra + [f"evaluation.batch_cells={batch}"]), str(out[batch]),
                             log=_quiet)
        assert top["complete"], top
    return out["true"], out["false"]


def assert_records_match(a: dict, b: dict, where: str, atol=None) -> None:
    atol = ATOL if atol is None else atol
    assert a.keys() == b.keys(), where
    for k in a:
        if a[k].dtype.kind == "f":
            np.testing.assert_allclose(a[k], b[k], rtol=1e-12, atol=atol.get(k, 1e-12), err_msg=f"{where} {k}")
        else:
            np.testing.assert_array_equal(a[k], b[k], err_msg=f"{where} {k}")


@pytest.mark.parametrize("axis", list(SWEEPS))
def test_a_batched_sweep_writes_the_cell_by_cell_bytes(tmp_path, monkeypatch, axis):
    batched, alone = _run_both(tmp_path, monkeypatch, SWEEPS[axis])
    cells = sorted(os.listdir(batched / "cells"))
    assert cells == sorted(os.listdir(alone / "cells")) and len(cells) >= 2
    for c in cells:  # really batched, and really not
        assert json.loads((batched / "cells" / c / "timings.json").read_text())["batch"]["cells"] == cells
        assert json.loads((alone / "cells" / c / "timings.json").read_text())["batch"]["cells"] == [c]
    records = {}
    for c in cells:
        assert (batched / "cells" / c / "summary.json").read_bytes() == (alone / "cells" / c / "summary.json").read_bytes(), c
        a = read_parquet(str(batched / "cells" / c / "records.parquet"))
        b = read_parquet(str(alone / "cells" / c / "records.parquet"))
        assert_records_match(a, b, f"{axis} {c}")
        assert np.any(a["outcome"] != StaticOutcome.NOT_EVALUATED), c  # real trials compared
        records[c] = a
    assert (batched / "summary.json").read_bytes() == (alone / "summary.json").read_bytes()
    # the swept parameter is live: every cell's results differ from every other cell's
    summaries = [json.loads((batched / "cells" / c / "summary.json").read_text())["groups"] for c in cells]
    assert len({json.dumps(s, sort_keys=True) for s in summaries}) == len(cells), axis


SCRIPT_F32 = textwrap.dedent("""
    import json, sys
    from rbmc.config import load_config
    from rbmc.mc import run as run_module
    sys.path.insert(0, sys.argv[3])
    from test_batching import AllAtOnce
    run_module.StancePlanner = AllAtOnce
    base, out = json.loads(sys.argv[1]), sys.argv[2]
    for batch in ("true", "false"):
        top = run_module.run(load_config(None, base + [f"evaluation.batch_cells={batch}"]), f"{out}/batch-{batch}",
                             log=lambda *_: None)
        assert top["complete"], top
""")


@pytest.mark.slow
def test_a_batched_float32_sweep_with_refinement_writes_the_cell_by_cell_bytes(tmp_path):
    # float32 trials, re-checked in float64 within the cell's refine band (0: none): the band
    # is per cell data, and so is which trials are refined. Every lane computed alike (SSE4.2).
    extra = ["evaluation.dtype=float32", "sweep.evaluation.refine_band=[0.0, 0.3, 5.0]"]
    env = {**os.environ, "XLA_FLAGS": (os.environ.get("XLA_FLAGS", "") + " --xla_cpu_max_isa=SSE4_2").strip(),
           "JAX_PLATFORMS": "cpu"}
    res = subprocess.run([sys.executable, "-c", SCRIPT_F32, json.dumps(TINY + extra), str(tmp_path),
                          os.path.dirname(__file__)], cwd=ROOT, env=env, capture_output=True, text=True, timeout=580)
    assert res.returncode == 0, res.stderr[-3000:]
    batched, alone = tmp_path / "batch-true", tmp_path / "batch-false"
    cells = sorted(os.listdir(batched / "cells"))
    refined = []
    for c in cells:
        assert json.loads((batched / "cells" / c / "timings.json").read_text())["batch"]["cells"] == cells
        assert (batched / "cells" / c / "summary.json").read_bytes() == (alone / "cells" / c / "summary.json").read_bytes(), c
        a = read_parquet(str(batched / "cells" / c / "records.parquet"))
        assert_records_match(a, read_parquet(str(alone / "cells" / c / "records.parquet")), c, atol={})
        refined.append(int(a["refined"].sum()))
    assert (batched / "summary.json").read_bytes() == (alone / "summary.json").read_bytes()
    # band 0 refines nothing; a wider band refines more (some of a cell's trials, not all)
    assert refined[0] == 0 < refined[1] <= refined[2] < 80, refined


def _two_batches(p, clock):
    """The events of a run of two batches (``rbmc.mc.progress``): planning once, then per batch
    [evaluating (not evaluable)], compiling, evaluating, done; ``clock[0]`` is the time, s."""
    p.stage("planning", 4)
    p.advance(4)
    for skipped, n in ((0, 100), (10, 40)):
        if skipped:
            p.stage("evaluating", n, "1 stance not evaluable")
            p.advance(skipped)
        p.stage("compiling", None, "sample, geometry, tensions")
        clock[0] += 1.0
        p.stage("evaluating", n)
        p.advance(n - skipped)
        clock[0] += 2.0
        p.stage("done")


def test_progress_renderers_count_each_batch_afresh():
    import io

    from rich.console import Console

    from rbmc.commands.progress_view import RichStages
    from rbmc.mc.progress import StageLog

    clock = [0.0]
    lines = []
    _two_batches(StageLog(lines.append, clock=lambda: clock[0]), clock)
    assert lines == ["planning 0/4 stances", "compiling sample, geometry, tensions", "evaluating 0/100 trials",
                     "done 100 trials in 3.0 s", "evaluating 0/40 trials 1 stance not evaluable",
                     "compiling sample, geometry, tensions", "evaluating 10/40 trials", "done 40 trials in 3.0 s"], lines
    clock[0] = 0.0
    buf = io.StringIO()
    with RichStages(Console(file=buf, width=200), clock=lambda: clock[0]) as view:
        _two_batches(view, clock)
    done = [x.split() for x in buf.getvalue().splitlines() if "evaluating" in x or "done" in x]
    assert [x[2] for x in done] == ["100/100", "100", "10/40", "40/40", "40"], done
    assert done[-1][-2:] == ["3.0", "s"]
