"""The dashboard's Robust tab (rbmc.dash.robust_view): robust vs optimal side by side, read back from
the .rrd with rerun's own reader and compared with summary.json and stances.json (synthetic runs in
the exact on-disk format, and one real `rbmc run` with both planners)."""

import math
import os

import numpy as np
import pytest

pytest.importorskip("rerun")

from rbmc.dash import build_dashboard  # noqa: E402
from rbmc.dash.build import PLANNER_COLORS  # noqa: E402
from rbmc.dash.contents import blueprint_tabs, tab_entity_counts  # noqa: E402
from rbmc.dash.synthetic import write_synthetic_run  # noqa: E402
from rbmc.results import read_json  # noqa: E402
from tests.dash.test_dashboard import blueprint_names, read_rrd  # noqa: E402

OUTCOMES = ("success",)


def _groups(cell_summary):
    return {(g["planner"], g["morphology"], g["family"]): g for g in cell_summary["groups"]}


def check_comparison(ents, cell_summary, cell):
    """Every (morphology, family) with both planners: the logged pair equals summary.json, and
    the chart's bar heights and whiskers are those rates. Returns the number of pairs checked."""
    groups = _groups(cell_summary)
    pairs = sorted({(m, f) for (p, m, f) in groups if p == "optimal" and ("robust", m, f) in groups})
    strokes = ents[f"/robust/{cell}/chart/bars"]["static"]
    heights = [-s[1][1] for s in strokes["LineStrips2D:strips"]]
    colours = strokes["LineStrips2D:colors"]
    whiskers = ents[f"/robust/{cell}/chart/ci95"]["static"]["LineStrips2D:strips"]
    logged = [e for e in ents if e.startswith(f"/robust/{cell}/") and e.count("/") == 4
              and e.split("/")[3] in ("cable", "boom")]
    assert len(logged) == len(pairs)
    for (m, f) in pairs:
        e = ents[f"/robust/{cell}/{m}/{f}"]["static"]
        assert e["planners"] == ["optimal", "robust"]
        for j, planner in enumerate(("optimal", "robust")):
            g = groups[planner, m, f]
            assert e["success"][j] == pytest.approx(g["success"]["rate"], abs=1e-12)
            assert e["ci95_low"][j] == pytest.approx(g["success"]["ci95"][0], abs=1e-12)
            assert e["ci95_high"][j] == pytest.approx(g["success"]["ci95"][1], abs=1e-12)
            assert e["counts"][j] == g["success"]["count"]
            assert e["n_evaluated"][j] == g["n_evaluated"]
        assert e["difference"] == [pytest.approx(groups["robust", m, f]["success"]["rate"]
                                                 - groups["optimal", m, f]["success"]["rate"], abs=1e-12)]
    # bars: optimal then robust per pair, in the cell's group order (the summary's order)
    order = [(g["morphology"], g["family"]) for g in cell_summary["groups"] if g["planner"] == "optimal"
             and (g["morphology"], g["family"]) in pairs]
    want = [100 * groups[p, m, f]["success"]["rate"] for (m, f) in order for p in ("optimal", "robust")]
    np.testing.assert_allclose(heights, want, atol=1e-4)  # float32 storage
    ci = [100 * np.array(groups[p, m, f]["success"]["ci95"]) for (m, f) in order for p in ("optimal", "robust")]
    np.testing.assert_allclose([[-w[0][1], -w[1][1]] for w in whiskers], ci, atol=1e-4)
    assert [tuple(c)[:3] for c in _rgb(colours)] == [PLANNER_COLORS[p] for _ in order for p in ("optimal", "robust")]
    return len(pairs)


def _rgb(packed):
    """Rerun's packed 0xRRGGBBAA colours -> (r, g, b, a)."""
    return [((c >> 24) & 255, (c >> 16) & 255, (c >> 8) & 255, c & 255) for c in packed]


