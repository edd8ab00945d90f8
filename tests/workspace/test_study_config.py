"""The [workspace] section of rbmc.config: every field validated once by the config loader (one
line naming the key and the allowed range), a run config without it unchanged, and the study's
optional outputs (Monte-Carlo volume, quality metrics) reachable from it and checked against
independent references."""

import json

import numpy as np
import pytest

from rbmc.cli import main
from rbmc.config import Config, ConfigError
from rbmc.config.loader import validate
from rbmc.workspace.study import load_study


def _bad(tmp_path, text):
    p = tmp_path / "ws.toml"
    p.write_text(text)
    with pytest.raises(ConfigError) as e:
        load_study(p)
    msg = str(e.value)
    assert "\n" not in msg
    return msg


@pytest.mark.parametrize("text, needles", [
    # out of range: the key and the allowed range
    ("[workspace.grid]\nspacing = 0.01\n", ["workspace.grid.spacing", "0.01", "[0.05, 20]"]),
    ("[workspace.grid]\nspacing = 25\n", ["workspace.grid.spacing", "[0.05, 20]"]),
    ("[workspace.grid]\nlimits = [[0, 1], [0, 1], [0, 2e6]]\n", ["workspace.grid.limits", "[-1e+06, 1e+06]"]),
    ("[workspace.grid]\nlimits = [[0, 1], [0, 1], [3, 2]]\n", ["workspace.grid.limits", "lo < hi"]),
    ("[workspace.grid]\nlimits = [[0, 1, 2], [0, 1], [0, 1]]\n", ["workspace.grid.limits"]),
    ("[workspace]\nsamples = -1\n", ["workspace.samples", "[0, 10000000]"]),
    ("[workspace]\nmetric_length = 0.0\n", ["workspace.metric_length", "[1e-06, 1e+06]"]),
    ("[[workspace.variants]]\nname = 'a'\nmax_reach = 0.0\n", ["workspace.variants.max_reach", "(0, 1e+06]", "entry 0"]),
    # bad types: booleans and strings are not numbers, numbers are not flags
    ("[workspace]\nsamples = true\n", ["workspace.samples", "expected a number"]),
    ("[workspace.grid]\nspacing = '1.0'\n", ["workspace.grid.spacing", "expected a number"]),
    ("[workspace]\nsamples = 1.5\n", ["workspace.samples", "integer"]),
    ("[[workspace.variants]]\nname = 'a'\ncone = 1\n", ["workspace.variants.cone", "expected true or false"]),
    ("[[workspace.variants]]\nname = 'a'\ncone = 'yes'\n", ["workspace.variants.cone", "expected true or false"]),
    ("[planning]\ncache = 0\n", ["planning.cache", "expected true or false"]),
    ("workspace = 3\n", ["workspace", "expected a table"]),
    ("[workspace]\ngrid = 1.0\n", ["workspace.grid", "expected a table"]),
    # names, lists and unknown keys
    ("[workspace]\nmetrics = ['volume']\n", ["workspace.metrics", "ball_radius"]),
    ("[workspace]\nmetrics = ['ball_radius', 'ball_radius']\n", ["workspace.metrics", "unique"]),
    ("[workspace]\nvariants = []\n", ["workspace.variants"]),
    ("[[workspace.variants]]\ncone = true\n", ["workspace.variants.name", "required"]),
    ("[[workspace.variants]]\nname = 'a'\n[[workspace.variants]]\nname = 'a'\n", ["workspace.variants", "unique"]),
    ("[[workspace.variants]]\nname = 'a'\ncave = 'inside'\n", ["workspace.variants.cave", "'center'"]),
    ("[workspace]\nspacing = 1.0\n", ["workspace.spacing", "unknown key"]),
    ("[workspace.grid]\nstep = 1.0\n", ["workspace.grid.step", "unknown key"]),
    ("[[workspace.variants]]\nname = 'a'\nreach = 2.0\n", ["workspace.variants.reach", "unknown key"]),
    ("[workspace]\ncache_dir = ''\n", ["workspace.cache_dir"]),
    # what the study cannot do with a valid run config
    ("[caves]\nsites = 7\n", ["caves.sites", "robot.n_booms"]),
    ("[sweep]\n'caves.sites' = [10, 20]\n", ["sweep", "does not expand"]),
])
def test_bad_workspace_values_name_the_key(tmp_path, text, needles):
    msg = _bad(tmp_path, text)
    for n in needles:
        assert n in msg, (n, msg)


