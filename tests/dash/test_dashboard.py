"""Dashboard tests: build .rrd files from synthetic run directories (the exact on-disk format of
rbmc.mc.run), read them back with rerun's own reader and compare the logged values against
summary.json and brute-force recomputations from the records."""

import json
import os
import subprocess
import sys

import jax
import numpy as np
import pyarrow as pa
import pytest

jax.config.update("jax_enable_x64", True)

rr = pytest.importorskip("rerun")
from rerun.chunk import RrdReader  # noqa: E402

from rbmc.dash import build_dashboard  # noqa: E402
from rbmc.dash import rollouts as ro  # noqa: E402
from rbmc.dash.synthetic import write_synthetic_run  # noqa: E402
from rbmc.results import read_json, read_parquet  # noqa: E402

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def read_rrd(path):
    """entity -> {"static": {component: value}, "temporal": [(timeline values, {component: value})]}."""
    out = {}
    for ch in RrdReader(path).stream().to_chunks():
        rb = ch.to_record_batch()
        entry = out.setdefault(ch.entity_path, {"static": {}, "temporal": []})
        names = [n for n in rb.schema.names if not n.startswith("rerun.") and n != "log_time"]
        timelines = [t for t in ch.timeline_names if t != "log_time"] if not ch.is_static else []
        comps = [n for n in names if n not in timelines]
        for row in range(rb.num_rows):
            vals = {n: rb.column(n)[row].as_py() for n in comps if rb.column(n)[row].is_valid}
            if ch.is_static:
                entry["static"].update(vals)
            else:
                t = {n: rb.column(n).cast(pa.int64())[row].as_py() for n in timelines}  # duration: ns
                entry["temporal"].append((t, vals))
    return out


def blueprint_names(path):
    r = RrdReader(path)
    (bp,) = r.blueprints()
    names, classes = set(), []
    for ch in r.stream(store=bp).to_chunks():
        rb = ch.to_record_batch()
        for col in ("ViewBlueprint:display_name", "ContainerBlueprint:display_name"):
            if col in rb.schema.names:
                names.update(v[0] for v in rb.column(col).to_pylist() if v)
        if "ViewBlueprint:class_identifier" in rb.schema.names:
            classes += [v[0] for v in rb.column("ViewBlueprint:class_identifier").to_pylist() if v]
    return names, classes


@pytest.fixture(scope="module")
def sweep_run(tmp_path_factory):
    path = str(tmp_path_factory.mktemp("dash") / "run")
    write_synthetic_run(path, n_trials=4000, sweep_sites=(10, 12), physics=True, rollouts=True, seed=3)
    rrd = build_dashboard(path)
    return path, rrd, read_rrd(rrd)


def test_failure_rates_equal_summary(sweep_run):
    path, rrd, ents = sweep_run
    assert rrd == os.path.join(path, "dashboard.rrd") and os.path.getsize(rrd) > 0
    top = read_json(os.path.join(path, "summary.json"))
    n_checked = 0
    for cell in top["cells"]:
        for g in cell["groups"]:
            e = ents[f"/failures/{cell['cell']}/{g['planner']}/{g['morphology']}/{g['family']}"]["static"]
            outs = e["outcomes"]
            assert outs[:3] == ["success", "geometric_failure", "stochastic_failure"]
            for j, o in enumerate(outs[:3]):
                assert e["rates"][j] == pytest.approx(g[o]["rate"], abs=1e-12)
                assert e["ci95_low"][j] == pytest.approx(g[o]["ci95"][0], abs=1e-12)
                assert e["ci95_high"][j] == pytest.approx(g[o]["ci95"][1], abs=1e-12)
                assert e["counts"][j] == g[o]["count"]
            bars = e["BarChart:values"][0]["buffer"]
            np.testing.assert_allclose(bars[:3], [100 * g[o]["rate"] for o in outs[:3]], atol=1e-9)
            n_checked += 1
    assert n_checked == 2 * 8  # 2 cells x (2 planners x 2 morphologies x 2 families)


