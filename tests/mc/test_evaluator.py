"""End-to-end Monte-Carlo runs with outcomes known in advance, the stochastic rate against the
planned success probability, determinism, and config errors at the CLI."""

import json
import os

import numpy as np
import pytest

from rbmc.cli import main
from rbmc.config import load_config
from rbmc.mc.run import run
from rbmc.results import read_parquet

BASE = [
    "caves.count=1", "caves.sites=10", "tasks.trials=300", "evaluation.progress=false", "evaluation.chunk_size=2048",
    "tasks.families=['single_pose']", "planning.time_limit=60",
]


def _run(tmp_path, name, extra):
    cfg = load_config(None, BASE + extra)
    return run(cfg, str(tmp_path / name), log=lambda *_: None), tmp_path / name


def _groups(top):
    (cell,) = top["cells"]
    assert cell["status"] == "done", cell
    return {(g["planner"], g["morphology"], g["family"]): g for g in cell["groups"]}


def test_huge_margins_succeed(tmp_path):
    # Sites ~30x stronger than any tension, almost no uncertainty: every trial must succeed.
    top, _ = _run(tmp_path, "easy", ["caves.priors.normal_force=[1000.0, 1.0]", "caves.priors.transverse_force=[900.0, 1.0]",
                                     "tasks.wrench_std=[0.01,0.01,0.01,0.001,0.001,0.001]", "tasks.position_std=0.001",
                                     "tasks.orientation_std_deg=0.01", "planning.planners=['optimal']"])
    for g in _groups(top).values():
        assert g["success"]["rate"] >= 0.999, g


def test_impossible_wrenches_fail_geometrically(tmp_path):
    # Wrench noise of 1e4 N puts every sampled wrench far outside a wrench space of < 300 N.
    top, _ = _run(tmp_path, "impossible", ["tasks.wrench_std=[1e4,1e4,1e4,1e4,1e4,1e4]"])
    for g in _groups(top).values():
        assert g["geometric_failure"]["rate"] == 1.0, g


def test_weak_sites_fail_stochastically(tmp_path):
    # Mean strength ~1 N against ~5-15 N of tension needed to hold 37 N: essentially every
    # geometrically feasible trial breaks a grasp. Unit site quality: with limit-surface quality
    # the planner knows the sites are weak and no stance is feasible at all.
    top, _ = _run(tmp_path, "weak", ["planning.quality='unit'", "caves.priors.normal_force=[1.0, 0.01]", "caves.priors.transverse_force=[0.8, 0.01]",
                                     "caves.priors.normal_stdev=[0.1, 0.01]", "caves.priors.transverse_stdev=[0.1, 0.01]",
                                     "tasks.wrench_std=[0.1,0.1,0.1,0.01,0.01,0.01]"])
    for g in _groups(top).values():
        cond = g["stochastic_given_geometric_ok"]
        assert cond["n"] > 200 and cond["rate"] >= 0.99, g


def test_stochastic_rate_matches_planned_success_probability(tmp_path):
    # Strength draws are independent of the tension plan, so P(stochastic failure | geometric ok)
    # = 1 - E[prod_i min_p Phi((mu_ip - t_ip) / sigma_ip)]: the observed rate must lie in its
    # Wilson interval (z = 1.96; widened by 1.5 to keep the false-alarm rate of this test tiny).
    top, _ = _run(tmp_path, "calib", ["tasks.trials=4000", "planning.planners=['naive']", "robot.morphologies=['cable']"])
    (g,) = _groups(top).values()
    cond = g["stochastic_given_geometric_ok"]
    lo, hi = cond["ci95"]
    half = 1.5 * (hi - lo) / 2
    assert cond["n"] > 1000 and 0.05 < cond["predicted_rate"] < 0.95
    assert abs(cond["rate"] - cond["predicted_rate"]) <= half, cond


