"""Extreme numbers at every entry point (issue 16, section 3): each extreme either gives one
InputError line naming the field and its documented range (rbmc._validate.LIMITS), or a result
checked against an independent reference. Booleans and numeric strings are never numbers."""

from __future__ import annotations

import json
import math
import os

import numpy as np
import pytest

from rbmc.cli import main
from rbmc.config import load_config
from rbmc.errors import InputError
from rbmc.models import Cave, Robot, Task, hold_task, sample_cave
from tests.helpers import lp_ray_extent

FAR = (1e160, 1e160, 1e160)


def _sites_file(tmp_path, mutate=None, name="sites.json"):
    sites = sample_cave(12, 0).to_sites()
    if mutate is not None:
        mutate(sites)
    path = tmp_path / name
    path.write_text(json.dumps(sites))
    return str(path)


def _one_line_error(capsys, code, *needles):
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and err[0].startswith("rbmc: error:"), (code, err)
    for n in needles:
        assert n in err[0], (n, err[0])
    return err[0]


# ------------------------------------------------------------------ the red team's case, at the CLI
def test_far_site_is_rejected_not_silently_dropped(tmp_path, capsys):
    """Today's main: exit 0, status optimal, metric 15.68 without site 0 (numpy overflow)."""
    path = _sites_file(tmp_path, lambda s: s[0].update(position=list(FAR)))
    code = main(["plan", "--sites", path])
    _one_line_error(capsys, code, "[0].position", "1e+160", "1e+06")


def _lp_metric(robot, cave, task, assignment):
    """Stance metric by HiGHS LPs (independent of the facet code): min_k max{s: w + s E_k in Z}."""
    r = robot.attachments  # identity pose at the origin
    d = cave.positions[assignment] - r
    d = d / np.linalg.norm(d, axis=1, keepdims=True)
    gen = np.concatenate([d, np.cross(r, d)], axis=1).T * robot.t_max
    return min(lp_ray_extent(gen, task.wrenches[0], e) for e in task.directions)


def test_far_site_inside_the_range_is_planned_and_scored_exactly():
    """At 1e5 m (inside the documented range) the plan's metric equals the LP reference, and the
    far site is not lost: the plan is at least as good as the best plan without it."""
    from rbmc.plan.stance import plan_stance

    base = sample_cave(12, 0)
    pos = np.array(base.positions)
    pos[0] = np.ones(3) * 1e5
    cave = Cave(positions=pos, normals=base.normals, normal_force=base.normal_force,
                transverse_force=base.transverse_force, normal_stdev=base.normal_stdev,
                transverse_stdev=base.transverse_stdev)
    robot = Robot()
    task = hold_task(robot)
    plan = plan_stance(robot, cave, task, "optimal", time_limit=120)
    assert plan.status == "optimal"
    ref = _lp_metric(robot, cave, task, plan.assignment)
    assert abs(plan.metric - ref) <= 1e-6 * max(1.0, abs(ref))
    keep = np.arange(1, 12)
    without = Cave(positions=pos[keep], normals=base.normals[keep], normal_force=base.normal_force[keep],
                   transverse_force=base.transverse_force[keep], normal_stdev=base.normal_stdev[keep],
                   transverse_stdev=base.transverse_stdev[keep])
    plan0 = plan_stance(robot, without, task, "optimal", time_limit=120)
    assert plan.metric >= plan0.metric - 1e-6 * abs(plan0.metric)
    if plan.metric > plan0.metric * (1 + 1e-6):
        assert 0 in plan.assignment


# ------------------------------------------------------------------ models
ROBOT_BAD = [
    ("t_max", 1e300, "robot.t_max"), ("t_max", 1e-300, "robot.t_max"), ("t_max", True, "robot.t_max"),
    ("t_max", "30", "robot.t_max"), ("mass", 1e300, "robot.mass"), ("mass", 1e-300, "robot.mass"),
    ("mass", True, "robot.mass"), ("shoulder_moment", 1e300, "robot.shoulder_moment"),
    ("shoulder_moment", False, "robot.shoulder_moment"), ("gravity", 1e300, "robot.gravity"),
    ("attachments", np.full((8, 3), 1e160), "robot.attachments"),
    ("attachments", [[True, 0.5, 0.5]], "robot.attachments"), ("attachments", [["0.5", 0.5, 0.5]], "robot.attachments"),
    ("cone_axes", np.zeros((8, 3)), "robot.cone_axes"), ("body_size", [1e300, 1, 1], "robot.body_size"),
    ("cone_half_angle", True, "robot.cone_half_angle"),
]


