"""Progress events of a cell: the stage sequence and that the counts add up (no timing)."""

import numpy as np
import pytest

from rbmc.config import load_config
from rbmc.mc.evaluator import evaluate_cell
from rbmc.vocab import StaticOutcome
from rbmc.mc.progress import Progress, StageLog, as_progress

TINY = ["caves.count=2", "caves.sites=10", "tasks.trials=50", "evaluation.progress=false", "evaluation.chunk_size=64",
        "tasks.families=['single_pose']", "planning.time_limit=30",
        # float32 with a wide band, so that the float64 re-check runs (on CPU too) and reports its stage
        "evaluation.dtype=float32", "evaluation.refine_band=5.0"]


class Recorder:
    """Records every event: [(stage, total, detail, advanced units)]."""

    def __init__(self):
        self.events = []

    def stage(self, name, total=None, detail=""):
        self.events.append([name, total, detail, 0])

    def advance(self, n=1):
        assert self.events, "advance before any stage"
        self.events[-1][3] += n


@pytest.mark.slow
def test_stage_sequence_and_counts_add_up(tmp_path):
    cfg = load_config(None, TINY)
    rec = Recorder()
    assert isinstance(rec, Progress)
    result = evaluate_cell(cfg, cache_dir=str(tmp_path / "cache"), progress=rec)
    ev = rec.events
    names = [e[0] for e in ev]
    n_stances = 2 * 1 * 1 * 2  # caves x families x tasks x planners
    n_trials = n_stances * 2 * 50  # x morphologies x trials
    assert result.records["outcome"].size == n_trials
    # planning first, once, one advance per stance; done last, once
    assert names[0] == "planning" and names.count("planning") == 1 and ev[0][1] == ev[0][3] == n_stances
    assert names[-1] == "done" and names.count("done") == 1
    # each (family, morphology) batch: compiling -> evaluating [-> refining]; every evaluating entry
    # carries the cell's total and their advances add up to it (several chunks per batch: chunk 64)
    assert [e[2] for e in ev if e[0] == "compiling"] == [f"single_pose/{m}: sample, geometry, tensions"
                                                          for m in ("cable", "boom")]
    # (a batch whose stances include ones with nothing to evaluate, e.g. infeasible, first advances
    # their trials as not evaluated, under "evaluating" with a detail saying so)
    skipped = sum(s["status"] not in ("optimal", "time_limit", "gap_limit", "feasible") for s in result.stances)
    per_batch = (["evaluating"] if skipped else []) + ["compiling", "evaluating", "refining"]
    assert names[1:-1] == per_batch * 2, names
    if skipped:
        not_evaluable = [e for e in ev if e[0] == "evaluating" and "not evaluable" in e[2]]
        assert [e[3] for e in not_evaluable] == [skipped * 50] * 2
        assert np.count_nonzero(result.records["outcome"] == StaticOutcome.NOT_EVALUATED) == 2 * skipped * 50
    assert all(e[3] == 0 for e in ev if e[0] == "compiling")
    assert {e[1] for e in ev if e[0] == "evaluating"} == {n_trials}
    assert sum(e[3] for e in ev if e[0] == "evaluating") == n_trials
    # refining: total = trials re-checked in that batch, all advanced; together the refined records
    refined = [e for e in ev if e[0] == "refining"]
    assert all(e[1] == e[3] > 0 for e in refined)
    assert sum(e[3] for e in refined) == int(np.count_nonzero(result.records["refined"]))
    # the records of each batch follow its stages: cable first, then boom
    morph = result.records["morphology"]
    assert np.all(np.diff(morph) >= 0)
    assert refined[0][3] == int(np.count_nonzero(result.records["refined"][morph == 0]))


def test_a_plain_callable_gets_only_the_trial_counts(tmp_path):
    seen = []
    p = as_progress(seen.append)
    p.stage("planning", 4)
    p.advance(1)
    p.stage("evaluating", 100)
    p.advance(60)
    p.advance(40)
    assert seen == [60, 40]


def test_stage_log_is_one_plain_line_per_stage():
    lines, now = [], [0.0]
    log = StageLog(lines.append, prefix="cell-0000", clock=lambda: now[0])
    log.stage("planning", 8)
    log.advance(8)
    log.stage("compiling", None, "single_pose/cable: sample, geometry, tensions")
    now[0] = 10.0
    log.stage("evaluating", 400, "single_pose/cable")
    now[0] = 12.0
    log.advance(200)  # 200 trials in 2 s of evaluating
    log.stage("compiling", None, "single_pose/boom: sample, geometry, tensions")
    now[0] = 30.0  # 18 s of compiling: not in the rate
    log.stage("evaluating", 400, "single_pose/boom")
    log.advance(200)
    log.stage("refining", 30, "float64 re-check")
    log.advance(30)
    log.stage("refining", 20, "float64 re-check")  # per-batch stages count from 0 at each entry
    log.stage("done")
    assert len(lines) == 8 and not any("\r" in x or "\n" in x for x in lines)
    assert lines[0] == "cell-0000 planning 0/8 stances"
    assert lines[3] == "cell-0000 compiling single_pose/boom: sample, geometry, tensions"
    assert lines[4] == ("cell-0000 evaluating 200/400 trials, 100 trials/s, ETA 2 s (evaluating only) "
                        "single_pose/boom")
    assert lines[6] == "cell-0000 refining 0/20 trials float64 re-check"
    assert lines[7] == "cell-0000 done 400 trials in 30.0 s"


def test_rich_view_prints_one_permanent_line_per_finished_stage():
    import io

    from rich.console import Console

    from rbmc.commands.progress_view import RichStages

    now = [0.0]
    console = Console(record=True, file=io.StringIO(), width=120)  # not a terminal: no live frames recorded
    with RichStages(console=console, clock=lambda: now[0]) as view:
        assert isinstance(view, Progress)
        view.stage("planning", 8)
        view.advance(8)
        now[0] = 5.0
        for morph, t_compiled, refine in (("cable", 15.0, True), ("boom", 30.0, False)):
            view.stage("compiling", None, f"single_pose/{morph}: sample, geometry, tensions")
            now[0] = t_compiled
            view.stage("evaluating", 400, f"single_pose/{morph}")
            now[0] = t_compiled + (2.0 if refine else 4.0)
            view.advance(200)
            if refine:
                view.stage("refining", 30, "float64 re-check")
                view.advance(30)
                now[0] = 18.0
        view.stage("done")
    lines = [" ".join(x.split()) for x in console.export_text().splitlines() if x.strip()]
    assert lines == [
        "✓ planning 8/8 stances 5.0 s",
        "✓ compiling single_pose/cable: sample, geometry, tensions 10.0 s",
        "✓ evaluating 200/400 trials (100 trials/s) single_pose/cable 2.0 s",
        "✓ refining 30/30 trials float64 re-check 1.0 s",
        "✓ compiling single_pose/boom: sample, geometry, tensions 12.0 s",
        "✓ evaluating 400/400 trials (50 trials/s) single_pose/boom 4.0 s",
        "✓ done 400 trials in 34.0 s",
    ]
