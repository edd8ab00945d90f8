"""Bad and extreme inputs: every config key, CLI argument and API entry point rejects bad values
with one clear message naming the field (exit code 2 at the CLI), or runs validly; never a
traceback, never a hang. Property-based (hypothesis) over mutated configs and API arguments."""

import contextlib
import io
import json
import itertools
import math
import os
import subprocess
import sys
import tempfile
from unittest import mock

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import rbmc.mc.run as mc_run
from rbmc.cli import main
from rbmc.config import Config, ConfigError, load_config
from rbmc.config.loader import validate
from rbmc.vocab import StaticOutcome
from rbmc.results import read_parquet

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
TRIED = {"configs": 0, "rejected": 0, "valid": 0, "cli": 0, "api": 0, "runs": 0}

# ---------------------------------------------------------------------------------------------
# A minimal TOML writer (tomllib only reads): inline tables, nan/inf, heterogeneous arrays.


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{json.dumps(str(k))} = {_toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(type(v))


def to_toml(data: dict) -> str:
    return "".join(f"{json.dumps(str(k))} = {_toml_value(v)}\n" for k, v in data.items())


# ---------------------------------------------------------------------------------------------
# Mutated configs.

BASE = {"caves": {"count": 1, "sites": 10}, "tasks": {"trials": 20, "families": ["single_pose"]},
        "planning": {"planners": ["optimal"], "time_limit": 30.0}, "robot": {"morphologies": ["cable"]},
        "evaluation": {"chunk_size": 32, "progress": False}}


def _leaves(d, prefix=""):
    for k, v in d.items():
        if isinstance(v, dict) and v:
            yield from _leaves(v, f"{prefix}{k}.")
        else:
            yield f"{prefix}{k}"


LEAVES = sorted(set(_leaves(Config().model_dump())) - {"sweep"})
TABLES = [""] + sorted({p.rsplit(".", 1)[0] + "." for p in LEAVES if "." in p})
NASTY = [
    "", "abc", "cable", "1e3", True, False, -1, 0, 1, 2, 7, 9, 2**31, 2**40, 10**9, -(2**63), 2**63 - 1,
    -1e300, 1e300, 1e-300, -0.0, 0.5, math.nan, math.inf, -math.inf, [], [0], [1.0] * 5, [1.0] * 6, [1.0] * 7,
    [math.nan] * 6, [math.inf] * 3, [-1.0] * 6, ["cable", "cable"], ["single_pose", "single_pose"],
    ["optimal", "optimal"], ["genius"], ["boom"], [True, 1], {}, {"x": 1}, [[1, 2], [3]], "../../etc",
    "/dev/null", "tests/data/original-seed0-20-sites.json", "\x00", "é" * 3, 90.0, 180.0, 180.0001, 1e6,
]
VALUES = st.one_of(st.sampled_from(NASTY), st.integers(-10**12, 10**12), st.floats(width=64),
                   st.text(max_size=6), st.lists(st.integers(-3, 12), max_size=8),
                   st.lists(st.floats(width=64), max_size=8), st.lists(st.sampled_from(["cable", "boom", "x"]),
                                                                       max_size=3))


def _set(data, dotted, value):
    *parents, leaf = dotted.split(".")
    node = data
    for p in parents:
        node = node.setdefault(p, {})
        if not isinstance(node, dict):
            return
    node[leaf] = value


# Known-valid settings, one or more values per leaf (each validates on its own: checked below), so
# that about half the generated configs are valid and must validate to exactly these values.
VALID = {
 "name": ["x", "a-b_c"], "seed": [0, 1, 12345, 2**31 - 1], "output": ["runs/x", "/tmp/x"],
 "caves.count": [1, 2, 3], "caves.seed": [0, 5], "caves.sites": [8, 10, 12, 30], "caves.radius": [5.0, 10.0, 12.5],
 "caves.length": [20.0, 40.0], "caves.normal_noise": [0.05, 0.1, 0.3],
 "caves.priors.normal_force": [[40.0, 3.0], [100.0, 10.0]], "caves.priors.normal_stdev": [[3.0, 1.0], [1.0, 0.0]],
 "caves.priors.transverse_force": [[20.0, 5.0], [30.0, 1.0]], "caves.priors.transverse_stdev": [[5.0, 1.0]],
 "robot.morphologies": [["cable"], ["boom"], ["cable", "boom"]], "robot.n_booms": [6, 7, 8],
 "robot.cone_half_angle_deg": [30.0, 90.0, 180.0], "robot.t_max": [10.0, 30.0, 1000.0],
 "robot.shoulder_moment": [0.0, 1.0, 5.0], "robot.mass": [1.0, 10.0], "robot.gravity": [0.0, 3.71, 9.81],
 "robot.body_size": [0.5, 1.0, 2.0],
 "tasks.families": [["single_pose"], ["pick_and_place"], ["single_pose", "pick_and_place"]], "tasks.count": [1, 2],
 "tasks.trials": [1, 5, 20, 1000], "tasks.object_mass": [0.0, 1.0, 5.0], "tasks.wrench_std": [[0.0] * 6, [1.0, 1.0, 1.0, 0.1, 0.1, 0.1]],
 "tasks.position_std": [0.0, 0.05], "tasks.orientation_std_deg": [0.0, 2.0, 10.0], "tasks.sigma": [[1.0] * 6, [2.0, 1.0, 1.0, 0.5, 0.5, 0.5]],
 "tasks.orientation_heuristic": [True, False], "tasks.single_pose.position": [[0.0, 0.0, 0.0], [1.0, 0.0, -2.0]],
 "tasks.single_pose.position_range": [0.0, 0.5], "tasks.pick_and_place.pick": [[-2.0, 0.0, -8.0]],
 "tasks.pick_and_place.place": [[2.0, 0.0, -8.0], [0.0, 1.0, -7.0]], "tasks.pick_and_place.lift": [0.5, 1.0],
 "tasks.pick_and_place.position_range": [0.0, 0.2],
 "planning.planners": [["naive"], ["optimal"], ["naive", "optimal"]], "planning.formulation": ["fast", "paper"],
 "planning.quality": ["unit", "limit-surface"], "planning.confidence": [0.6, 0.95, 0.99], "planning.solver": ["highs", "scip"],
 "planning.time_limit": [1.0, 30.0, 600.0], "planning.cache": [True, False],
 "evaluation.chunk_size": [1, 32, 4096], "evaluation.dtype": ["auto", "float32", "float64"],
 "evaluation.strength": ["limit-surface", "constant"], "evaluation.cone_check": [True, False],
 "evaluation.progress": [True, False], "evaluation.shard": [True, False], "evaluation.host_threads": [0, 1, 3],
 "evaluation.refine_band": [0.0, 0.01, 1.0], "evaluation.refine_chunk": [0, 1, 64, 16384],
 "physics.enabled": [False, True], "physics.max_trials": [1, 1024], "physics.duration": [2.5, 10.0],
 "physics.physics_hz": [240.0, 480.0], "physics.control_hz": [60.0, 30.0], "physics.impulse_count": [0, 2],
 "physics.impulse_force": [0.0, 3.0], "physics.impulse_torque": [0.0, 0.3], "physics.vibration_force_std": [0.0, 1.0],
 "physics.vibration_torque_std": [0.0, 0.1], "physics.vibration_bandwidth": [1.0, 2.0], "physics.position_tolerance": [0.05, 0.1],
 "physics.orientation_tolerance_deg": [5.0, 10.0], "physics.settle_time": [0.1, 2.0], "physics.dwell_time": [0.0, 1.0],
 "physics.move_time": [1.0, 4.0], "physics.chunk_size": [1, 4096],
}
VALID_SETTINGS = [(k, v) for k, vs in VALID.items() for v in vs]

mutation = st.one_of(
    st.tuples(st.just("set"), st.sampled_from(LEAVES), VALUES),
    st.tuples(st.just("unknown"), st.sampled_from(TABLES), st.sampled_from(["bogus", "trails", "Count", "seed2"])),
    st.tuples(st.just("sweep"), st.sampled_from(LEAVES + ["nope.key", "sweep", "caves"]),
              st.one_of(st.lists(VALUES, max_size=3), VALUES)),
    st.tuples(st.just("table"), st.sampled_from([t[:-1] for t in TABLES if t]), VALUES),
)


def _mutate(mutations):
    data = json.loads(json.dumps(BASE))
    named = []
    for kind, key, value in mutations:
        if kind in ("set", "valid"):
            _set(data, key, value)
            named.append(key)
        elif kind == "unknown":
            _set(data, key + value, 1)
            named.append(key + value)
        elif kind == "sweep":
            data.setdefault("sweep", {})[key] = value
            named.append(f"sweep.{key}")
            named.append(key)
        else:  # a whole table replaced by a scalar/list
            _set(data, key, value)
            named.append(key)
    return data, named


def _names_a_key(msg, named):
    # pydantic locations are dotted and may go deeper (list index) or stop at the table.
    return any(n in msg or n.rsplit(".", 1)[0] in msg for n in named)


def _get(d, dotted):
    """The value at a dotted key, tuples as lists (as they were written)."""
    for k in dotted.split("."):
        d = d[k]
    return json.loads(json.dumps(d))


def _expected_values(good, bad_named):
    """The valid settings (last one per key wins) that no hostile mutation touched."""
    last = dict((k, v) for _, k, v in good)
    clash = lambda k: any(k == b or k.startswith(b + ".") or b.startswith(k + ".") for b in bad_named)  # noqa: E731
    return {k: v for k, v in last.items() if not clash(k)}


# A config = 0-3 known-valid settings, then 0-2 hostile mutations (none in about half the cases).
configs = st.tuples(st.lists(st.sampled_from(VALID_SETTINGS).map(lambda kv: ("valid", *kv)), max_size=3),
                    st.lists(mutation, max_size=2))


@pytest.mark.parametrize("key, value", VALID_SETTINGS, ids=str)
def test_each_known_valid_setting_validates(key, value):
    data, _ = _mutate([("valid", key, value)])
    assert _get(validate(data).model_dump(), key) == value


def test_known_valid_settings_validate_in_pairs():
    # The property test draws up to three known-valid settings at once; cross-field rules (a
    # settle time within the duration, once physics is on) must hold for every combination, or a
    # different hypothesis version draws a "valid" config that is not (a CI failure seen once).
    for (k1, v1), (k2, v2) in itertools.combinations(VALID_SETTINGS, 2):
        if k1 == k2:
            continue
        data, _ = _mutate([("valid", k1, v1), ("valid", k2, v2)])
        dump = validate(data).model_dump()
        assert (_get(dump, k1), _get(dump, k2)) == (v1, v2), (k1, v1, k2, v2)


def _check_validated(cfg, good, bad_named):
    assert isinstance(cfg, Config)
    dump = cfg.model_dump()
    for key, value in _expected_values(good, bad_named).items():
        assert _get(dump, key) == value, (key, value)
    assert cfg.tasks.trials >= 1 and cfg.caves.count >= 1 and cfg.robot.cone_half_angle_deg > 0
    for v in (cfg.robot.t_max, cfg.caves.radius, cfg.planning.time_limit, *cfg.tasks.sigma):
        assert math.isfinite(v) and v > 0


@settings(max_examples=400)
@given(configs)
def test_mutated_configs_are_rejected_with_the_key_or_valid(case):
    good, bad = case
    data, _ = _mutate(good + bad)
    _, bad_named = _mutate(bad)
    TRIED["configs"] += 1
    try:
        cfg = validate(data)
    except ConfigError as e:
        TRIED["rejected"] += 1
        msg = str(e)
        assert bad, f"only known-valid settings {good}, yet rejected: {msg}"
        assert "\n" not in msg and _names_a_key(msg, bad_named), (msg, bad_named)
    else:
        TRIED["valid"] += 1
        TRIED["valid_with_hostile"] = TRIED.get("valid_with_hostile", 0) + bool(bad)
        _check_validated(cfg, good, bad_named)


@settings(max_examples=150)
@given(configs)
def test_mutated_config_files_at_the_cli_exit_2_with_one_line(case):
    """The same configs written as TOML files through ``rbmc run``. What is stubbed: only
    ``rbmc.mc.run.run`` (the evaluation, ~30 s a config), after the CLI has read the file, applied
    its options and validated; the stub asserts it receives exactly ``validate()`` of the data
    written. The evaluation of valid configs through the same CLI path runs for real in
    ``test_valid_config_files_run_for_real_at_the_cli`` and ``test_valid_extreme_configs_...``."""
    good, bad = case
    data, _ = _mutate(good + bad)
    _, bad_named = _mutate(bad)
    TRIED["cli"] += 1
    reached = []
    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "cfg.toml")
        with open(path, "w") as f:
            f.write(to_toml(data))
        err, out = io.StringIO(), io.StringIO()
        stub = lambda cfg, output, **kw: reached.append((cfg, output, kw)) or {"complete": True, "cells": []}  # noqa: E731
        with mock.patch.object(mc_run, "run", stub), contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
            code = main(["run", path, "--output", os.path.join(tmp, "out"), "--no-progress"])
        lines = err.getvalue().strip().splitlines()
        if code == 2:
            assert bad, (good, lines)
            assert len(lines) == 1 and lines[0].startswith("rbmc: error: ") and not reached, lines
            assert "cfg.toml" in lines[0] and "Traceback" not in lines[0]
            assert _names_a_key(lines[0], bad_named) or "not valid TOML" in lines[0], (lines, bad_named)
        else:
            assert code == 0 and len(reached) == 1, lines
            cfg, output, kw = reached[0]
            _check_validated(cfg, good, bad_named)
            assert cfg == validate(data)
            assert output == os.path.join(tmp, "out") and kw.get("progress") is False