@pytest.mark.parametrize("field,value,needle", ROBOT_BAD, ids=[f"{f}={v!r}"[:40] for f, v, _ in ROBOT_BAD])
def test_robot_extremes_name_the_field(field, value, needle):
    with pytest.raises(InputError, match=needle.replace(".", r"\.")) as e:
        Robot(**{field: value})
    assert "\n" not in str(e.value)


def _unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v)


@pytest.mark.parametrize("scale", [1e-300, 1e-150, 1e150, 1e300])
def test_huge_and_tiny_direction_vectors_are_normalised_exactly(scale):
    """Normals, cone axes and quaternions of any finite non-zero magnitude: the same unit vector
    as at scale 1 (reference: plain numpy normalisation at unit scale)."""
    base = sample_cave(5, 0)
    cave = Cave(positions=base.positions, normals=np.asarray(base.normals) * scale, normal_force=base.normal_force,
                transverse_force=base.transverse_force, normal_stdev=base.normal_stdev,
                transverse_stdev=base.transverse_stdev, axis=np.array([1.0, 0.0, 0.0]) * scale)
    np.testing.assert_allclose(cave.normals, np.asarray(base.normals), rtol=0, atol=1e-15)
    np.testing.assert_allclose(cave.axis, [1.0, 0.0, 0.0], rtol=0, atol=0)
    axes = np.asarray(Robot().cone_axes)
    robot = Robot(cone_axes=axes * scale)
    np.testing.assert_allclose(robot.cone_axes, axes, rtol=0, atol=1e-15)
    q = np.array([0.9, 0.1, -0.3, 0.2])
    task = Task(positions=np.zeros((1, 3)), quats=(q * scale)[None], wrenches=np.zeros((1, 6)))
    np.testing.assert_allclose(task.quats[0], _unit(q), rtol=0, atol=1e-15)


CAVE_BAD = [
    ("positions", lambda c: np.full_like(c.positions, 1e160), "cave.positions"),
    ("positions", lambda c: c.positions + 2e6, "cave.positions"),
    ("normals", lambda c: np.zeros_like(c.normals), "cave.normals"),
    ("normal_force", lambda c: np.full(5, 1e300), "cave.normal_force"),
    ("normal_force", lambda c: np.full(5, 1e-300), "cave.normal_force"),
    ("transverse_force", lambda c: [True] * 5, "cave.transverse_force"),
    ("normal_stdev", lambda c: np.full(5, 1e300), "cave.normal_stdev"),
    ("transverse_stdev", lambda c: np.full(5, 1e-300), "cave.transverse_stdev"),
    ("normal_stdev", lambda c: ["3"] * 5, "cave.normal_stdev"),
]


@pytest.mark.parametrize("field,make,needle", CAVE_BAD, ids=[f"{f}-{i}" for i, (f, _, _) in enumerate(CAVE_BAD)])
def test_cave_extremes_name_the_field(field, make, needle):
    base = sample_cave(5, 0)
    kw = {k: getattr(base, k) for k in ("positions", "normals", "normal_force", "transverse_force", "normal_stdev",
                                        "transverse_stdev")}
    kw[field] = make(base)
    with pytest.raises(InputError, match=needle):
        Cave(**kw)


SITE_BAD = [
    ("normal_force", 1e300, "[3].normal_force"), ("normal_force", 1e-300, "[3].normal_force"),
    ("normal_force", "40", "[3].normal_force"), ("normal_force", True, "[3].normal_force"),
    ("normal_stdev", 1e300, "[3].normal_stdev"), ("transverse_stdev", 0.0, "[3].transverse_stdev"),
    ("position", [1e160, 0, 0], "[3].position"), ("position", ["1", 0, 0], "[3].position"),
    ("normal", [0, 0, 0], "[3].normal"), ("normal", [True, 0, 0], "[3].normal"),
]


@pytest.mark.parametrize("field,value,needle", SITE_BAD, ids=[f"{f}={v!r}"[:40] for f, v, _ in SITE_BAD])
def test_sites_file_extremes_name_site_and_field(tmp_path, field, value, needle):
    path = _sites_file(tmp_path, lambda s: s[3].update({field: value}))
    with pytest.raises(InputError, match=needle.replace("[", r"\[").replace("]", r"\]")):
        Cave.load(path)


@pytest.mark.parametrize("text,needle", [
    ('[{"position": [' + "1" + "0" * 400 + ', 0, 0]}]', "too large"),
    ('[{"position": [1e400, 0, 0]}]', "not finite"),
    ("[" * 100_000 + "]" * 100_000, "nested too deeply"),
    ('[{"position": [NaN, 0, 0]}]', "not finite"),
    ("\xff\xfe", "not UTF-8"),
])
def test_undecodable_sites_files_are_input_errors(tmp_path, text, needle):
    path = tmp_path / "bad.json"
    path.write_bytes(text.encode("latin-1"))
    with pytest.raises(InputError, match=needle) as e:
        Cave.load(str(path))
    assert str(path) in str(e.value)


