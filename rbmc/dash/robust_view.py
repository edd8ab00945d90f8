"""The Robust tab: the robust stance planner against the optimal one, side by side (only for cells
evaluated with both; rbmc.dash.data.robust_comparison).

Entity layout (static; <cell> as in rbmc.dash.build, <mf> = <morphology>/<family>):

    robust/<cell>/doc                          TextDocument: both planners' success [95 % CI] per
                                               (morphology, family) and every selection's facts
    robust/<cell>/<mf>                         AnyValues: planners ["optimal", "robust"], success,
                                               ci95_low, ci95_high, counts, n_evaluated (in the
                                               planners' order, rates in [0, 1], from
                                               summary.json), difference (robust - optimal)
    robust/<cell>/chart/{bars,ci95,values,labels,axis,axis_labels,legend}
                                               Spatial2D chart: per (morphology, family) an
                                               optimal and a robust bar of success (height =
                                               rate %, y up is -y) with 95 % whiskers
    robust/<cell>/selection/<family>/cave<k>/task<t>
                                               AnyValues of the selection (rbmc.dash.data.Selection):
                                               candidates, chosen, trials, trials_chosen, estimate,
                                               ci_low, ci_high, confidence, spearman (NaN: undefined),
                                               resolved, same_as_optimal (-1 unknown, 0, 1),
                                               assignment, metrics, successes, trials_per_candidate
    robust/<cell>/selection/<family>/cave<k>/task<t>/by_rank
                                               BarChart: selection success % per candidate,
                                               candidates in metric order (best metric first)
    robust/<cell>/selection/<family>/cave<k>/task<t>/metric_vs_success/{points,axis,axis_labels}
                                               Spatial2D scatter: x = metric scaled to [0, 100]
                                               over the candidates (tick labels give the metric),
                                               y = -selection success %; the chosen one in the
                                               robust colour

The robust and optimal stances themselves are the Caves tab's entities
``caves/<cell>/cave<k>/stances/<family>/task<t>/{optimal,robust}``; the Robust tab shows them in
one 3D view per family of the cell's first cave.
"""

from __future__ import annotations

import numpy as np

from rbmc.dash import data as dd

PAIR = ("optimal", "robust")
BAR = 6.0  # bar width, chart units (height: 1 unit per %)
GREY = (150, 150, 150)


def _pct(x) -> float:
    return float("nan") if x is None else 100.0 * float(x)


def _family(f: str) -> str:
    from rbmc.dash.build import FAMILY_SHORT

    return FAMILY_SHORT.get(f, f)


def _rate(g: dd.Group) -> str:
    r = g.rates.get("success")
    if r is None:
        return "n/a"
    lo, hi = g.ci95["success"]
    return f"{100 * r:.1f} [{100 * lo:.1f}, {100 * hi:.1f}]"


def markdown(cell: dd.Cell, comps: list) -> str:
    """The Robust tab's text: the comparison table and one row per selection."""
    lines = [f"# Robust vs optimal: {cell.name}", "",
             "Success in % on the run's evaluation trials, 95 % Wilson intervals in brackets (summary.json). "
             "The robust planner picks, among the optimal planner's top-K stances, the one with the highest "
             "simulated success on selection trials drawn from a seed stream disjoint from the evaluation's.", "",
             "| morphology | family | n | optimal | robust | robust - optimal (pp) |", "|---|---|---|---|---|---|"]
    for c in comps:
        ro, op = c.robust.rates.get("success"), c.optimal.rates.get("success")
        diff = "n/a" if ro is None or op is None else f"{100 * (ro - op):+.1f}"
        lines.append(f"| {c.morphology} | {c.family} | {c.optimal.n_evaluated} / {c.robust.n_evaluated} | "
                     f"{_rate(c.optimal)} | {_rate(c.robust)} | {diff} |")
    seen = []
    for c in comps:
        if c.family in seen:
            continue
        seen.append(c.family)
        lines += ["", f"## Selections, {c.family} (shared by the morphologies: success under all of them)", "",
                  "| cave | task | candidates | chosen (metric rank, 0 = optimal's) | same as optimal | trials "
                  "| chosen's trials | selection estimate [CI] | Spearman metric vs success | resolved |",
                  "|---|---|---|---|---|---|---|---|---|---|"]
        for s in c.selections:
            same = {None: "n/a", True: "yes", False: "no"}[s.same_as_optimal]
            rho = "n/a" if s.spearman is None else f"{s.spearman:+.2f}"
            lines.append(f"| {s.cave} | {s.task} | {s.n_candidates} | {s.chosen} | {same} | {s.trials} | "
                         f"{s.trials_chosen} | {100 * s.estimate:.1f} [{100 * s.ci[0]:.1f}, {100 * s.ci[1]:.1f}] "
                         f"at {100 * s.confidence:g} % | {rho} | {'yes' if s.resolved else 'no'} |")
        if not c.selections:
            lines.append("| (no selection: no candidate stance) |||||||||")
    return "\n".join(lines)