# Two tiny valid configs through ``rbmc run`` for real (no stub): exit 0, one summary with the
# configured trials per group, records for each.
@pytest.mark.parametrize("good", [
    [("robot.morphologies", ["boom"]), ("tasks.trials", 5), ("seed", 12345)],
    [("planning.planners", ["naive"]), ("tasks.trials", 5), ("caves.sites", 12), ("evaluation.dtype", "float32")],
], ids=["boom-seed", "naive-float32"])
def test_valid_config_files_run_for_real_at_the_cli(tmp_path, good):
    data, _ = _mutate([("valid", k, v) for k, v in good])
    path = tmp_path / "cfg.toml"
    path.write_text(to_toml(data))
    out = tmp_path / "out"
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = main(["run", str(path), "--output", str(out), "--no-progress"])
    assert code == 0, err.getvalue()
    TRIED["runs"] += 1
    with open(out / "summary.json") as f:
        top = json.load(f)
    assert top["complete"] and [c["status"] for c in top["cells"]] == ["done"]
    (group,) = top["cells"][0]["groups"]
    assert group["n_trials"] == 5 and group["planner"] == data["planning"]["planners"][0]
    assert group["morphology"] == data["robot"]["morphologies"][0]
    rec = read_parquet(str(out / "cells/cell-0000/records.parquet"))
    assert rec["outcome"].size == 5