def test_huge_finite_site_force_in_range_is_kept_exactly(tmp_path):
    """1e9 N (the top of the range) loads unchanged (reference: the file's own numbers)."""
    path = _sites_file(tmp_path, lambda s: s[2].update(normal_force=1e9, transverse_force=1e9))
    cave = Cave.load(path)
    assert cave.normal_force[2] == 1e9 and cave.transverse_force[2] == 1e9


TASK_BAD = [
    (dict(wrenches=np.full((1, 6), 1e300)), "task.wrenches"), (dict(sigma=np.full(12, 1e-300)), "task.sigma"),
    (dict(sigma=np.full(12, 1e300)), "task.sigma"), (dict(wrench_var=np.full(6, 1e300)), "task.wrench_var"),
    (dict(position_var=np.full(3, 1e300)), "task.position_var"), (dict(positions=np.full((1, 3), 1e160)), "task.positions"),
    (dict(orientation_var=True), "task.orientation_var"), (dict(quats=np.zeros((1, 4))), "task.quats"),
    (dict(basis=np.zeros((12, 6))), "task.basis"), (dict(wrenches=[[True, 0, 0, 0, 0, 0]]), "task.wrenches"),
]


@pytest.mark.parametrize("kw,needle", TASK_BAD, ids=[n + str(i) for i, (_, n) in enumerate(TASK_BAD)])
def test_task_extremes_name_the_field(kw, needle):
    base = dict(positions=np.zeros((1, 3)), quats=np.array([[1.0, 0, 0, 0]]), wrenches=np.zeros((1, 6)))
    base.update(kw)
    with pytest.raises(InputError, match=needle):
        Task(**base)


@pytest.mark.parametrize("kw,needle", [
    (dict(object_mass=1e300), "task.object_mass"), (dict(object_mass=True), "task.object_mass"),
    (dict(position=(1e160, 0, 0)), "task.positions"), (dict(wrench_var=("1", 1, 1, 1, 1, 1)), "task.wrench_var"),
])
def test_task_constructors_name_the_field(kw, needle):
    with pytest.raises(InputError, match=needle):
        hold_task(Robot(), **kw)


# ------------------------------------------------------------------ planner and tension solver
@pytest.mark.parametrize("kw,needle", [
    (dict(time_limit=True), "time_limit"), (dict(time_limit="30"), "time_limit"), (dict(time_limit=1e300), "time_limit"),
    (dict(confidence=True), "confidence"), (dict(seed=True), "seed"),
])
def test_plan_stance_rejects_booleans_strings_and_huge_limits(kw, needle):
    from rbmc.plan.stance import plan_stance

    robot = Robot()
    with pytest.raises(InputError, match=needle):
        plan_stance(robot, sample_cave(10, 0), hold_task(robot), **kw)


def _tension_args():
    rng = np.random.default_rng(0)
    return dict(G=rng.normal(size=(6, 8)), w=np.zeros(6), upper=np.full(8, 30.0), mu=np.full(8, 40.0),
                sigma=np.full(8, 3.0))


@pytest.mark.parametrize("name,value", [
    ("upper", True), ("sigma", "3"), ("sigma", np.full(8, 1e-300)), ("sigma", np.full(8, 1e300)),
    ("w", np.full(6, 1e300)), ("mu", np.full(8, 1e300)), ("upper", np.full(8, 1e300)), ("G", np.full((6, 8), 1e300)),
    ("shoulder", True),
])
def test_solve_tensions_rejects_extremes_before_any_cast(name, value):
    from rbmc.plan.tension import solve_tensions

    args = _tension_args()
    args[name] = value
    with pytest.raises(InputError, match=f"^{name}:"):
        solve_tensions(**args)