def test_cli_reports_a_bad_workspace_value_in_one_line(tmp_path, capsys):
    p = tmp_path / "ws.toml"
    p.write_text("[[workspace.variants]]\nname = 'a'\ncone = 1\n")
    assert main(["workspace", str(p)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "workspace.variants.cone" in err and "true or false" in err
    p.write_text("")
    assert main(["workspace", str(p), "--set", "workspace.samples=-3"]) == 2
    assert "workspace.samples" in capsys.readouterr().err


def test_defaults_and_run_configs_unchanged():
    # a config without the section dumps (and so hashes) exactly as before the section existed
    assert "workspace" not in Config().model_dump(mode="json")
    assert "workspace" not in validate({}).model_dump()
    cfg = validate({"workspace": {}})
    ws = cfg.model_dump(mode="json")["workspace"]
    assert ws["grid"] == {"spacing": 1.0, "limits": [[-10.0, 10.0]] * 3}
    assert ws["variants"] == [{"name": "paper", "cone": False, "cave": "center", "max_reach": None}]
    assert ws["samples"] == 0 and ws["metrics"] == []


def test_edge_values_are_accepted(tmp_path):
    p = tmp_path / "ws.toml"
    p.write_text("[caves]\nsites = 8\n[workspace]\nsamples = 10000000\nmetric_length = 1e-6\n"
                 "[workspace.grid]\nspacing = 0.05\nlimits = [[-1e6, 1e6], [0, 1e-3], [-1, 0]]\n"
                 "[[workspace.variants]]\nname = 'x'\ncone = true\ncave = 'off'\nmax_reach = 1e6\n")
    cfg = load_study(p)
    assert cfg.workspace.grid.spacing == 0.05 and cfg.workspace.variants[0].max_reach == 1e6
    assert cfg.caves.sites == 8 and cfg.workspace.samples == 10_000_000


@pytest.fixture(scope="module")
def small_study(tmp_path_factory):
    """One cave, the naive stance only, a coarse grid; Monte-Carlo volume and every metric on."""
    import jax

    jax.config.update("jax_enable_x64", True)
    from rbmc.workspace.study import run_study

    p = tmp_path_factory.mktemp("ws") / "ws.toml"
    p.write_text("[caves]\ncount = 1\n[planning]\nplanners = ['naive']\ncache = false\n"
                 "[workspace]\nsamples = 6000\nmetrics = ['ball_radius', 'task_polytope', 'ellipsoid', 'min_singular_value']\n"
                 "[workspace.grid]\nspacing = 2.0\n")
    cfg = load_study(p)
    return cfg, run_study(cfg, log=lambda *a: None)


def test_sampled_volume_agrees_with_the_grid(small_study):
    _, result = small_study
    assert len(result["records"]) == 2  # naive x (cable, boom) x one variant
    for r in result["records"]:
        # two estimators of one volume: within 4 stderr plus the grid's boundary-cell error
        assert r["sampled_stderr_m3"] > 0
        assert abs(r["sampled_volume_m3"] - r["volume_m3"]) <= 4 * r["sampled_stderr_m3"] + r["volume_error_m3"], r
    json.dumps({k: v for k, v in result.items() if k != "grids"})  # JSON-ready


def test_metrics_match_independent_references(small_study):
    from rbmc.scenario import build_caves, build_robot
    from rbmc.models import hold_task
    from rbmc.plan.stance import plan_stance

    cfg, result = small_study
    by_morph = {m["morphology"]: m for m in result["metrics"]}
    robot = build_robot(cfg, "cable")
    cave = build_caves(cfg)[0]
    task = hold_task(robot)
    plan = plan_stance(robot, cave, task, "naive", time_limit=cfg.planning.time_limit)
    assert result["plans"][0]["assignment"] == [int(a) for a in plan.assignment]
    # cables: the task-polytope metric at the task pose is the planner's stance metric (eq. 3)
    # (the plan's metric is scored by rbmc.wrench.stance_metric: the other facet construction)
    assert by_morph["cable"]["task_polytope"] == pytest.approx(plan.metric, rel=1e-9, abs=1e-9)
    # sigma_min of the unit wrench matrix, by numpy from the geometry (L = 1 m)
    sites = cave.positions[plan.assignment]
    d = sites - robot.attachments  # identity pose at the origin: attachments are world points
    d = d / np.linalg.norm(d, axis=1, keepdims=True)
    g = np.vstack([d.T, np.cross(robot.attachments, d).T])
    assert by_morph["cable"]["min_singular_value"] == pytest.approx(np.linalg.svd(g, compute_uv=False)[-1], rel=1e-9)
    # booms add the shoulder torque ball: never smaller than the cable value (same zonotope)
    for k in ("ball_radius", "task_polytope", "ellipsoid"):
        assert by_morph["boom"][k] >= by_morph["cable"][k] - 1e-9