@pytest.mark.slow
def test_same_config_same_bytes_and_chunking_invariance(tmp_path):
    _, a = _run(tmp_path, "a", [])
    _, b = _run(tmp_path, "b", [])
    _, c = _run(tmp_path, "c", ["evaluation.chunk_size=97"])
    sa = (a / "summary.json").read_bytes()
    assert sa == (b / "summary.json").read_bytes()
    ra, rc = read_parquet(str(a / "cells/cell-0000/records.parquet")), read_parquet(str(c / "cells/cell-0000/records.parquet"))
    # Per-trial decisions do not depend on the chunking.
    for k in ("outcome", "failed_step", "failed_boom", "cone_violation"):
        np.testing.assert_array_equal(ra[k], rc[k])
    cable = ra["morphology"] == 0
    # Cable margins are closed form (exact to rounding); boom margins come out of the tension
    # planner's iterative phase 1, whose result depends on the batch at its tolerance (~1e-6 rel).
    np.testing.assert_allclose(ra["margin"][cable], rc["margin"][cable], rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(ra["margin"][~cable], rc["margin"][~cable], rtol=1e-4, atol=1e-6)
    ja, jc = json.loads(sa), json.loads((c / "summary.json").read_bytes())
    for ga, gc in zip(ja["cells"][0]["groups"], jc["cells"][0]["groups"]):
        for k in ("success", "geometric_failure", "stochastic_failure"):
            assert ga[k] == gc[k]


def test_records_have_one_row_per_trial(tmp_path):
    top, d = _run(tmp_path, "rec", ["tasks.families=['single_pose','pick_and_place']"])
    rec = read_parquet(str(d / "cells/cell-0000/records.parquet"))
    assert rec["outcome"].shape == (300 * 2 * 2 * 2,)  # trials x families x planners x morphologies
    assert rec["tension"].shape == (rec["outcome"].size, 8)
    pnp = rec["family"] == 1
    assert rec["failed_step"][pnp].max() <= 3 and rec["failed_step"][~pnp].max() <= 0


@pytest.mark.parametrize("args, needle", [
    (["--set", "tasks.trials=-1"], "tasks.trials"),
    (["--set", "tasks.trails=3"], "tasks.trails"),
    (["--set", "caves.radius=nan"], "caves.radius"),
    (["--set", "planning.planners=['genius']"], "planning.planners"),
    (["missing.toml"], "no such file"),
    (["--set", "physics.enabled=true", "--set", "physics.control_hz=50"], "physics.control_rate"),
])
def test_bad_configs_exit_2_with_one_line(tmp_path, capsys, args, needle):
    out = tmp_path / "never"
    code = main(["run", *args, "--output", str(out), "--no-progress"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and needle in err[0], err
    assert not out.exists()


def test_bad_toml_file(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[caves]\ncount = 'three'\n")
    assert main(["run", str(bad), "--output", str(tmp_path / "x")]) == 2
    assert "caves.count" in capsys.readouterr().err
    bad.write_text("[caves\n")
    assert main(["run", str(bad), "--output", str(tmp_path / "x")]) == 2
    assert "not valid TOML" in capsys.readouterr().err


def test_physics_stage_joins_the_records(tmp_path):
    # Without disturbances and with strong sites, statically successful hold trials must stay put
    # dynamically (held); the physics columns exist only for the simulated (static-success) trials.
    top, d = _run(tmp_path, "phys", [
        "tasks.trials=24", "planning.planners=['optimal']", "robot.morphologies=['cable']",
        "caves.priors.normal_force=[1000.0, 1.0]", "caves.priors.transverse_force=[900.0, 1.0]",
        "tasks.wrench_std=[0.01,0.01,0.01,0.001,0.001,0.001]", "tasks.position_std=0.001", "tasks.orientation_std_deg=0.01",
        "physics.enabled=true", "physics.max_trials=8", "physics.duration=1.0", "physics.settle_time=0.5",
        "physics.impulse_count=0",
        "physics.vibration_force_std=0.0", "physics.vibration_torque_std=0.0"])
    (g,) = _groups(top).values()
    assert g["physics"]["n_simulated"] == 8 and g["physics"]["held"]["count"] == 8, g["physics"]
    rec = read_parquet(str(d / "cells/cell-0000/records.parquet"))
    sim = rec["physics_outcome"] >= 0
    assert sim.sum() == 8 and np.all(rec["outcome"][sim] == 0)
    assert np.all(rec["physics_peak_position_error"][sim] < 0.01)


@pytest.mark.slow
def test_float32_refined_in_float64_matches_the_float64_run(tmp_path):
    # float32 decisions taken within evaluation.refine_band of a boundary are re-checked in float64:
    # then every outcome equals the float64 run's, and the flagged trials include every trial
    # whose float64 wrench margin or strength slack is within 1e-3 of zero.
    from rbmc.mc.evaluator import evaluate_cell

    base = BASE + ["tasks.trials=2000", "tasks.families=['single_pose','pick_and_place']"]
    cache = str(tmp_path / "cache")
    ref = evaluate_cell(load_config(None, base + ["evaluation.dtype=float64"]), cache_dir=cache).records
    f32 = evaluate_cell(load_config(None, base + ["evaluation.dtype=float32"]), cache_dir=cache).records
    assert f32["margin"].dtype == np.float32 and not ref["refined"].any()
    np.testing.assert_array_equal(f32["outcome"], ref["outcome"])
    np.testing.assert_array_equal(f32["failed_step"], ref["failed_step"])
    refined = f32["refined"]
    assert 0 < refined.sum() < 0.1 * refined.size
    geo_ok = np.isfinite(ref["strength_slack"])
    near = (np.abs(ref["margin"]) < 1e-3) | (geo_ok & (np.abs(np.where(geo_ok, ref["strength_slack"], 1.0)) < 1e-3))
    assert near.sum() > 0 and np.all(refined[near])
    # refined trials carry the float64 run's numbers
    np.testing.assert_allclose(f32["strength_slack"][refined & geo_ok], ref["strength_slack"][refined & geo_ok],
                               rtol=1e-5, atol=1e-5)
    # the re-check's chunking (evaluation.refine_chunk: here three padded chunks of 64 trials
    # against the platform's one) changes no decision, and no number beyond float64 rounding (a
    # wider program may order a sum differently: tensions of ~1e-12 N differ in their 4th digit)
    narrow = evaluate_cell(load_config(None, base + ["evaluation.dtype=float32", "evaluation.refine_chunk=64"]),
                           cache_dir=cache).records
    assert refined.sum() > 2 * 64
    for key, col in f32.items():
        if np.issubdtype(col.dtype, np.floating):
            np.testing.assert_allclose(narrow[key], col, rtol=1e-6, atol=1e-9, err_msg=key)
        else:
            np.testing.assert_array_equal(narrow[key], col, err_msg=key)


def _quality_reference(cfg, family: str, assignment) -> np.ndarray:
    """The paper's q_j (eq. 8, 11) of each boom's site, from the limit-surface formula in numpy:
    95 % lower bound of the pull-out force along the nominal pull direction (site -> attachment
    point at the first task pose) over t_max, clipped to [0, 1]."""
    from scipy.stats import norm

    from rbmc.scenario import build_caves, build_robot, build_tasks
    from rbmc.rotations import quat_to_matrix

    robot = build_robot(cfg, "cable")
    (cave,) = build_caves(cfg)
    (task,) = build_tasks(cfg, robot, family, 0)
    a = np.asarray(assignment)
    attach = task.positions[0] + robot.attachments @ np.asarray(quat_to_matrix(task.quats[0])).T
    pull = attach - cave.positions[a]
    pull /= np.linalg.norm(pull, axis=1, keepdims=True)
    theta = np.arccos(np.clip(np.sum(pull * cave.normals[a], axis=1), -1, 1))
    fn, ft, sn, st = (x[a] for x in (cave.normal_force, cave.transverse_force, cave.normal_stdev, cave.transverse_stdev))
    mu = np.where(theta > np.pi / 2, 0.0, fn * ft / np.sqrt((ft * np.cos(theta)) ** 2 + (fn * np.sin(theta)) ** 2))
    sigma = sn + theta / (np.pi / 2) * (st - sn)
    return np.clip((mu - norm.ppf(cfg.planning.confidence) * sigma) / robot.t_max, 0.0, 1.0)


def test_limit_surface_quality_caps_every_evaluated_tension(tmp_path):
    # eq. 11: with planning.quality = "limit-surface" each boom's tension is capped by t_max q_j at
    # every sampled trial, not only in the stance planner (eq. 8); the caps bind (some tension sits
    # at a cap below t_max), so an evaluator capping at t_max instead fails here.
    top, d = _run(tmp_path, "caps", ["planning.quality='limit-surface'",
                                     "tasks.families=['single_pose','pick_and_place']"])
    cfg = load_config(None, BASE + ["planning.quality='limit-surface'"])
    stances = json.loads((d / "cells/cell-0000/stances.json").read_text())
    rec = read_parquet(str(d / "cells/cell-0000/records.parquet"))
    fam_index, pl_index = {"single_pose": 0, "pick_and_place": 1}, {"naive": 0, "optimal": 1}
    at_cap = 0
    for s in stances:
        q = _quality_reference(cfg, s["family"], s["assignment"])
        upper = np.asarray(s["upper"])
        np.testing.assert_allclose(upper, cfg.robot.t_max * q, rtol=1e-9, atol=1e-9)
        assert upper.min() < 0.9 * cfg.robot.t_max, upper  # the quality matters for this stance
        sel = ((rec["family"] == fam_index[s["family"]]) & (rec["planner"] == pl_index[s["planner"]])
               & (rec["outcome"] != 1))  # geometrically feasible: a tension plan exists
        t = rec["tension"][sel]
        assert sel.sum() > 50 and np.all(t <= upper + 1e-7), (s["planner"], s["family"], np.max(t - upper))
        at_cap += int(np.sum(np.any((t > upper - 1e-3) & (upper < cfg.robot.t_max - 1), axis=1)))
    assert at_cap > 100


def test_cable_check_implementations_decide_alike(tmp_path, monkeypatch):
    """The cables' geometric check by ``rbmc.wrench.check`` (an accelerator's default) and by the
    materialised facets (the CPU's) give the same outcome on every trial of a run, and margins to
    a few ulps (kernels.cable_membership). In float32, where the re-check band matters most
    (tests/wrench/test_check.py covers float64 on larger batches)."""
    from rbmc.mc import kernels
    from rbmc.mc.programs import PROGRAMS

    extra = ["robot.morphologies=['cable']", "planning.planners=['naive', 'optimal']", "evaluation.dtype=float32",
             "tasks.families=['pick_and_place']", "tasks.wrench_std=[4.0,4.0,4.0,1.0,1.0,1.0]"]
    records = {}
    for impl in ("facets", "check"):
        PROGRAMS.clear()
        monkeypatch.setattr(kernels, "CABLE_IMPL", impl)
        _, d = _run(tmp_path, impl, extra)
        records[impl] = read_parquet(str(d / "cells/cell-0000/records.parquet"))
    PROGRAMS.clear()
    a, b = records["facets"], records["check"]
    for k in ("outcome", "failed_step", "failed_boom", "cone_violation"):
        np.testing.assert_array_equal(a[k], b[k])
    outcomes = set(np.unique(a["outcome"]))
    assert {0, 1} <= outcomes, outcomes  # successes and geometric failures: the test decides something
    eps = np.finfo(np.float32).eps
    np.testing.assert_allclose(a["margin"], b["margin"], rtol=0, atol=1e4 * eps * (1 + np.abs(a["margin"]).max()))
