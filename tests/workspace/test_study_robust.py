"""The robust planner in the workspace study (issue 19): `rbmc workspace` with planning.planners
containing "robust" plans the stance plan_robust plans when called directly with the study's task
(the [tasks] uncertainty of a single_pose task at the study's pose), its workspace is the one of
that stance, the summary carries the robust volumes and robust/naive ratios, and bad planner
names or a missing robust planner are one-line ConfigErrors naming planning.planners."""

import json

import numpy as np
import pytest

from rbmc.cli import main
from rbmc.config import ConfigError
from rbmc.workspace.study import load_study, run_study, study_task, variant_options

TINY = ("[caves]\ncount = 1\nsites = 10\n[robot]\nmorphologies = ['cable']\n"
        "[tasks]\nposition_std = 0.1\norientation_std_deg = 3.0\nwrench_std = [2.0, 1.0, 1.0, 0.2, 0.1, 0.1]\n"
        "[planning]\nplanners = ['naive', 'optimal', 'robust']\ncache = false\n"
        "top_k = 4\nrobust_first_trials = 16\nrobust_max_trials = 64\n"
        "[workspace.grid]\nspacing = 4.0\n")


@pytest.fixture(scope="module")
def cli_study(tmp_path_factory):
    """The tiny robust study through `rbmc workspace ... --json` (the command passes the planner)."""
    d = tmp_path_factory.mktemp("wsr")
    (d / "ws.toml").write_text(TINY)
    assert main(["workspace", str(d / "ws.toml"), "--json", str(d / "out.json"), "--quiet"]) == 0
    return load_study(d / "ws.toml"), json.loads((d / "out.json").read_text())


def test_study_task_has_the_run_uncertainty_and_the_plain_plan_inputs(tmp_path):
    from rbmc.models import hold_task
    from rbmc.scenario import build_robot, build_tasks

    p = tmp_path / "ws.toml"
    p.write_text(TINY)
    cfg = load_study(p)
    robot = build_robot(cfg, "cable")
    t = study_task(cfg, robot)
    run = build_tasks(cfg, robot, "single_pose", 0)[0]  # what `rbmc run` plans and samples for this config
    np.testing.assert_array_equal(t.wrench_var, run.wrench_var)
    np.testing.assert_array_equal(t.position_var, run.position_var)
    assert t.orientation_var == run.orientation_var
    np.testing.assert_allclose(t.wrench_var, [4.0, 1.0, 1.0, 0.04, 0.01, 0.01], rtol=1e-12)
    assert t.orientation_var == pytest.approx(np.radians(3.0) ** 2, rel=1e-12)
    # the stance-plan inputs are the study's fixed hold task (plans and cache keys unchanged)
    plain = hold_task(robot)
    for k in ("positions", "quats", "wrenches", "directions"):
        np.testing.assert_array_equal(getattr(t, k), getattr(plain, k))
    assert t.family.value == "single_pose"


def test_robust_stance_is_plan_robust_s(cli_study):
    import jax

    from rbmc.mc.robust import plan_robust
    from rbmc.scenario import build_caves, build_robot
    from rbmc.workspace.core import workspace

    cfg, out = cli_study
    robot = build_robot(cfg, "cable")
    cave = build_caves(cfg)[0]
    with jax.enable_x64(True):  # as the command runs it
        direct = plan_robust(cfg, robot, cave, study_task(cfg, robot), 0, "single_pose", 0, None)
        rec = next(p for p in out["plans"] if p["planner"] == "robust")
        assert rec["assignment"] == [int(a) for a in direct.assignment]
        assert rec["metric"] == pytest.approx(direct.metric, rel=1e-12)
        assert rec["robust"]["chosen"] == direct.details["chosen"]
        assert rec["robust"]["estimate"] == direct.details["estimate"]
        assert rec["robust"]["trials"] == direct.details["trials"] and rec["robust"]["candidates"] == 4
        # the robust stance is one of the optimal planner's top-4, whose best has the optimal metric
        # (the assignment may differ: ties)
        opt = next(p for p in out["plans"] if p["planner"] == "optimal")
        assert rec["assignment"] in [c["assignment"] for c in direct.candidates]
        assert direct.candidates[0]["metric"] == pytest.approx(opt["metric"], rel=1e-9)
        # its workspace record is the workspace of that stance, computed here
        w = workspace(robot, cave, direct.assignment, limits=cfg.workspace.grid.limits,
                      spacing=cfg.workspace.grid.spacing, upper=direct.upper,
                      options=variant_options(cfg.workspace)[0][1])
    vol = next(r for r in out["records"] if r["planner"] == "robust")
    assert vol["volume_m3"] == w.volume["volume"] and vol["points"] == w.volume["count"]


def test_summary_reports_robust_volumes_and_ratios(cli_study):
    _, out = cli_study
    s = out["summary"]["paper"]
    vols = {p: next(r["volume_m3"] for r in out["records"] if r["planner"] == p) for p in ("naive", "optimal", "robust")}
    assert s["volumes"]["robust_cable"]["per_cave_m3"] == [vols["robust"]]
    assert vols["naive"] > 0
    for other in ("optimal", "robust"):
        r = s["ratios"][f"{other}_over_naive_cable"]
        assert r["ratio_of_means"] == pytest.approx(vols[other] / vols["naive"], rel=1e-12)
        assert r["per_cave"] == [pytest.approx(vols[other] / vols["naive"], rel=1e-12)]


def test_table_prints_the_robust_rows():
    from rbmc.workspace.study import format_table

    vol = lambda m: {"mean_m3": m, "std_m3": 0.0, "per_cave_m3": [m]}  # noqa: E731
    result = {"summary": {"paper": {
        "volumes": {"naive_cable": vol(100.0), "optimal_cable": vol(50.0), "robust_cable": vol(150.0)},
        "ratios": {"optimal_over_naive_cable": {"ratio_of_means": 0.5}, "robust_over_naive_cable": {"ratio_of_means": 1.5}}}}}
    lines = format_table(result).splitlines()
    assert [ln.split()[1] for ln in lines[1:]] == ["naive", "optimal", "robust", "opt/naive", "rob/naive"]
    assert lines[-1].split()[-1] == "1.5" and lines[-2].split()[-1] == "0.5"


@pytest.mark.parametrize("planners", ["['naive', 'robustt']", "['Robust']", "[]", "['robust', 'robust']"])
def test_bad_planner_names_are_config_errors(tmp_path, planners):
    p = tmp_path / "ws.toml"
    p.write_text(f"[planning]\nplanners = {planners}\n")
    with pytest.raises(ConfigError) as e:
        load_study(p)
    msg = str(e.value)
    assert "planning.planners" in msg and "\n" not in msg


def test_robust_without_a_planner_is_a_config_error(tmp_path):
    p = tmp_path / "ws.toml"
    p.write_text(TINY)
    with pytest.raises(ConfigError, match=r"planning\.planners: 'robust' needs the robust planner"):
        run_study(load_study(p), log=lambda *a: None)
