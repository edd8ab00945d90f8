"""The failure table reads in full at 80 and 120 columns and in pipes; markdown and CSV carry the
same numbers; the stance footer is in words. The summary is rbmc's own (summarise) on records with
known outcome counts; the expected values are computed here from those counts (intervals by scipy)."""

import csv
import io
import math
import re

import pytest
from rich.console import Console
from scipy.stats import binomtest

from rbmc.commands.summary import FULL, LEGEND, SHORT, print_summary
from summary_fixture import COUNTS, top_summary

TASK = {"single_pose": "hold", "pick_and_place": "pick&place"}


def _pct(x):
    return f"{100 * x:.1f}"


def _expected(key):
    """Display strings of one group computed from its counts: labels, trials, (rate, CI) x 3."""
    n, ev, ok, geo = COUNTS[key]
    rates = []
    for k in (ok, geo, ev - ok - geo):
        ci = binomtest(k, ev).proportion_ci(0.95, method="wilson")
        rates.append((_pct(k / ev), f"{_pct(ci.low)}-{_pct(ci.high)}"))
    cond = _pct((ev - ok - geo) / (ev - geo))
    return rates, cond


def _render(width):
    console = Console(width=width, record=True, file=io.StringIO())
    print_summary(top_summary(), console=console)
    return console.export_text()


@pytest.mark.parametrize("width", [80, 120])
def test_narrow_terminals_show_every_header_and_value(width):
    text = _render(width)
    lines = text.splitlines()
    assert "…" not in text and max(len(x.rstrip()) for x in lines) <= width
    header = next(x for x in lines if x.lstrip().startswith("plan."))
    assert header.split() == list(SHORT)
    for abbr in ("opt. = optimal", "p&p = pick-and-place", "st|f:", "pred:", "geom.:", "stoch.:", "margin:"):
        assert abbr in " ".join(text.split()), abbr  # the legend (rich wraps it; words stay whole)
    for (pl, mo, fa), (n, ev, ok, geo) in COUNTS.items():
        rates, cond = _expected((pl, mo, fa))
        label = [{"optimal": "opt."}.get(pl, pl), mo, {"single_pose": "hold"}.get(fa, "p&p")]
        (i,) = [i for i, x in enumerate(lines) if x.split()[:3] == label]
        row, below = lines[i].split(), lines[i + 1].split()
        assert row[3] == str(ev) and row[4:7] == [r for r, _ in rates] and row[7] == cond
        # the intervals (and "of N" for partly evaluated groups) on the line below
        assert below == ([] if ev == n else ["of", str(n)]) + [ci for _, ci in rates]
        assert math.isfinite(float(row[9]))  # the margin, whole


def test_wide_terminals_and_pipes_get_the_full_layout(capsys):
    for text in (_render(170), None):
        if text is None:  # stdout is not a terminal under pytest: plain text, width-independent
            print_summary(top_summary())
            text = capsys.readouterr().out
            assert "\x1b[" not in text and all(ord(c) < 128 for c in text)
        assert "…" not in text
        for col in FULL:
            assert col in text, col
        for (pl, mo, fa), (n, ev, ok, geo) in COUNTS.items():
            rates, cond = _expected((pl, mo, fa))
            trials = str(ev) if ev == n else f"{ev}/{n}"
            cells = [pl, mo, TASK[fa], trials, *(f"{r} ({ci})" for r, ci in rates), cond]
            assert re.search(r"\s+".join(re.escape(c) for c in cells), text), cells


def test_markdown_table():
    out = io.StringIO()
    print_summary(top_summary(), "markdown", file=out)
    rows = [x for x in out.getvalue().splitlines() if x.startswith("| ")]
    split = lambda r: [c.strip().replace("\\|", "|") for c in re.split(r"(?<!\\)\|", r)[1:-1]]  # noqa: E731
    assert split(rows[0]) == list(FULL) and len(rows) == 1 + len(COUNTS)
    for row in rows[1:]:
        cells = split(row)
        key = (cells[0], cells[1], {v: k for k, v in TASK.items()}[cells[2]])
        rates, cond = _expected(key)
        assert cells[4:8] == [f"{r} ({ci})" for r, ci in rates] + [cond]


def test_csv_reads_back_the_same_numbers():
    out = io.StringIO()
    top = top_summary()
    print_summary(top, "csv", file=out)
    rows = list(csv.DictReader(io.StringIO(out.getvalue())))
    done = [r for r in rows if r["status"] == "done"]
    assert len(done) == len(COUNTS) and [r["status"] for r in rows if r not in done] == ["error"]
    groups = {(g["planner"], g["morphology"], g["family"]): g for g in top["cells"][0]["groups"]}
    for r in done:
        key = (r["planner"], r["morphology"], r["family"])
        n, ev, ok, geo = COUNTS[key]
        g = groups[key]
        assert (int(r["n_trials"]), int(r["n_evaluated"])) == (n, ev)
        assert int(r["success_count"]) == ok and int(r["geometric_count"]) == geo
        assert float(r["success_rate"]) == ok / ev and float(r["geometric_rate"]) == geo / ev
        assert float(r["stochastic_rate"]) == g["stochastic_failure"]["rate"]
        lo, hi = g["success"]["ci95"]
        assert (float(r["success_ci95_lo"]), float(r["success_ci95_hi"])) == (lo, hi)
        ci = binomtest(ok, ev).proportion_ci(0.95, method="wilson")
        assert abs(float(r["success_ci95_lo"]) - ci.low) < 1e-12 and abs(float(r["success_ci95_hi"]) - ci.high) < 1e-12
        assert float(r["margin_median"]) == g["margin"]["median"]
        assert r["tasks.wrench_std"] == "0.5"


def test_stance_footer_in_words():
    text = " ".join(_render(80).split())
    assert "{" not in text and "naive:feasible" not in text
    assert ("stances: 20 naive stances feasible, with no optimality claim (expected: the naive planner never "
            "proves optimality)") in text
    assert "note: 1 optimal stance hit the planning time limit" in text
    assert "note: 2 naive tasks with no stance that can apply the task wrench" in text
    assert "optimal:optimal" not in text and "19" not in text.split("stances:")[1]