def check_selections(ents, stances, cell):
    """Every robust selection of stances.json is logged with its details' numbers; returns how many."""
    opt = {(s["cave"], s["family"], s["task"]): s["assignment"] for s in stances if s["planner"] == "optimal"}
    n = 0
    for s in stances:
        d = s.get("details") or {}
        if s["planner"] != "robust" or "chosen" not in d:
            continue
        base = f"/robust/{cell}/selection/{s['family']}/cave{s['cave']}/task{s['task']}"
        e = ents[base]["static"]
        assert e["candidates"] == [len(d["metrics"])]
        assert e["chosen"] == [d["chosen"]] and e["trials"] == [d["trials"]]
        assert e["trials_chosen"] == [d["trials_chosen"]] and e["resolved"] == [d["resolved"]]
        assert e["estimate"] == [pytest.approx(d["estimate"], abs=1e-15)]
        assert e["ci_low"] == [pytest.approx(d["ci"][0], abs=1e-15)]
        assert e["ci_high"] == [pytest.approx(d["ci"][1], abs=1e-15)]
        assert e["confidence"] == [pytest.approx(d["confidence"])]
        if d["spearman"] is None:
            assert math.isnan(e["spearman"][0])
        else:
            assert e["spearman"] == [pytest.approx(d["spearman"], abs=1e-15)]
        np.testing.assert_allclose(e["metrics"], [np.nan if m is None else m for m in d["metrics"]], rtol=1e-15)
        assert e["successes"] == d["successes"] and e["trials_per_candidate"] == d["trials_per_candidate"]
        assert e["assignment"] == s["assignment"]
        key = (s["cave"], s["family"], s["task"])
        assert e["same_as_optimal"] == [-1 if key not in opt else int(opt[key] == s["assignment"])]
        rate = np.array(d["successes"]) / np.array(d["trials_per_candidate"])
        bars = ents[f"{base}/by_rank"]["static"]
        np.testing.assert_allclose(bars["BarChart:values"][0]["buffer"], 100 * rate, rtol=1e-12)
        pts = np.asarray(ents[f"{base}/metric_vs_success/points"]["static"]["Points2D:positions"])
        np.testing.assert_allclose(-pts[:, 1], 100 * rate, atol=1e-4)
        m = np.array(d["metrics"], float)
        if np.ptp(m) > 0:
            np.testing.assert_allclose(pts[:, 0], 100 * (m - m.min()) / np.ptp(m), atol=1e-4)
        colours = _rgb(ents[f"{base}/metric_vs_success/points"]["static"]["Points2D:colors"])
        assert tuple(colours[d["chosen"]][:3]) == PLANNER_COLORS["robust"]
        n += 1
    return n


@pytest.fixture(scope="module")
def robust_run(tmp_path_factory):
    path = str(tmp_path_factory.mktemp("dash-robust") / "run")
    write_synthetic_run(path, n_trials=2000, sweep_sites=(12,), planners=("optimal", "robust"), seed=4)
    rrd = build_dashboard(path)
    return path, rrd, read_rrd(rrd)


def test_side_by_side_equals_summary(robust_run):
    path, rrd, ents = robust_run
    (cell,) = read_json(os.path.join(path, "summary.json"))["cells"]
    assert check_comparison(ents, cell, "cell-0000") == 4  # 2 morphologies x 2 families


def test_selections_equal_stances(robust_run):
    path, _, ents = robust_run
    stances = read_json(os.path.join(path, "cells", "cell-0000", "stances.json"))
    assert check_selections(ents, stances, "cell-0000") == 4  # 2 caves x 2 families
    # the synthetic robust stance differs from the optimal one: the text says so
    text = ents["/robust/cell-0000/doc"]["static"]["TextDocument:text"][0]
    assert "| 0 | 0 | 6 |" in text and "| no |" in text


def test_doc_table_rates(robust_run):
    path, _, ents = robust_run
    (cell,) = read_json(os.path.join(path, "summary.json"))["cells"]
    text = ents["/robust/cell-0000/doc"]["static"]["TextDocument:text"][0]
    g = _groups(cell)
    for m in ("cable", "boom"):
        for f in ("single_pose", "pick_and_place"):
            o, r = g["optimal", m, f]["success"], g["robust", m, f]["success"]
            row = (f"| {m} | {f} | {g['optimal', m, f]['n_evaluated']} / {g['robust', m, f]['n_evaluated']} | "
                   f"{100 * o['rate']:.1f} [{100 * o['ci95'][0]:.1f}, {100 * o['ci95'][1]:.1f}] | "
                   f"{100 * r['rate']:.1f} [{100 * r['ci95'][0]:.1f}, {100 * r['ci95'][1]:.1f}] | "
                   f"{100 * (r['rate'] - o['rate']):+.1f} |")
            assert row in text, row