def test_booleans_are_not_numbers_and_output_is_not_empty():
    for key in ("tasks.trials", "caves.count", "caves.radius", "robot.t_max", "seed", "tasks.wrench_std"):
        with pytest.raises(ConfigError, match=key.replace(".", r"\.") + ": expected a number"):
            load_config(None, [f"{key}={'[1,1,1,1,1,true]' if key == 'tasks.wrench_std' else 'true'}"])
    with pytest.raises(ConfigError, match="output: must be a non-empty path"):
        load_config(None, ["output=''"])
    TRIED["rejected"] += 7


@pytest.mark.parametrize("sites, needle", [
    ("missing.json", "no such file"), ("[]", "the sites list is empty"), ("{}", "expected a JSON list"),
    ('[{"position": [0, 0, 0]}]', "missing"), ("[1", "not valid JSON"), ("dup", "duplicate grasp sites"),
    ('[{"position": [0,0,"x"], "normal": [0,0,1], "normal_force": 1, "transverse_force": 1, "normal_stdev": 1,'
     ' "transverse_stdev": 1}]', "position"),
])
def test_sites_file_is_checked_when_the_config_loads(tmp_path, capsys, sites, needle):
    path = tmp_path / "sites.json"
    if sites == "dup":
        site = {"position": [1, 2, 3], "normal": [0, 0, 1], "normal_force": 40, "transverse_force": 20,
                "normal_stdev": 3, "transverse_stdev": 5}
        sites = json.dumps([site, dict(site, position=[0, 0, -10]), site])
    if sites != "missing.json":
        path.write_text(sites)
    code = main(["run", "--set", "caves.count=1", "--set", f"caves.sites_file='{path}'", "--output",
                 str(tmp_path / "out"), "--no-progress"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "caves.sites_file" in err[0] and needle in err[0], err
    assert not (tmp_path / "out").exists()
    TRIED["rejected"] += 1


# ---------------------------------------------------------------------------------------------
# The CLI in a subprocess: exit code 2, one line, within a timeout (never a hang).


@pytest.mark.parametrize("args, needle", [
    (["run", "--set", "tasks.trials=1e400"], "tasks.trials"),
    (["run", "--set", "robot.cone_half_angle_deg=0"], "robot.cone_half_angle_deg"),
    (["run", "--set", "robot.t_max=0"], "robot.t_max"),
    (["run", "--set", "caves.sites=0"], "caves.sites"),
    (["run", "--set", "robot.n_booms=9"], "robot.n_booms"),
    (["run", "--set", "caves.sites=10", "--set", "tasks.trials"], "expected key=value"),
    (["run", "--executor", "mpi"], "invalid choice"),
    (["summary"], "run_dir"),
    (["frobnicate"], "invalid choice"),
])
def test_cli_bad_arguments_in_a_subprocess(tmp_path, args, needle):
    extra = ["--output", str(tmp_path / "out")] if args[0] == "run" else []
    res = subprocess.run([sys.executable, "-m", "rbmc.cli", *args, *extra], cwd=ROOT, capture_output=True, text=True,
                         timeout=120)
    lines = res.stderr.strip().splitlines()
    assert res.returncode == 2 and len(lines) == 1 and needle in lines[0] and "Traceback" not in res.stderr, res.stderr
    assert not (tmp_path / "out").exists()
    TRIED["rejected"] += 1


# ---------------------------------------------------------------------------------------------
# Valid but extreme configs run to a valid result (no NaN, rates consistent with the records).

TINY = ["caves.count=1", "caves.sites=10", "tasks.trials=20", "tasks.families=['single_pose']",
        "planning.planners=['optimal']", "robot.morphologies=['cable']", "evaluation.chunk_size=32",
        "evaluation.progress=false", "planning.time_limit=30"]


def _duplicate_sites(tmp_path):
    from rbmc.models import sample_cave

    cave = sample_cave(10, 0)
    sites = cave.to_sites()
    # 10 sites at only 4 distinct places, copies 1e-6 m apart (exact duplicates are rejected, below)
    sites = [dict(sites[i % 4], position=[p + 1e-6 * (i // 4) for p in sites[i % 4]["position"]]) for i in range(10)]
    path = tmp_path / "dup.json"
    path.write_text(json.dumps(sites))
    return [f"caves.sites_file='{path}'"]


EXTREMES = {
    "more booms than sites": ["caves.sites=3"],
    "cone 1e-6 deg": ["robot.cone_half_angle_deg=1e-6"],
    "cone 180 deg": ["robot.cone_half_angle_deg=180"],
    "zero wrench (no gravity, no load)": ["robot.gravity=0", "tasks.object_mass=0",
                                          "tasks.wrench_std=[0,0,0,0,0,0]"],
    "tiny t_max": ["robot.t_max=1e-6"],
    "huge t_max and strengths": ["robot.t_max=1e9", "caves.priors.normal_force=[1e9, 1.0]",
                                 "caves.priors.transverse_force=[1e9, 1.0]"],
    "huge wrench noise": ["tasks.wrench_std=[1e12,1e12,1e12,1e12,1e12,1e12]"],
    "near-duplicate sites": "dup",
    "one trial": ["tasks.trials=1"],
}


@pytest.mark.parametrize("name", list(EXTREMES))
def test_valid_extreme_configs_run_to_valid_results(tmp_path, name):
    extra = _duplicate_sites(tmp_path) if EXTREMES[name] == "dup" else EXTREMES[name]
    cfg = load_config(None, TINY + extra)
    TRIED["runs"] += 1
    top = mc_run.run(cfg, str(tmp_path / "r"), log=lambda *_: None)
    (cell,) = top["cells"]
    assert cell["status"] == "done", cell.get("error")
    rec = read_parquet(str(tmp_path / "r/cells/cell-0000/records.parquet"))
    o = rec["outcome"]
    ev = o != StaticOutcome.NOT_EVALUATED
    assert o.size == cfg.tasks.trials and set(np.unique(o)) <= {0, 1, 2, 3}
    assert np.all(np.isfinite(rec["margin"][ev])) and np.all((rec["p_success"] >= 0) & (rec["p_success"] <= 1))
    assert not np.any(np.isnan(rec["log_p"])) and np.all(rec["log_p"] <= 1e-12)
    geo_ok = (o == StaticOutcome.SUCCESS) | (o == StaticOutcome.STOCHASTIC_FAILURE)
    assert np.all(np.isfinite(rec["tension"][geo_ok])) and np.all(rec["tension"][geo_ok] >= -1e-9)
    (g,) = cell["groups"]
    assert g["n_evaluated"] == int(ev.sum())
    if g["n_evaluated"]:
        total = sum(g[k]["rate"] for k in ("success", "geometric_failure", "stochastic_failure"))
        assert total == pytest.approx(1.0, abs=1e-12)
    else:
        assert g["success"]["rate"] is None
    if name in ("more booms than sites", "cone 1e-6 deg"):
        assert not ev.any() and cell["stances"] == {"optimal:infeasible": 1}
    if name == "tiny t_max":  # 1e-6 N cannot hold 37 N
        assert np.all(o[ev] == StaticOutcome.GEOMETRIC_FAILURE)
    if name == "huge wrench noise" and ev.any():
        assert np.mean(o[ev] == StaticOutcome.GEOMETRIC_FAILURE) >= 0.95


# ---------------------------------------------------------------------------------------------
# API entry points: concrete bad values raise ValueError naming the argument.

BAD_NUM = [math.nan, math.inf, -math.inf, -1.0, "x", "40", None, [1.0, 2.0], True, False]


# True / False and numeric strings are not numbers (issue 16 section 3: the package-wide numeric
# validator rejects them, naming the field).
@pytest.mark.parametrize("value", BAD_NUM, ids=repr)
@pytest.mark.parametrize("field", ["t_max", "shoulder_moment", "mass", "gravity", "cone_half_angle"])
def test_robot_rejects_bad_numbers(field, value):
    from rbmc.models import Robot

    TRIED["api"] += 1
    with pytest.raises(ValueError, match=f"robot.{field}"):
        Robot(**{field: value})


PLAN_ARGS = ["time_limit", "confidence", "method", "formulation", "solver", "quality", "seed", "n_starts"]
PLAN_VALUES = [math.nan, math.inf, -1.0, 0.0, 1.0, "genius", None, True, -3]


# Every (argument, value) pair, so that each case is visible in the report. The one valid pair
# (a 1 s time limit) must plan; True is not a number (rejected, naming the argument: this needs
# the package-wide numeric validator, issue 16 section 3).
@pytest.mark.parametrize("value", PLAN_VALUES, ids=repr)
@pytest.mark.parametrize("arg", PLAN_ARGS)
def test_plan_stance_rejects_bad_arguments(arg, value):
    from rbmc.models import Robot, hold_task, sample_cave
    from rbmc.plan.stance import plan_stance

    TRIED["api"] += 1
    robot = Robot()
    kwargs = {arg: value}
    method = kwargs.pop("method", "heuristic")
    if arg == "time_limit" and type(value) is float and value == 1.0:
        plan = plan_stance(robot, sample_cave(8, 0), hold_task(robot), method, **kwargs)
        assert plan.status == "feasible" and sorted(set(plan.assignment.tolist())) == sorted(plan.assignment.tolist())
        assert math.isfinite(plan.metric) and plan.metric > 0
        return
    with pytest.raises(ValueError, match=arg):
        plan_stance(robot, sample_cave(8, 0), hold_task(robot), method, **kwargs)


def _tension_args():
    rng = np.random.default_rng(0)
    return {"G": rng.normal(size=(6, 8)), "w": rng.normal(size=6), "upper": np.full(8, 30.0),
            "mu": np.full(8, 30.0), "sigma": np.full(8, 6.0), "shoulder": 8.0}


def _spoil(x, bad):
    x = np.array(x, float)
    if bad == "nan":
        return np.full_like(x, np.nan)
    if bad == "inf":
        return np.full_like(x, np.inf)
    if bad == "neg":
        return -np.abs(x) - 1
    if bad == "zero":
        return np.zeros_like(x)
    return np.ones(x.shape + (5,)) if x.ndim else np.ones(7)  # "shape"


# The contract of ``solve_tensions``'s argument check: non-finite values and wrong shapes are
# rejected for every argument, negative values where a bound belongs (upper, sigma, shoulder) and
# a zero sigma. Everything else is a valid (if odd) instance and must be solved: checked below.
REJECTS = {(arg, bad) for arg in ("G", "w", "upper", "mu", "sigma", "shoulder") for bad in ("nan", "inf", "shape")
           if (arg, bad) != ("shoulder", "shape")} | {("upper", "neg"), ("sigma", "neg"), ("shoulder", "neg"),
                                                         ("sigma", "zero")}


@pytest.mark.parametrize("bad", ["nan", "inf", "neg", "zero", "shape"])
@pytest.mark.parametrize("arg", ["G", "w", "upper", "mu", "sigma", "shoulder"])
def test_solve_tensions_rejects_bad_arrays(arg, bad):
    from rbmc.plan.tension import solve_tensions

    args = _tension_args()
    args[arg] = _spoil(args[arg], bad)
    TRIED["api"] += 1
    if (arg, bad) in REJECTS:
        with pytest.raises(ValueError, match=arg):
            solve_tensions(**args)
        return
    _assert_solved_like_the_reference(args, batch=(7,) if (arg, bad) == ("shoulder", "shape") else ())


def _assert_solved_like_the_reference(args, batch):
    """A valid odd instance (negative/zero G, w or mu, all booms detached, shoulder 0, a batch of
    shoulders): finite, flagged consistently, phase-1 margin equal to the SOCP's (HiGHS/Clarabel
    reference), and log_p the exact objective at t (scipy's log_ndtr)."""
    from scipy.special import log_ndtr

    from rbmc.plan.tension import TensionStatus, ipm, solve_tensions, wrench_margin_reference

    plan = solve_tensions(**args)
    t, margin, feasible = np.asarray(plan.t), np.asarray(plan.margin), np.asarray(plan.feasible)
    status, log_p = np.asarray(plan.status), np.asarray(plan.log_p)
    assert t.shape == batch + (8,) and margin.shape == batch
    assert np.all(np.isfinite(t)) and np.all(np.isfinite(margin)) and np.all(np.isfinite(log_p))
    assert np.array_equal(feasible, margin > 0)
    G, w, up, mu, sig = (np.asarray(args[k], float) for k in ("G", "w", "upper", "mu", "sigma"))
    T = up.max() if up.max() > 0 else 1.0
    for i, sh in enumerate(np.broadcast_to(np.asarray(args["shoulder"], float), batch).reshape(-1) if batch
                           else [float(args["shoulder"])]):
        idx = (i,) if batch else ()
        ref, _ = wrench_margin_reference(G, w, up, sh)
        if math.isinf(ref):  # w's forces outside the span of the attached booms
            assert status[idx] == TensionStatus.OUT_OF_SPAN and not feasible[idx]
        elif status[idx] == TensionStatus.UNDECIDED:  # documented fail-safe non-answer (phase 1 out
            assert ref <= 0 and not feasible[idx]     # of iterations): flagged infeasible, margin unused
        else:
            # Phase 1 stops at a complementarity (duality) gap <= gap1 in units of T, which bounds
            # the margin's error; 1e-7 T more for the SOCP solver's own accuracy (Clarabel).
            tol = (ipm.tolerances(plan.t.dtype).gap1 + 1e-7) * T
            assert abs(margin[idx] - ref) <= tol, (margin[idx], ref, status[idx])
            if abs(ref) > tol:
                assert bool(feasible[idx]) == (ref > 0)
        exact = np.sum(np.where(up > 0, log_ndtr((mu - t[idx]) / sig), 0.0))
        assert log_p[idx] == pytest.approx(exact, rel=1e-9, abs=1e-12)
        assert log_p[idx] <= 0.0


def test_report_counts(capsys):
    with capsys.disabled():
        print(f"\nreliability inputs tried: {json.dumps(TRIED)}")
