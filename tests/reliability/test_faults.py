"""Solver faults and failing cells: a stance solve that raises, errors or times out without an
incumbent is recorded with its status and its trials are NOT_EVALUATED (never failures); a cell
whose evaluation raises is recorded as "error" and the other cells finish; a re-run redoes only
the broken cell and ends with the bytes of a run that never failed."""

import dataclasses
import math

import numpy as np
import pytest

import rbmc.mc.evaluator as evaluator
import rbmc.mc.planning as planning
from rbmc.config import load_config
from rbmc.vocab import StaticOutcome
from rbmc.mc.run import run
from rbmc.plan.stance import StancePlan
from rbmc.results import read_json, read_parquet

# Tiny and shared by the reliability tests (same shapes: the compiled programs are reused).
TINY = ["caves.count=1", "caves.sites=10", "tasks.trials=20", "tasks.families=['single_pose']",
        "planning.planners=['optimal']", "robot.morphologies=['cable']", "evaluation.chunk_size=32",
        "evaluation.progress=false", "planning.time_limit=30"]

FAULTS = {"n": 0}  # faults injected in this module (reported in the README's reliability section)


def _cfg(extra=()):
    return load_config(None, TINY + list(extra))


def _quiet(*_):
    pass


def _no_stance(plan: StancePlan, status: str) -> StancePlan:
    n = plan.assignment.size
    ro = lambda a, dt: np.array(a, dt)  # noqa: E731
    return dataclasses.replace(plan, assignment=ro(-np.ones(n), np.int64), metric=-math.inf, status=status,
                               gap=math.inf, bound=math.nan, upper=ro(np.zeros(n), float),
                               quality=ro(np.zeros(n), float), cached=False)


def _faulty_planner(monkeypatch, fault, on_call=0):
    """plan_stance that injects ``fault`` on its ``on_call``-th call (0-based) and is real otherwise."""
    real = planning.plan_stance
    calls = {"n": 0}

    def planner(*args, **kwargs):
        i = calls["n"]
        calls["n"] += 1
        if i != on_call:
            return real(*args, **kwargs)
        FAULTS["n"] += 1
        if fault == "raise":
            raise RuntimeError("injected solver crash")
        plan = real(*args, **kwargs)
        if fault == "time_limit_with_incumbent":
            return dataclasses.replace(plan, status="time_limit", gap=0.5)
        return _no_stance(plan, {"error": "error", "time_limit": "time_limit", "infeasible": "infeasible"}[fault])

    monkeypatch.setattr(planning, "plan_stance", planner)
    return calls


def _records(out):
    return read_parquet(str(out / "cells/cell-0000/records.parquet"))


@pytest.mark.parametrize("fault", ["raise", "error", "time_limit", "infeasible"])
def test_failed_stance_solve_is_not_evaluated(tmp_path, monkeypatch, fault):
    # Two nominal tasks; the first task's stance solve fails, the second is real.
    calls = _faulty_planner(monkeypatch, fault)
    top = run(_cfg(["tasks.count=2"]), str(tmp_path / "r"), log=_quiet)
    assert calls["n"] == 2
    (cell,) = top["cells"]
    assert cell["status"] == "done" and top["complete"], cell
    status = "error" if fault == "raise" else fault
    assert cell["stances"] == {f"optimal:{status}": 1, "optimal:optimal": 1}
    stances = read_json(str(tmp_path / "r/cells/cell-0000/stances.json"))
    assert [s["status"] for s in stances] == [status, "optimal"]
    if fault == "raise":
        assert "injected solver crash" in stances[0]["details"]["error"]
    rec = _records(tmp_path / "r")
    bad, good = rec["task"] == 0, rec["task"] == 1
    assert bad.sum() == good.sum() == 20
    assert np.all(rec["outcome"][bad] == StaticOutcome.NOT_EVALUATED)
    assert np.all(rec["outcome"][good] != StaticOutcome.NOT_EVALUATED)
    assert np.all(np.isnan(rec["margin"][bad])) and np.all(rec["p_success"][bad] == 0)
    (g,) = cell["groups"]
    # The not-evaluated trials are excluded from every rate (n = the evaluated trials only).
    assert g["n_trials"] == 40 and g["n_evaluated"] == 20
    ok = rec["outcome"][good]
    for name, code in (("success", 0), ("geometric_failure", 1), ("stochastic_failure", 2)):
        k = int((ok == code).sum())
        assert g[name]["count"] == k and g[name]["rate"] == pytest.approx(k / 20, abs=0)


def test_time_limit_with_incumbent_is_evaluated_and_labelled(tmp_path, monkeypatch):
    _faulty_planner(monkeypatch, "time_limit_with_incumbent")
    top = run(_cfg(), str(tmp_path / "r"), log=_quiet)
    (cell,) = top["cells"]
    assert cell["stances"] == {"optimal:time_limit": 1}
    assert np.all(_records(tmp_path / "r")["outcome"] != StaticOutcome.NOT_EVALUATED)


def test_every_stance_failing_gives_no_rates(tmp_path, monkeypatch):
    monkeypatch.setattr(planning, "plan_stance", lambda *a, **k: (_ for _ in ()).throw(RuntimeError("down")))
    FAULTS["n"] += 1
    top = run(_cfg(), str(tmp_path / "r"), log=_quiet)
    (g,) = top["cells"][0]["groups"]
    assert g["n_evaluated"] == 0 and g["success"]["rate"] is None and g["geometric_failure"]["rate"] is None
    assert g["stochastic_given_geometric_ok"]["predicted_rate"] is None