def test_physics_rates_from_records(sweep_run):
    path, _, ents = sweep_run
    rec = read_parquet(os.path.join(path, "cells", "cell-0001", "records.parquet"))
    m = (rec["planner"] == 1) & (rec["morphology"] == 0) & (rec["family"] == 1)
    phys = rec["physics_outcome"][m]
    phys = phys[phys >= 0]
    e = ents["/failures/cell-0001/optimal/cable/pick_and_place"]["static"]
    assert e["outcomes"][3:] == ["held", "recovered", "unsettled", "lost"]
    assert e["n_physics"] == [phys.size]
    for j, code in enumerate(range(4)):
        assert e["counts"][3 + j] == int((phys == code).sum())
        assert e["rates"][3 + j] == pytest.approx((phys == code).mean(), abs=1e-12)


def test_sweep_series_keyed_by_axis(sweep_run):
    path, _, ents = sweep_run
    top = read_json(os.path.join(path, "summary.json"))
    series = ents["/sweep/caves.sites/geometric_failure/naive/boom/single_pose"]["temporal"]
    got = {t["caves.sites"]: v["Scalars:scalars"] for t, v in series}
    assert sorted(got) == [10, 12]
    for cell in top["cells"]:
        g = next(g for g in cell["groups"] if (g["planner"], g["morphology"], g["family"]) ==
                 ("naive", "boom", "single_pose"))
        gf = g["geometric_failure"]
        np.testing.assert_allclose(got[cell["point"]["caves.sites"]], [100 * gf["rate"], 100 * gf["ci95"][0],
                                                                      100 * gf["ci95"][1]], atol=1e-9)


def test_blueprint_present(sweep_run):
    _, rrd, _ = sweep_run
    names, classes = blueprint_names(rrd)
    for tab in ("Failures", "Sweep", "Caves", "Distributions", "Rollouts"):
        assert tab in names
    assert "overview" in names and "geometric_failure (%) vs caves.sites" in names
    assert {"3D", "2D", "BarChart", "TimeSeries", "TextDocument"} <= set(classes)


def test_histograms_match_numpy(sweep_run):
    path, _, ents = sweep_run
    rec = read_parquet(os.path.join(path, "cells", "cell-0000", "records.parquet"))
    m = (rec["planner"] == 0) & (rec["morphology"] == 1) & (rec["family"] == 0)
    ev = rec["outcome"] != 3
    geo_ok = (rec["outcome"] == 0) | (rec["outcome"] == 2)
    margin = ents["/distributions/cell-0000/naive/boom/single_pose/margin"]["static"]
    counts = np.asarray(margin["BarChart:values"][0]["buffer"])
    centres = np.asarray(margin["BarChart:abscissa"][0]["buffer"])
    x = rec["margin"][ev]
    edges = np.linspace(x.min(), x.max(), counts.size + 1)  # common bins over the cell
    np.testing.assert_allclose(centres, 0.5 * (edges[1:] + edges[:-1]), rtol=1e-12)
    np.testing.assert_array_equal(counts, np.histogram(rec["margin"][m & ev], bins=edges)[0])
    t3 = ents["/distributions/cell-0000/naive/boom/single_pose/tension/boom3"]["static"]
    counts = np.asarray(t3["BarChart:values"][0]["buffer"])
    t = rec["tension"][geo_ok]
    edges = np.linspace(t.min(), t.max(), counts.size + 1)
    np.testing.assert_array_equal(counts, np.histogram(rec["tension"][m & geo_ok, 3], bins=edges)[0])
    assert counts.sum() == int((m & geo_ok).sum())


def test_site_failures_brute_force(sweep_run):
    path, _, ents = sweep_run
    cdir = os.path.join(path, "cells", "cell-0001")
    rec = read_parquet(os.path.join(cdir, "records.parquet"))
    stances = read_json(os.path.join(cdir, "stances.json"))
    fam = ["single_pose", "pick_and_place"]
    for planner_code, planner in enumerate(("naive", "optimal")):
        fail, use = {}, {}
        for i in range(rec["outcome"].size):  # brute force, trial by trial
            if rec["cave"][i] != 1 or rec["planner"][i] != planner_code or rec["outcome"][i] == 3:
                continue
            s = next(s for s in stances if s["cave"] == 1 and s["task"] == rec["task"][i]
                     and s["planner"] == planner and s["family"] == fam[rec["family"][i]])
            for site in s["assignment"]:
                use[site] = use.get(site, 0) + 1
            if rec["outcome"][i] == 2:
                site = s["assignment"][rec["failed_boom"][i]]
                fail[site] = fail.get(site, 0) + 1
        e = ents[f"/caves/cell-0001/cave1/site_failures/{planner}"]["static"]
        assert dict(zip(e["site"], e["uses"])) == use
        assert {s: f for s, f in zip(e["site"], e["failures"]) if f} == fail
        assert len(e["Points3D:positions"]) == len(use)