def _log_chart(rec, rr, cell: dd.Cell, comps: list, colors: dict) -> None:
    base = f"robust/{cell.name}/chart"
    strokes, scol, whiskers, vpos, vlab, gpos, glab = [], [], [], [], [], [], []
    width = 3 * BAR
    for i, c in enumerate(comps):
        x0 = i * width
        for j, (planner, g) in enumerate(zip(PAIR, (c.optimal, c.robust))):
            r = _pct(g.rates.get("success"))
            r0 = 0.0 if np.isnan(r) else r
            lo, hi = (100 * v for v in g.ci95["success"])
            x = x0 + (j + 0.5) * BAR
            strokes.append([(x, 0.0), (x, -r0)])
            scol.append(colors[planner])
            whiskers.append([(x, -lo), (x, -hi)])
            vpos.append((x, -hi - 4.0))
            vlab.append("n/a" if np.isnan(r) else f"{r:.1f}%")
        gpos.append((x0 + BAR, 6.0 if i % 2 == 0 else 13.0))
        glab.append(f"{c.morphology} {_family(c.family)}")
    rec.log(f"{base}/bars", rr.LineStrips2D(strokes, colors=scol, radii=0.4 * BAR), static=True)
    rec.log(f"{base}/ci95", rr.LineStrips2D(whiskers, colors=[(230, 230, 230)] * len(whiskers), radii=0.35),
            static=True)
    rec.log(f"{base}/values", rr.Points2D(vpos, labels=vlab, radii=0.01, show_labels=True), static=True)
    rec.log(f"{base}/labels", rr.Points2D(gpos, labels=glab, radii=0.01, colors=[(110, 110, 130)] * len(gpos),
                                          show_labels=True), static=True)
    right = len(comps) * width
    ys = (0, 25, 50, 75, 100)
    axis = [[(-2, -y), (right, -y)] for y in ys]
    rec.log(f"{base}/axis", rr.LineStrips2D(axis, colors=[(90, 90, 90)] * len(axis), radii=0.25), static=True)
    rec.log(f"{base}/axis_labels", rr.Points2D([(-6, -y) for y in ys], labels=[f"{y}%" for y in ys], radii=0.01,
                                               show_labels=True), static=True)
    rec.log(f"{base}/legend", rr.Points2D([(0, -116), (max(right * 0.4, 14), -116)], colors=[colors[p] for p in PAIR],
                                          radii=2.5, labels=[f"{p} success" for p in PAIR], show_labels=True),
            static=True)


def chart_bounds(comps: list) -> tuple[float, float, float, float]:
    """x_range and y_range of the comparison chart (for the blueprint's VisualBounds2D)."""
    return (-12.0, max(len(comps) * 3 * BAR, 24.0) + 4.0, -124.0, 20.0)


def selection_path(cell: dd.Cell, s: dd.Selection) -> str:
    return f"robust/{cell.name}/selection/{s.family}/cave{s.cave}/task{s.task}"


def _log_selection(rec, rr, cell: dd.Cell, s: dd.Selection, colors: dict) -> None:
    path = selection_path(cell, s)
    rec.log(path, rr.AnyValues(
        candidates=s.n_candidates, chosen=s.chosen, trials=s.trials, trials_chosen=s.trials_chosen,
        estimate=s.estimate, ci_low=s.ci[0], ci_high=s.ci[1], confidence=s.confidence,
        spearman=np.nan if s.spearman is None else s.spearman, resolved=s.resolved,
        same_as_optimal=-1 if s.same_as_optimal is None else int(s.same_as_optimal), assignment=s.assignment,
        metrics=s.metrics, successes=s.successes, trials_per_candidate=s.trials_per_candidate), static=True)
    rates = s.rates
    rec.log(f"{path}/by_rank", rr.BarChart(np.nan_to_num(100 * rates), abscissa=np.arange(s.n_candidates, dtype=float),
                                           color=colors["robust"]), static=True)
    m = s.metrics
    finite = np.isfinite(m)
    lo, hi = (float(m[finite].min()), float(m[finite].max())) if finite.any() else (0.0, 1.0)
    x = np.where(finite, 50.0 if hi - lo < 1e-12 else 100 * (m - lo) / max(hi - lo, 1e-12), 0.0)
    y = -100 * np.nan_to_num(rates)
    col = [colors["robust"] if i == s.chosen else colors["optimal"] if i == 0 else GREY for i in range(s.n_candidates)]
    rad = [2.2 if i == s.chosen else 1.4 for i in range(s.n_candidates)]
    lab = [f"#{i}{' chosen' if i == s.chosen else ''}: metric {mi:.4g}, {k}/{n} "
           f"({'n/a' if n == 0 else f'{100 * k / n:.1f}%'})"
           for i, (mi, k, n) in enumerate(zip(m, s.successes, s.trials_per_candidate))]
    base = f"{path}/metric_vs_success"
    rec.log(f"{base}/points", rr.Points2D(np.stack([x, y], 1), colors=col, radii=rad, labels=lab, show_labels=False),
            static=True)
    rec.log(f"{base}/axis", rr.LineStrips2D([[(-4, 0), (104, 0)], [(-4, 0), (-4, -104)]],
                                            colors=[(90, 90, 90)] * 2, radii=0.3), static=True)
    ticks = [(0, 7), (100, 7), (-12, 0), (-12, -50), (-12, -100)]
    rec.log(f"{base}/axis_labels", rr.Points2D(ticks, labels=[f"metric {lo:.4g}", f"metric {hi:.4g}", "0%", "50%",
                                                              "100% success"], radii=0.01, show_labels=True),
            static=True)