def test_failing_cell_is_recorded_the_sweep_goes_on_and_a_rerun_redoes_it(tmp_path, monkeypatch):
    sweep = ["sweep.tasks.trials=[20, 24, 28]"]
    clean = run(_cfg(sweep), str(tmp_path / "clean"), log=_quiet)
    assert clean["complete"]

    real = evaluator.evaluate_planned
    seen = []

    def flaky(cells, **kw):  # a batch holding the 24-trial cell fails; the run retries its cells one by one
        trials = [c.cfg.tasks.trials for c in cells]
        seen.append(trials)
        if 24 in trials:
            FAULTS["n"] += 1
            raise FloatingPointError("injected fault in the trial kernels")
        return real(cells, **kw)

    import rbmc.mc.run as mc_run

    monkeypatch.setattr(mc_run, "evaluate_planned", flaky)
    out = tmp_path / "faulty"
    top = run(_cfg(sweep), str(out), log=_quiet)
    alone = [batch[0] for batch in seen if len(batch) == 1]
    assert alone.count(24) == 1 and all(24 in batch for batch in seen if len(batch) > 1), seen
    assert {t for batch in seen for t in batch} == {20, 24, 28}, seen
    assert [c["status"] for c in top["cells"]] == ["done", "error", "done"]
    assert not top["complete"]
    assert "FloatingPointError: injected fault" in top["cells"][1]["error"]
    assert "traceback" not in top["cells"][1]  # kept in the cell's own summary only
    assert "Traceback" in read_json(str(out / "cells/cell-0001/summary.json"))["traceback"]
    assert top["cells"][0] == clean["cells"][0] and top["cells"][2] == clean["cells"][2]

    # Fault gone: the re-run keeps cells 0 and 2 and redoes cell 1; the bytes equal the clean run's.
    seen.clear()
    monkeypatch.setattr(mc_run, "evaluate_planned",
                        lambda cells, **kw: (seen.append([c.cfg.tasks.trials for c in cells]), real(cells, **kw))[1])
    log = []
    top = run(_cfg(sweep), str(out), log=log.append)
    assert seen == [[24]] and top["complete"]
    assert sum("kept" in m for m in log) == 2
    assert (out / "summary.json").read_bytes() == (tmp_path / "clean/summary.json").read_bytes()
    for c in range(3):
        cell = f"cells/cell-{c:04d}"
        assert (out / cell / "summary.json").read_bytes() == (tmp_path / "clean" / cell / "summary.json").read_bytes()
        a, b = read_parquet(str(out / cell / "records.parquet")), read_parquet(str(tmp_path / "clean" / cell / "records.parquet"))
        assert a.keys() == b.keys()
        # The redone cell was evaluated alone, in the clean run with the others (rbmc.mc.run batches
        # ready cells): outcomes and every integer column are equal; float columns to rounding
        # (the tension planner's blocks hold other instances), as across chunk sizes.
        for k in a:
            if np.issubdtype(np.asarray(a[k]).dtype, np.floating):
                np.testing.assert_allclose(a[k], b[k], rtol=1e-12, atol=1e-12, err_msg=k)
            else:
                np.testing.assert_array_equal(a[k], b[k], err_msg=k)


def test_cli_exit_code_is_1_when_a_cell_failed(tmp_path, monkeypatch, capsys):
    import rbmc.mc.run as mc_run
    from rbmc.cli import main

    FAULTS["n"] += 1
    monkeypatch.setattr(mc_run, "evaluate_planned", lambda cells, **kw: (_ for _ in ()).throw(MemoryError("injected OOM")))
    args = ["run", "--output", str(tmp_path / "r"), "--no-progress"] + [x for t in TINY for x in ("--set", t)]
    assert main(args) == 1
    out = capsys.readouterr()
    assert "injected OOM" in out.out + out.err and "Traceback" not in out.err


def test_a_cell_with_a_crashed_stance_solve_is_redone_by_the_rerun(tmp_path, monkeypatch):
    # A crashed solve is never cached ("error" plans are retried): the re-run must redo the cell
    # rather than keep it as finished, and then every stance is planned.
    calls = _faulty_planner(monkeypatch, "raise")
    out = tmp_path / "r"
    top = run(_cfg(), str(out), log=_quiet)
    assert calls["n"] == 1 and top["cells"][0]["stances"] == {"optimal:error": 1}
    assert not list((out / "stance-cache").glob("stance-*.json"))  # nothing cached for the crashed solve
    monkeypatch.setattr(planning, "plan_stance", _real_plan_stance())
    log = []
    top = run(_cfg(), str(out), log=log.append)
    assert len(log) == 1 and "evaluating (redone:" in log[0], log
    assert "stance solves failed earlier (optimal:error)" in log[0], log
    assert top["cells"][0]["stances"] == {"optimal:optimal": 1} and top["complete"]
    assert np.all(_records(out)["outcome"] != StaticOutcome.NOT_EVALUATED)


def _real_plan_stance():
    from rbmc.plan.stance import plan_stance

    return plan_stance