def test_cave_scene_matches_evaluator_models(sweep_run):
    from rbmc.config.schema import Config
    from rbmc.scenario import build_caves, build_robot, build_tasks
    from rbmc.plan.stance.quality import site_qualities

    path, _, ents = sweep_run
    cdir = os.path.join(path, "cells", "cell-0000")
    cfg = Config.model_validate(read_json(os.path.join(cdir, "config.json")))
    caves = build_caves(cfg)
    robot = build_robot(cfg, "cable")
    task = build_tasks(cfg, robot, "single_pose", 0)[0]
    sites = ents["/caves/cell-0000/cave0/sites"]["static"]
    np.testing.assert_allclose(sites["Points3D:positions"], caves[0].positions, atol=1e-5)  # float32 storage
    q_ref = np.asarray(site_qualities(robot, caves[0], task, "limit-surface", confidence=cfg.planning.confidence))
    np.testing.assert_allclose(sites["quality"], q_ref.max(axis=0), atol=1e-9)
    # stance lines: body corner at the task's first pose -> assigned site
    stance = next(s for s in read_json(os.path.join(cdir, "stances.json"))
                  if (s["cave"], s["family"], s["planner"]) == (0, "single_pose", "optimal"))
    strips = np.asarray(ents["/caves/cell-0000/cave0/stances/single_pose/task0/optimal"]["static"]
                        ["LineStrips3D:strips"], float)
    from rbmc.rotations import quat_to_matrix

    R = np.asarray(quat_to_matrix(np.asarray(task.quats[0])))
    np.testing.assert_allclose(strips[:, 0], task.positions[0] + robot.attachments @ R.T, atol=1e-5)
    np.testing.assert_allclose(strips[:, 1], caves[0].positions[stance["assignment"]], atol=1e-5)