def test_both_stances_drawn_in_the_cave(robust_run):
    from rbmc.config.schema import Config
    from rbmc.scenario import build_caves

    path, rrd, ents = robust_run
    cdir = os.path.join(path, "cells", "cell-0000")
    cave = build_caves(Config.model_validate(read_json(os.path.join(cdir, "config.json"))))[0]
    for s in read_json(os.path.join(cdir, "stances.json")):
        if s["cave"] != 0:
            continue
        e = ents[f"/caves/cell-0000/cave0/stances/{s['family']}/task0/{s['planner']}"]["static"]
        ends = np.asarray(e["LineStrips3D:strips"], float)[:, 1]
        np.testing.assert_allclose(ends, cave.positions[s["assignment"]], atol=1e-5)
        assert {tuple(c[:3]) for c in _rgb(e["LineStrips3D:colors"])} == {PLANNER_COLORS[s["planner"]]}
    assert PLANNER_COLORS["robust"] not in (PLANNER_COLORS["optimal"], PLANNER_COLORS["naive"])


def test_robust_tab_in_blueprint(robust_run, tmp_path):
    path, rrd, _ = robust_run
    names, classes = blueprint_names(rrd)
    assert "Robust" in blueprint_tabs(rrd)
    assert {"success: optimal vs robust cell-0000", "robust selection cell-0000",
            "cave0 hold task0: optimal (blue) vs robust (magenta)",
            "cave0 pick&place task0: optimal (blue) vs robust (magenta)",
            "metric vs selection success cave0 hold task0", "metric vs selection success cave1 pick&place task0",
            "metric vs selection success"} <= names
    # one scatter view per selection (2 caves x 2 families), none twice
    # 2D views: failure chart, trial sample (other tabs), comparison chart + 4 scatters
    assert sum(c == "2D" for c in classes) == 2 + 1 + 4
    assert tab_entity_counts(rrd)["Robust"] > 0
    assert build_dashboard(path, str(tmp_path / "r.rrd"), active_tab="Robust")


def test_no_comparison_without_both_planners(tmp_path):
    from rbmc.dash.build import TABS

    for planners in (("naive", "optimal"), ("naive", "robust")):
        path = write_synthetic_run(str(tmp_path / "-".join(planners)), n_trials=800, sweep_sites=(10,),
                                   planners=planners, seed=1)
        rrd = build_dashboard(path)
        ents = read_rrd(rrd)
        assert not any(e.startswith("/robust") for e in ents), planners
        assert "Robust" not in blueprint_tabs(rrd)
        assert set(tab_entity_counts(rrd)) == set(TABS)
        with pytest.raises(ValueError, match="active_tab"):
            build_dashboard(path, str(tmp_path / "x.rrd"), active_tab="Robust")


# --- a real run with both planners ----------------------------------------------------------------

ROBUST_RUN_TOML = """
name = "dash-robust"
seed = 3
[caves]
count = 1
sites = 10
[tasks]
families = ["single_pose"]
trials = 100
[planning]
planners = ["optimal", "robust"]
time_limit = 60
top_k = 3
robust_first_trials = 32
robust_max_trials = 128
[robot]
morphologies = ["cable"]
[evaluation]
progress = false
"""


@pytest.mark.slow
def test_real_run_side_by_side(tmp_path):
    from scipy.stats import spearmanr

    from rbmc.cli import main
    from rbmc.stats import wilson, z_two_sided

    (tmp_path / "run.toml").write_text(ROBUST_RUN_TOML)
    assert main(["run", str(tmp_path / "run.toml"), "--output", str(tmp_path / "run")]) == 0
    rrd = build_dashboard(str(tmp_path / "run"))
    ents = read_rrd(rrd)
    cdir = os.path.join(tmp_path, "run", "cells", "cell-0000")
    assert check_comparison(ents, read_json(os.path.join(cdir, "summary.json")), "cell-0000") == 1
    stances = read_json(os.path.join(cdir, "stances.json"))
    assert check_selections(ents, stances, "cell-0000") == 1
    # the selection's own numbers against independent recomputations from its per-candidate counts
    (d,) = [s["details"] for s in stances if s["planner"] == "robust"]
    k, n = np.array(d["successes"]), np.array(d["trials_per_candidate"])
    c = d["chosen"]
    assert d["estimate"] == pytest.approx(k[c] / n[c], abs=1e-15)
    np.testing.assert_allclose(d["ci"], wilson(int(k[c]), int(n[c]), z_two_sided(d["confidence"])), atol=1e-12)
    rho = spearmanr(d["metrics"], k / n).statistic
    if d["spearman"] is None:
        assert np.isnan(rho)
    else:
        assert d["spearman"] == pytest.approx(rho, abs=1e-12)
    assert d["trials"] == int(n.sum())