def log_robust(rec, rr, cell: dd.Cell, colors: dict) -> list:
    """Log the Robust tab's entities of one cell; return its comparisons ([]: nothing logged)."""
    comps = dd.robust_comparison(cell)
    if not comps:
        return []
    rec.log(f"robust/{cell.name}/doc", rr.TextDocument(markdown(cell, comps), media_type="text/markdown"), static=True)
    for c in comps:
        gs = (c.optimal, c.robust)
        rates = [_pct(g.rates.get("success")) / 100 for g in gs]
        rec.log(f"robust/{cell.name}/{c.morphology}/{c.family}", rr.AnyValues(
            planners=list(PAIR), success=rates, ci95_low=[g.ci95["success"][0] for g in gs],
            ci95_high=[g.ci95["success"][1] for g in gs], counts=[g.counts.get("success", 0) for g in gs],
            n_evaluated=[g.n_evaluated for g in gs], difference=rates[1] - rates[0]), static=True)
    _log_chart(rec, rr, cell, comps, colors)
    for s in {(s.family, s.cave, s.task): s for c in comps for s in c.selections}.values():
        _log_selection(rec, rr, cell, s, colors)
    return comps


def views(rrb, cells_comps: list, cave_paths: list):
    """The Robust tab: comparison charts of the first 4 cells with a comparison and, for the first,
    its text, one 3D view per family of its first cave (walls, sites, task poses, the optimal and
    robust stances of task 0) and the metric-vs-success scatters of its first 4 selections (the
    per-candidate bars ``by_rank`` are logged, not shown)."""
    cell, comps = cells_comps[0]
    charts = []
    for c, cs in cells_comps[:4]:
        x0, x1, y0, y1 = chart_bounds(cs)
        charts.append(rrb.Spatial2DView(origin=f"robust/{c.name}/chart", name=f"success: optimal vs robust {c.name}",
                                        visual_bounds=rrb.VisualBounds2D(x_range=[x0, x1], y_range=[y0, y1])))
    top = [rrb.Grid(*charts) if len(charts) > 1 else charts[0],
           rrb.TextDocumentView(origin=f"robust/{cell.name}/doc", name=f"robust selection {cell.name}")]
    bottom = []
    families = list(dict.fromkeys(c.family for c in comps))
    selections = list({(s.family, s.cave, s.task): s for c in comps for s in c.selections}.values())
    cave = min((s.cave for s in selections), default=0)
    root = f"caves/{cell.name}/cave{cave}"
    if root in cave_paths:
        for f in families:
            contents = [f"+ /{root}/wall", f"+ /{root}/sites", f"+ /{root}/tasks/{f}/task0",
                        f"+ /{root}/stances/{f}/task0/optimal", f"+ /{root}/stances/{f}/task0/robust"]
            bottom.append(rrb.Spatial3DView(origin=root, contents=contents,
                                            name=f"cave{cave} {_family(f)} task0: optimal (blue) vs robust (magenta)"))
    scatters = [rrb.Spatial2DView(origin=f"{selection_path(cell, s)}/metric_vs_success",
                                  name=f"metric vs selection success cave{s.cave} {_family(s.family)} task{s.task}",
                                  visual_bounds=rrb.VisualBounds2D(x_range=[-24, 112], y_range=[-110, 14]))
                for s in selections[:4]]
    if scatters:
        bottom.append(rrb.Grid(*scatters, name="metric vs selection success") if len(scatters) > 1 else scatters[0])
    rows = [rrb.Horizontal(*top, column_shares=[3, 2])]
    if bottom:
        rows.append(rrb.Horizontal(*bottom))
    return rrb.Vertical(*rows, row_shares=[1, 1][: len(rows)], name="Robust")