def test_solve_tensions_at_the_range_edges_matches_the_reference():
    """Large but in-range strengths (1e6 N means, 1e3 N stdevs): the batched solver agrees with the
    scipy reference (rbmc.plan.tension.reference) on log P and feasibility."""
    import jax

    from rbmc.plan.tension import solve_tensions
    from rbmc.plan.tension.reference import solve_tensions_reference

    with jax.enable_x64(True):
        att = Robot().attachments
        sites = sample_cave(8, 0).positions
        d = sites - att
        d = d / np.linalg.norm(d, axis=1, keepdims=True)
        G = np.concatenate([d, np.cross(att, d)], axis=1).T
        w = np.array([0, 0, 37.1, 0, 0, 0.0])
        mu, sigma = np.full(8, 1e6), np.full(8, 1e3)
        plan = solve_tensions(G, w, np.full(8, 30.0), mu, sigma)
        ref = solve_tensions_reference(G, w, np.full(8, 30.0), mu, sigma)
        assert bool(plan.feasible) == bool(ref.feasible)
        if ref.feasible:
            assert abs(float(plan.log_p) - float(ref.log_p)) <= 1e-9 + 1e-6 * abs(float(ref.log_p))


# ------------------------------------------------------------------ configs
@pytest.mark.parametrize("override,needle", [
    ("robot.mass=true", "robot.mass"), ('caves.radius="40"', "caves.radius"), ("robot.t_max=1e300", "robot.t_max"),
    ("robot.t_max=1e-300", "robot.t_max"), ("robot.mass=1e300", "robot.mass"), ("caves.radius=1e300", "caves.radius"),
    ("tasks.sigma=[1e-300, 1, 1, 1, 1, 1]", "tasks.sigma"), ("tasks.wrench_std=[1e300, 1, 1, 1, 1, 1]", "tasks.wrench_std"),
    ("tasks.single_pose.position=[1e160, 0, 0]", "tasks.single_pose.position"),
    ("caves.priors.normal_force=[1e300, 3]", "caves.priors.normal_force"), ("planning.time_limit=true", "planning.time_limit"),
    ("planning.cache=1", "planning.cache"), ('tasks.count="3"', "tasks.count"), ("caves.sites=20.0", "caves.sites"),
])
def test_config_schema_rejects_booleans_strings_and_extremes(override, needle):
    with pytest.raises(InputError, match=needle.replace(".", r"\.")) as e:
        load_config(None, [override])
    assert "\n" not in str(e.value)


def test_config_file_boolean_is_rejected_with_the_key(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text("[robot]\nmass = true\n")
    with pytest.raises(InputError, match=r"robot\.mass"):
        load_config(str(path))


def _workspace_toml(tmp_path, text):
    path = tmp_path / "ws.toml"
    path.write_text(text)
    return str(path)


@pytest.mark.parametrize("text,needle", [
    ("[robot]\nmass = true\n", "robot.mass"), ('[robot]\nt_max = "30"\n', "robot.t_max"),
    ("[robot]\nt_max = 1e300\n", "robot.t_max"), ("[robot]\nmass = 1e-300\n", "robot.mass"),
    ("[planning]\ntime_limit = true\n", "planning.time_limit"), ("caves = 5\n", "caves"),
    ('[workspace.grid]\nlimits = [["-1", "1"], [-1, 1], [-1, 1]]\n', "grid.limits"),
    ("[workspace.grid]\nlimits = [[-1e160, 1], [-1, 1], [-1, 1]]\n", "grid.limits"),
    ("[workspace]\nvariants = 5\n", "variants"), ("[caves]\nsites = true\n", "caves.sites"),
])
def test_workspace_study_config_rejects_booleans_strings_and_extremes(tmp_path, text, needle):
    from rbmc.workspace.study import load_study

    with pytest.raises(InputError, match=needle):
        load_study(_workspace_toml(tmp_path, text))


# ------------------------------------------------------------------ the same extremes at the CLI
@pytest.mark.parametrize("mutate,needle", [
    (lambda s: s[0].update(normal_force="40"), "[0].normal_force"),
    (lambda s: s[0].update(normal_stdev=1e300), "[0].normal_stdev"),
    (lambda s: s[5].update(normal=[1e-320, 0, 0]), None),  # subnormal but non-zero: normalised, plans
])
def test_plan_cli_sites_extremes(tmp_path, capsys, mutate, needle):
    path = _sites_file(tmp_path, mutate)
    code = main(["plan", "--sites", path, "--method", "naive", "--time-limit", "60"])
    if needle is None:
        out = capsys.readouterr()
        assert code == 0, out.err
        cave = Cave.load(path)
        np.testing.assert_allclose(cave.normals[5], [1.0, 0.0, 0.0], rtol=0, atol=0)
        return
    _one_line_error(capsys, code, needle)


def test_limits_are_documented_where_the_validator_lives():
    import rbmc._validate as v

    for key, (lo, hi) in v.LIMITS.items():
        assert lo <= hi and math.isfinite(lo) and math.isfinite(hi), key
    assert "1e6 m" in v.__doc__ and "1e10] N" in v.__doc__
    assert os.path.basename(v.__file__) == "_validate.py"