def test_rollouts_representatives_and_detachment(sweep_run):
    path, _, ents = sweep_run
    r = ro.load_rollouts(os.path.join(path, "cells", "cell-0000"))
    m = np.flatnonzero((r["planner"] == 1) & (r["morphology"] == 1) & (r["family"] == 0))
    err = r["peak_position_error"][m]
    want = {"best": m[np.argmin(err)], "worst": m[np.argmax(err)], "median": m[np.argsort(err)[(m.size - 1) // 2]]}
    for rank, idx in want.items():
        base = f"/rollouts/cell-0000/optimal/boom/single_pose/{rank}"
        assert ents[base]["static"]["rollout"] == [idx]
        booms = ents[f"{base}/booms"]["temporal"]
        assert len(booms) == r["time"].size  # 50 frames < max_frames: all kept
        det = r["detach_time"][idx]
        for t, v in booms:
            ts = t["rollout_time"] / 1e9  # duration timeline in ns
            assert len(v.get("LineStrips3D:strips", [])) == int((det > ts + 1e-9).sum()) or \
                len(v.get("LineStrips3D:strips", [])) == int((det > ts).sum())
        body = ents[f"{base}/body"]["temporal"]
        last = max(body, key=lambda tv: tv[0]["rollout_time"])[1]
        np.testing.assert_allclose(last["Boxes3D:centers"][0], r["position"][idx, -1], atol=1e-5)
    worst = ents["/rollouts/cell-0000/optimal/boom/single_pose/worst/booms"]["temporal"]
    assert min(len(v.get("LineStrips3D:strips", [])) for _, v in worst) < 8  # booms detach


def test_bounded_logging_and_frames(tmp_path):
    t = np.linspace(0, 1, 1000)
    idx = ro.frames(t, 240)
    assert idx.size <= 240 and idx[0] == 0 and idx[-1] == 999
    path = write_synthetic_run(str(tmp_path / "big"), n_trials=160_000, sweep_sites=(12,), seed=1)
    rrd = build_dashboard(path, str(tmp_path / "out" / "d.rrd"), max_samples=500)
    ents = read_rrd(rrd)
    assert len(ents["/samples/cell-0000"]["static"]["Points2D:positions"]) == 500
    assert os.path.getsize(rrd) < 5e6
    assert not any(e.startswith("/sweep") for e in ents)  # a single cell has no sweep view
    names, _ = blueprint_names(rrd)
    assert "Sweep" not in names and "Rollouts" not in names


def test_bad_input(tmp_path):
    with pytest.raises(ValueError, match="run_dir"):
        build_dashboard(str(tmp_path))
    path = write_synthetic_run(str(tmp_path / "r"), n_trials=400, sweep_sites=(10,))
    with pytest.raises(ValueError, match="out"):
        build_dashboard(path, str(tmp_path / "x.png"))
    with pytest.raises(ValueError, match="max_frames"):
        build_dashboard(path, max_frames=1)
    with pytest.raises(ValueError, match="position"):
        ro.validate({**{k: np.zeros(3, int) for k in ro.INT_FIELDS}, "time": np.arange(3.0),
                     "position": np.zeros((3, 4, 3)), "quat": np.ones((3, 3, 4)), "sites": np.zeros((3, 8, 3)),
                     "attachments": np.zeros((8, 3)), "detach_time": np.zeros((3, 8)),
                     "peak_position_error": np.zeros(3)})


def test_cli(tmp_path, capsys):
    from rbmc.cli import main

    path = write_synthetic_run(str(tmp_path / "r"), n_trials=400, sweep_sites=(10,))
    assert main(["dashboard", path, "--out", str(tmp_path / "d.rrd")]) == 0
    assert os.path.exists(tmp_path / "d.rrd") and "d.rrd" in capsys.readouterr().out
    assert main(["dashboard", str(tmp_path / "nothing-here")]) == 2


def test_evaluator_does_not_import_rerun():
    code = ("import sys, rbmc, rbmc.mc.run, rbmc.mc.evaluator, rbmc.dash, rbmc.cli; rbmc.cli.build_parser(); "
            "import json; print(json.dumps(sorted(m for m in sys.modules if m.split('.')[0] in ('rerun', 'rerun_bindings'))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO, timeout=120)
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout.strip().splitlines()[-1]) == []


# --- a real run with physics on: every tab of its dashboard has content --------------------------

PHYSICS_RUN_TOML = """
name = "dash-physics"
seed = 1
[caves]
count = 1
sites = 12
[tasks]
families = ["pick_and_place"]
trials = 60
[planning]
planners = ["naive", "optimal"]
time_limit = 60
[robot]
morphologies = ["boom"]
[evaluation]
progress = false
[physics]
enabled = true
max_trials = 2
duration = 1.5
settle_time = 0.5
dwell_time = 0.25
move_time = 0.5
[sweep]
"tasks.object_mass" = [1.0, 1.5]
"""


@pytest.fixture(scope="module")
def physics_run(tmp_path_factory):
    """A real `rbmc run` (evaluator + MJX physics, 2-cell sweep) and its dashboard."""
    from rbmc.cli import main

    d = tmp_path_factory.mktemp("physrun")
    (d / "run.toml").write_text(PHYSICS_RUN_TOML)
    assert main(["run", str(d / "run.toml"), "--output", str(d / "run")]) == 0
    rrd = build_dashboard(str(d / "run"))
    return str(d / "run"), rrd


@pytest.mark.slow
def test_physics_run_every_tab_has_content(physics_run):
    from rbmc.dash.build import TABS
    from rbmc.dash.contents import blueprint_tabs, tab_entity_counts

    path, rrd = physics_run
    counts = tab_entity_counts(rrd)
    assert set(counts) == set(TABS)
    for tab in TABS:
        assert counts[tab] > 0, (tab, counts)  # an empty tab fails here
    names = blueprint_tabs(rrd)
    assert all(t in names for t in TABS), names
    ents = read_rrd(rrd)
    # 2 groups (naive/optimal boom pick-and-place) x best/median/worst, replayed (the run writes no trajectories)
    bases = sorted({e.rsplit("/", 1)[0] for e in ents if e.startswith("/rollouts/") and e.endswith("/body")})
    assert len(bases) == 6, bases
    assert all(ents[b]["static"]["replayed"] == [True] for b in bases)
    # physics outcome bars: the records' physics_outcome counts
    rec = read_parquet(os.path.join(path, "cells", "cell-0000", "records.parquet"))
    for code, planner in enumerate(("naive", "optimal")):
        e = ents[f"/failures/cell-0000/{planner}/boom/pick_and_place"]["static"]
        phys = rec["physics_outcome"][(rec["planner"] == code) & (rec["physics_outcome"] >= 0)]
        assert e["n_physics"] == [phys.size] and phys.size == 2
        assert e["counts"][3:] == [int((phys == k).sum()) for k in range(4)]


@pytest.mark.slow
def test_replayed_rollouts_follow_the_task(physics_run):
    # A replayed rollout starts at its trial's sampled first pose: within 6 sigma of the nominal
    # task position (tasks.position_std = 0.05 m per axis), booms at the stance's sites.
    from rbmc.config.schema import Config
    from rbmc.scenario import build_caves, build_robot, build_tasks

    path, rrd = physics_run
    cdir = os.path.join(path, "cells", "cell-0000")
    cfg = Config.model_validate(read_json(os.path.join(cdir, "config.json")))
    task = build_tasks(cfg, build_robot(cfg, "boom"), "pick_and_place", 0)[0]
    cave = build_caves(cfg)[0]
    ents = read_rrd(rrd)
    for planner in ("naive", "optimal"):
        stance = next(s for s in read_json(os.path.join(cdir, "stances.json"))
                      if (s["cave"], s["task"], s["family"], s["planner"]) == (0, 0, "pick_and_place", planner))
        base = f"/rollouts/cell-0000/{planner}/boom/pick_and_place/best"
        first = min(ents[f"{base}/body"]["temporal"], key=lambda tv: tv[0]["rollout_time"])
        assert first[0]["rollout_time"] == 0
        assert np.all(np.abs(np.asarray(first[1]["Boxes3D:centers"][0]) - task.positions[0]) < 6 * 0.05)
        np.testing.assert_allclose(ents[f"{base}/sites"]["static"]["Points3D:positions"],
                                   cave.positions[stance["assignment"]], atol=1e-5)


def test_detach_times():
    from rbmc.dash.replay import detach_times

    t = np.array([[5.0, 4.0, 3.0], [5.0, 0.0, 3.0], [5.0, 0.0, 0.0], [5.0, 0.0, 0.0]])
    # boom 0 held; boom 1 lost on step 1, boom 2 on step 2 (dt 0.5 s); boom 2 would read 1.0 s
    np.testing.assert_array_equal(detach_times(t, np.array([False, True, True]), 0.5), [np.inf, 0.5, 1.0])
    # a boom that never pulled and detached: detached on step 0
    np.testing.assert_array_equal(detach_times(np.zeros((3, 1)), np.array([True]), 0.1), [0.0])


# --- several runs as named variants, side by side ---------------------------------------------

@pytest.fixture(scope="module")
def two_variants(tmp_path_factory):
    d = tmp_path_factory.mktemp("variants")
    a = write_synthetic_run(str(d / "fig7-paper"), n_trials=400, sweep_sites=(10,), seed=5)
    b = write_synthetic_run(str(d / "fig7-unit"), n_trials=400, sweep_sites=(10,), seed=6)
    return d, a, b


def test_variants_side_by_side(two_variants):
    d, a, b = two_variants
    rrd = build_dashboard([a, b], str(d / "fig7.rrd"), names=["paper", "unit-quality"])
    ents = read_rrd(rrd)
    for name, path in (("paper", a), ("unit-quality", b)):
        (cell,) = read_json(os.path.join(path, "summary.json"))["cells"]
        for g in cell["groups"]:
            e = ents[f"/failures/{name}/cell-0000/{g['planner']}/{g['morphology']}/{g['family']}"]["static"]
            for j, o in enumerate(("success", "geometric_failure", "stochastic_failure")):
                assert e["rates"][j] == pytest.approx(g[o]["rate"], abs=1e-12)
    # the two runs differ (different seeds), so side by side shows two different breakdowns
    ra = ents["/failures/paper/cell-0000/naive/cable/single_pose"]["static"]["rates"]
    rb = ents["/failures/unit-quality/cell-0000/naive/cable/single_pose"]["static"]["rates"]
    assert ra != rb
    names, _ = blueprint_names(rrd)
    assert {"variants", "failure breakdown paper/cell-0000 variant=paper caves.sites=10",
            "failure breakdown unit-quality/cell-0000 variant=unit-quality caves.sites=10"} <= names
    assert "Sweep" not in names
    text = ents["/overview"]["static"]["TextDocument:text"][0]
    assert "## paper/cell-0000" in text and "## unit-quality/cell-0000" in text


def test_variants_cli(two_variants, capsys):
    from rbmc.cli import main

    d, a, b = two_variants
    out = str(d / "cli.rrd")
    assert main(["dashboard", a, b, "--out", out, "--names", "paper,unit"]) == 0
    assert "/failures/unit/cell-0000/optimal/boom/pick_and_place" in read_rrd(out)
    capsys.readouterr()
    assert main(["dashboard", a, b]) == 2  # several directories need --out
    assert "--out" in capsys.readouterr().err
    assert main(["dashboard", a, b, "--out", out, "--names", "one"]) == 2
    assert "--names" in capsys.readouterr().err
    assert main(["dashboard", a, a, "--out", out]) == 2  # same base name twice
    assert "names" in capsys.readouterr().err
    assert main(["dashboard", a, "--tab", "Sweep"]) == 2  # a single cell has no Sweep tab
    assert "active_tab" in capsys.readouterr().err


def test_dashboard_without_rerun_says_how_to_install(tmp_path):
    # rerun hidden (sys.modules[name] = None makes `import rerun` raise ImportError): one line,
    # the install command, exit code 1, no traceback.
    path = write_synthetic_run(str(tmp_path / "r"), n_trials=400, sweep_sites=(10,))
    code = ("import sys; sys.modules['rerun'] = None; sys.modules['rerun_bindings'] = None; "
            "from rbmc.cli import main; sys.exit(main(['dashboard', sys.argv[1]]))")
    out = subprocess.run([sys.executable, "-c", code, path], capture_output=True, text=True, cwd=REPO, timeout=120)
    assert out.returncode == 1, (out.stdout, out.stderr)
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and 'pip install "rbmc[dash]"' in lines[0], out.stderr
    assert not os.path.exists(os.path.join(path, "dashboard.rrd"))


@pytest.mark.browser
@pytest.mark.skipif(os.environ.get("RBMC_BROWSER_TEST") != "1", reason="opt-in: RBMC_BROWSER_TEST=1 (needs chromium)")
def test_browser_shows_dashboard(sweep_run, tmp_path):
    sys.path.insert(0, os.path.join(REPO, "experiments"))
    import browser_check

    result = browser_check.check(sweep_run[1], str(tmp_path / "shot.png"), wait_s=40)
    assert result["title"] == "Rerun Viewer"
    assert result["ok"], result


@pytest.mark.browser
@pytest.mark.skipif(os.environ.get("RBMC_BROWSER_TEST") != "1", reason="opt-in: RBMC_BROWSER_TEST=1 (needs chromium)")
def test_browser_every_tab_of_a_physics_run(physics_run, tmp_path):
    sys.path.insert(0, os.path.join(REPO, "experiments"))
    import browser_check
    from rbmc.dash.build import TABS

    report = browser_check.check_tabs(physics_run[0], str(tmp_path / "shots"), wait_s=40)
    for tab in TABS:
        e = report["tabs"][tab]
        assert e["title"] == "Rerun Viewer" and e["entities"] > 0 and e["view"]["ok"], (tab, e)
        assert os.path.getsize(tmp_path / "shots" / f"{tab.lower()}.png") > 10_000
    assert report["min_pairwise_difference"] >= 0.02, report["pairwise_difference"]  # each tab shows its own views
    assert report["ok"], report
