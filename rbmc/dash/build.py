"""Logging an aggregated run (rbmc.dash.data) into a Rerun recording with a blueprint.

Entity layout (static unless noted; <cell> = cell-0000, <group> = <planner>/<morphology>/<family>):

    overview                                   TextDocument: run, cells, table of rates with ci95
    failures/<cell>/<group>                    BarChart: rates in %, bars in the order of
                                               ``outcomes`` (success, geometric, stochastic
                                               [, held, recovered, unsettled, lost]) plus
                                               AnyValues: outcomes, rates, ci95_low, ci95_high,
                                               counts, n_evaluated, n_physics
    failures/<cell>/chart/{bars,ci95,labels}   Spatial2D chart of the same: Boxes2D bars (height
                                               = rate %, y up is -y), LineStrips2D 95 % whiskers
    sweep/<axis>/<outcome>/<group>[/<others>]  Scalars [rate, ci95 low, ci95 high] in %, on the
                                               sequence timeline <axis> (only for sweeps)
    distributions/<cell>/<group>/{margin,p_success}   BarChart histograms (abscissa = bin centres)
    distributions/<cell>/<group>/tension/boom<i>      BarChart histogram of max tension, N
    samples/<cell>                             Points2D: a seeded sample of trials, x = margin (N),
                                               y = -100 p_success, coloured by outcome
    caves/<cell>/cave<k>/wall                  LineStrips3D cylinder wireframe
    caves/<cell>/cave<k>/sites                 Points3D coloured by quality (red 0 -> green 1)
    caves/<cell>/cave<k>/site_failures/<planner>   Points3D at used sites, radius ~ failure rate,
                                               AnyValues site, failures, uses
    caves/<cell>/cave<k>/tasks/<family>/task<t>    Boxes3D at every task pose
    caves/<cell>/cave<k>/stances/<family>/task<t>/<planner>  LineStrips3D booms corner -> site
    rollouts/<cell>/<group>/<best|median|worst>/{body,booms,detached}
                                               animated on the duration timeline ``rollout_time``
    robust/<cell>/...                          the Robust tab (cells run with both the optimal and
                                               the robust planner only): rbmc.dash.robust_view
"""

from __future__ import annotations

import os

import numpy as np

from rbmc.dash import data as dd
from rbmc.dash import rollouts as ro
from rbmc.errors import InputError
from rbmc.vocab import PHYSICS_OUTCOMES, RATED_OUTCOMES, STATIC_OUTCOMES

OUTCOME_COLORS = {"success": (46, 160, 67), "geometric_failure": (214, 39, 40), "stochastic_failure": (255, 127, 14),
                  "held": (31, 119, 180), "recovered": (148, 103, 189), "unsettled": (188, 189, 34),
                  "lost": (90, 90, 90), "not_evaluated": (160, 160, 160)}
PLANNER_COLORS = {"naive": (255, 140, 0), "optimal": (30, 144, 255), "robust": (200, 40, 160)}
SHORT = {"success": "ok", "geometric_failure": "geo", "stochastic_failure": "sto", "held": "held",
         "recovered": "rec", "unsettled": "unset", "lost": "lost"}
BAR = 6.0  # width of one bar of the failure chart, in chart units (height: 1 unit per %)
FAMILY_SHORT = {"single_pose": "hold", "pick_and_place": "pick&place"}


def group_outcomes(cell: dd.Cell) -> list[str]:
    return list(RATED_OUTCOMES) + (list(PHYSICS_OUTCOMES) if cell.has_physics else [])


def quality_colors(q: np.ndarray) -> np.ndarray:
    """Red (0) -> yellow (0.5) -> green (1), uint8 (n, 3)."""
    q = np.clip(np.nan_to_num(np.asarray(q, float), nan=0.0), 0, 1)
    r = np.where(q < 0.5, 1.0, 2 * (1 - q))
    g = np.where(q < 0.5, 2 * q, 1.0)
    return (np.stack([r, g, np.zeros_like(q)], 1) * 220 + 20).astype(np.uint8)


def _pct(x):
    return None if x is None else 100.0 * float(x)


def _fmt_rate(g: dd.Group, o: str) -> str:
    r = g.rates.get(o)
    if r is None:
        return "n/a"
    lo, hi = g.ci95[o]
    return f"{100 * r:.1f} [{100 * lo:.1f}, {100 * hi:.1f}]"


def overview_markdown(run: dd.Run) -> str:
    lines = [f"# rbmc robustness dashboard: {run.name}", "",
             f"Run directory: `{run.path}`; {len(run.cells)} finished cell(s) of "
             f"{run.summary.get('n_cells', len(run.cells))}.", ""]
    if run.sweep:
        lines += ["Sweep: " + ", ".join(f"`{k}` = {v}" for k, v in run.sweep.items()), ""]
    lines += ["Rates in %, 95 % Wilson intervals in brackets; geometric = outside the wrench space (or a cone "
              "violated), stochastic = a planned tension exceeded a sampled grasp strength.", ""]
    for cell in run.cells:
        point = " ".join(f"{k}={v}" for k, v in cell.point.items())
        lines += [f"## {cell.name} {point}".rstrip(), "", f"{cell.n_trials} trials.", ""]
        outs = group_outcomes(cell)
        lines.append("| planner | morphology | family | n | " + " | ".join(o.replace("_failure", "") for o in outs) + " | margin median (N) |")
        lines.append("|---" * (5 + len(outs)) + "|")
        for g in cell.groups:
            med = g.summary.get("margin", {}).get("median")
            lines.append(f"| {g.planner} | {g.morphology} | {g.family} | {g.n_evaluated} | "
                         + " | ".join(_fmt_rate(g, o) for o in outs)
                         + f" | {'n/a' if med is None else f'{med:.2f}'} |")
        st = cell.summary.get("stances")
        if st:
            lines += ["", "Stance plans: " + ", ".join(f"{k} x{v}" for k, v in sorted(st.items()))]
        lines.append("")
    return "\n".join(lines)


def _log_failures(rec, rr, cell: dd.Cell) -> None:
    outs = group_outcomes(cell)
    boxes_min, boxes_size, colors, labels, whiskers = [], [], [], [], []
    glabels, gpos = [], []
    width = len(outs) + 1.5
    for gi, g in enumerate(cell.groups):
        rates = [_pct(g.rates.get(o)) for o in outs]
        lo = [100.0 * g.ci95[o][0] for o in outs]
        hi = [100.0 * g.ci95[o][1] for o in outs]
        vals = np.array([np.nan if r is None else r for r in rates])
        path = f"failures/{cell.name}/{g.key}"
        rec.log(path, rr.BarChart(np.nan_to_num(vals), color=OUTCOME_COLORS["geometric_failure"]), static=True)
        rec.log(path, rr.AnyValues(outcomes=outs, rates=[np.nan if r is None else r / 100 for r in rates],
                                   ci95_low=[x / 100 for x in lo], ci95_high=[x / 100 for x in hi],
                                   counts=[g.counts.get(o, 0) for o in outs], n_evaluated=g.n_evaluated,
                                   n_physics=g.physics_n), static=True)
        x0 = gi * width * BAR
        for j, o in enumerate(outs):
            r = 0.0 if rates[j] is None else rates[j]
            x = x0 + (j + 0.5) * BAR
            boxes_min.append((x - 0.4 * BAR, -r))
            boxes_size.append((0.8 * BAR, r))
            colors.append(OUTCOME_COLORS[o])
            labels.append(f"{SHORT[o]} {r:.1f}%")
            whiskers.append([(x, -lo[j]), (x, -hi[j])])
        glabels.append(f"{g.planner} {g.morphology} {FAMILY_SHORT.get(g.family, g.family)}")
        gpos.append((x0 + len(outs) * BAR / 2, 6.0 if gi % 2 == 0 else 13.0))  # staggered: labels do not collide
    base = f"failures/{cell.name}/chart"
    # bars as thick vertical strokes (2D boxes draw only outlines)
    strokes = [[(m[0] + sz[0] / 2, 0.0), (m[0] + sz[0] / 2, m[1])] for m, sz in zip(boxes_min, boxes_size)]
    rec.log(f"{base}/bars", rr.LineStrips2D(strokes, colors=colors, radii=0.4 * BAR, labels=labels, show_labels=False),
            static=True)
    rec.log(f"{base}/ci95", rr.LineStrips2D(whiskers, colors=[(230, 230, 230)] * len(whiskers), radii=0.35), static=True)
    rec.log(f"{base}/labels", rr.Points2D(gpos, labels=glabels, radii=0.01, colors=[(110, 110, 130)] * len(gpos),
                                          show_labels=True), static=True)
    right = len(cell.groups) * width * BAR
    ys = (0, 25, 50, 75, 100)
    axis = [[(-2, 0), (right, 0)]] + [[(-2, -y), (right, -y)] for y in ys[1:]]
    rec.log(f"{base}/axis", rr.LineStrips2D(axis, colors=[(90, 90, 90)] * len(axis), radii=0.25), static=True)
    rec.log(f"{base}/axis_labels", rr.Points2D([(-6, -y) for y in ys], labels=[f"{y}%" for y in ys], radii=0.01,
                                               show_labels=True), static=True)
    legend = [(right * (0.02 + 0.16 * j), -112) for j in range(len(outs))]
    rec.log(f"{base}/legend", rr.Points2D(legend, colors=[OUTCOME_COLORS[o] for o in outs], radii=2.5,
                                          labels=[o.replace("_", " ") for o in outs], show_labels=True), static=True)


def chart_bounds(cell: dd.Cell) -> tuple[float, float, float, float]:
    """x_range and y_range of the failure chart (for the blueprint's VisualBounds2D)."""
    right = len(cell.groups) * (len(group_outcomes(cell)) + 1.5) * BAR
    return (-12.0, right + 4.0, -120.0, 24.0)


def _axis_sequence(values: list) -> dict:
    """Sequence number per axis value: the value itself for integers, else its index in the axis."""
    if all(isinstance(v, (int, np.integer)) and not isinstance(v, bool) for v in values):
        return {json_key(v): int(v) for v in values}
    return {json_key(v): i for i, v in enumerate(values)}


def json_key(v) -> str:
    import json

    return json.dumps(v, sort_keys=True)


def _safe(v) -> str:
    s = str(v).replace("/", "_").replace(" ", "")
    return "".join(c if c.isalnum() or c in "._-=[],+" else "_" for c in s)


def _log_sweep(rec, rr, run: dd.Run) -> dict:
    """Log rates along each sweep axis; return axis -> list of outcome names logged."""
    axes = {}
    if not run.sweep or len(run.cells) < 2:
        return axes
    for axis, values in run.sweep.items():
        seq = _axis_sequence(list(values))
        outs = []
        for cell in run.cells:
            if axis not in cell.point:
                continue
            others = "/".join(f"{_safe(k)}={_safe(v)}" for k, v in cell.point.items() if k != axis)
            rec.set_time(axis, sequence=seq[json_key(cell.point[axis])])
            for g in cell.groups:
                for o in group_outcomes(cell):
                    if g.rates.get(o) is None:
                        continue
                    path = f"sweep/{axis}/{o}/{g.key}" + (f"/{others}" if others else "")
                    rec.log(path, rr.Scalars([100 * g.rates[o], 100 * g.ci95[o][0], 100 * g.ci95[o][1]]))
                    if o not in outs:
                        outs.append(o)
        rec.reset_time()
        axes[axis] = outs
        # Series styling, static: one named line per component.
        for cell in run.cells:
            others = "/".join(f"{_safe(k)}={_safe(v)}" for k, v in cell.point.items() if k != axis)
            for g in cell.groups:
                for o in outs:
                    path = f"sweep/{axis}/{o}/{g.key}" + (f"/{others}" if others else "")
                    c = PLANNER_COLORS.get(g.planner, (100, 100, 100))
                    light = tuple(int(0.5 * x + 127) for x in c)
                    name = f"{g.planner} {g.morphology} {g.family}"
                    rec.log(path, rr.SeriesLines(colors=[c, light, light], widths=[2.5, 1, 1],
                                                 names=[name, f"{name} ci95 low", f"{name} ci95 high"]), static=True)
                    rec.log(path, rr.SeriesPoints(colors=[c, light, light], marker_sizes=[4, 2, 2]), static=True)
    return axes


def _log_distributions(rec, rr, cell: dd.Cell) -> None:
    for g in cell.groups:
        h = cell.hist[g.key]
        base = f"distributions/{cell.name}/{g.key}"
        rec.log(f"{base}/margin", rr.BarChart(h["margin"].counts, abscissa=h["margin"].centres,
                                             color=(31, 119, 180)), static=True)
        rec.log(f"{base}/p_success", rr.BarChart(h["p_success"].counts, abscissa=h["p_success"].centres,
                                                color=(46, 160, 67)), static=True)
        for b, th in enumerate(h["tension"]):
            rec.log(f"{base}/tension/boom{b}", rr.BarChart(th.counts, abscissa=th.centres, color=(148, 103, 189)),
                    static=True)
    s = cell.sample
    if s["margin"].size:
        ok = np.isfinite(s["margin"]) & np.isfinite(s["p_success"])
        names = STATIC_OUTCOMES
        col = np.array([OUTCOME_COLORS[names[min(int(o), 3)]] for o in s["outcome"][ok]], np.uint8).reshape(-1, 3)
        rec.log(f"samples/{cell.name}", rr.Points2D(np.stack([s["margin"][ok], -100 * s["p_success"][ok]], 1),
                                                    colors=col, radii=0.15), static=True)


def _log_caves(rec, rr, cell: dd.Cell, max_caves: int) -> list[str]:
    from rbmc.dash.scene import cave_scenes

    if not cell.config:
        return []
    paths = []
    for sc in cave_scenes(cell.config, cell.stances, max_caves=max_caves):
        base = f"caves/{cell.name}/cave{sc.index}"
        paths.append(base)
        rec.log(f"{base}/wall", rr.LineStrips3D(sc.wall, colors=[(150, 150, 160)] * len(sc.wall), radii=0.02),
                static=True)
        rec.log(f"{base}/sites", rr.Points3D(sc.sites, colors=quality_colors(sc.quality), radii=0.25,
                                             labels=[f"site {i}: q={q:.2f}" for i, q in enumerate(sc.quality)],
                                             show_labels=False), static=True)
        rec.log(f"{base}/sites", rr.AnyValues(quality=sc.quality), static=True)
        if sc.index < cell.site_fail.shape[0]:
            for pi, planner in enumerate(cell.labels["planner"]):
                fail, use = cell.site_fail[sc.index, pi], cell.site_use[sc.index, pi]
                used = np.flatnonzero(use[: sc.sites.shape[0]] > 0)
                if used.size == 0:
                    continue
                rate = fail[used] / use[used]
                rec.log(f"{base}/site_failures/{planner}",
                        rr.Points3D(sc.sites[used], radii=0.3 + 3.0 * np.sqrt(rate),
                                    colors=[(*OUTCOME_COLORS["stochastic_failure"], 110)] * used.size,
                                    labels=[f"{planner} site {s}: {f}/{u} failed ({100 * f / u:.2f}%)"
                                            for s, f, u in zip(used, fail[used], use[used])], show_labels=False),
                        static=True)
                rec.log(f"{base}/site_failures/{planner}", rr.AnyValues(site=used, failures=fail[used], uses=use[used]),
                        static=True)
        half = sc.body_size / 2
        for family, tasks in sc.tasks.items():
            for ti, (pos, quat) in enumerate(tasks):
                rec.log(f"{base}/tasks/{family}/task{ti}",
                        rr.Boxes3D(centers=pos, half_sizes=[(half, half, half)] * len(pos),
                                   quaternions=[rr.Quaternion(xyzw=(q[1], q[2], q[3], q[0])) for q in quat],
                                   colors=[(80, 80, 80)] * len(pos),
                                   labels=[f"{family} task {ti} pose {p}" for p in range(len(pos))]), static=True)
        for (family, ti, planner), seg in sc.stances.items():
            rec.log(f"{base}/stances/{family}/task{ti}/{planner}",
                    rr.LineStrips3D(seg, colors=[PLANNER_COLORS.get(planner, (0, 0, 0))] * len(seg), radii=0.04,
                                    labels=[f"{planner} boom {b}" for b in range(len(seg))], show_labels=False),
                    static=True)
    return paths


def _log_rollouts(rec, rr, cell: dd.Cell, max_frames: int, replay: bool = False) -> list[str]:
    """Log the representative rollouts of a cell: its rollouts.npz, else (``replay``, physics
    cells) rollouts replayed by rbmc.dash.replay. Returns the logged rollout entity paths."""
    from rbmc.dash.scene import body_points

    r = ro.load_rollouts(cell.path)
    replayed = r is None and replay
    if replayed:
        from rbmc.dash.replay import replay_rollouts

        r = replay_rollouts(cell)
    if r is None:
        return []
    labels = cell.labels
    paths = []
    idx = ro.frames(r["time"], max_frames)
    half = float(np.max(np.abs(r["attachments"]))) if r["attachments"].size else 0.5
    for (pl, mo, fa), rank, i in ro.representatives(r):
        key = f"{labels['planner'][pl]}/{labels['morphology'][mo]}/{labels['family'][fa]}"
        base = f"rollouts/{cell.name}/{key}/{rank}"
        paths.append(base)
        out_name = PHYSICS_OUTCOMES[int(r["outcome"][i])]
        rec.log(base, rr.AnyValues(rollout=i, replayed=replayed, cave=int(r["cave"][i]), task=int(r["task"][i]),
                                   trial=int(r["trial"][i]), outcome=out_name,
                                   peak_position_error=float(r["peak_position_error"][i])), static=True)
        rec.log(f"{base}/sites", rr.Points3D(r["sites"][i], colors=[(120, 120, 120)] * r["sites"].shape[1], radii=0.2),
                static=True)
        detach = r["detach_time"][i]
        corners_all = body_points(r["attachments"], r["position"][i, idx], r["quat"][i, idx])  # (F, n, 3)
        for k, f in enumerate(idx):
            t = float(r["time"][f])
            rec.set_time("rollout_time", duration=t)
            p, q = r["position"][i, f], r["quat"][i, f]
            rec.log(f"{base}/body", rr.Boxes3D(centers=[p], half_sizes=[(half, half, half)],
                                               quaternions=[rr.Quaternion(xyzw=(q[1], q[2], q[3], q[0]))],
                                               colors=[OUTCOME_COLORS[out_name]],
                                               labels=[f"{rank}: {out_name}"]))
            corners = corners_all[k]
            attached = detach > t
            segs = np.stack([corners, r["sites"][i]], 1)
            rec.log(f"{base}/booms", rr.LineStrips3D(segs[attached], radii=0.04,
                                                     colors=[PLANNER_COLORS.get(labels["planner"][pl], (0, 0, 0))]
                                                     * int(attached.sum())))
            rec.log(f"{base}/detached", rr.Points3D(r["sites"][i][~attached], radii=0.35,
                                                    colors=[OUTCOME_COLORS["geometric_failure"]] * int((~attached).sum())))
        rec.reset_time()
    return paths


TABS = ("Failures", "Sweep", "Caves", "Distributions", "Rollouts")
#: The tab of runs with both the optimal and the robust planner (rbmc.dash.robust_view), after Failures.
ROBUST_TAB = "Robust"
ALL_TABS = TABS[:1] + (ROBUST_TAB,) + TABS[1:]


def tab_names(axes: dict, cave_paths: list, rollout_paths: list, robust: bool = False) -> list[str]:
    """The tabs the blueprint shows, in order (Robust, Sweep, Caves and Rollouts only with content)."""
    have = {"Failures": True, ROBUST_TAB: robust, "Sweep": bool(axes), "Caves": bool(cave_paths),
            "Distributions": True, "Rollouts": bool(rollout_paths)}
    return [t for t in ALL_TABS if have[t]]


def _chart_view(rrb, c: dd.Cell):
    x0, x1, y0, y1 = chart_bounds(c)
    return rrb.Spatial2DView(origin=f"failures/{c.name}/chart", visual_bounds=rrb.VisualBounds2D(
        x_range=[x0, x1], y_range=[y0, y1]), name=(f"failure breakdown {c.name} "
                                                   + " ".join(f"{k}={v}" for k, v in c.point.items())).strip())


def blueprint(rrb, run: dd.Run, axes: dict, cave_paths: list, rollout_paths: list, active_tab: str = "Failures",
              variants: list | None = None, robust: list | None = None):
    """The dashboard layout: tabs Failures, Robust (``robust``: the (cell, comparisons) of cells run
    with both the optimal and robust planners), Sweep (sweeps only), Caves, Distributions, Rollouts
    (physics only), ``active_tab`` shown first. With ``variants`` (several runs), the Failures tab
    puts the first cell of each variant side by side above the overview."""
    tabs = []
    first = run.cells[0]
    if variants:
        firsts = [next(c for c in run.cells if c.name.split("/", 1)[0] == v) for v in variants]
        tabs.append(rrb.Vertical(rrb.Horizontal(*[_chart_view(rrb, c) for c in firsts], name="variants"),
                                 rrb.TextDocumentView(origin="overview", name="overview"),
                                 row_shares=[3, 2], name="Failures"))
    else:
        charts = [_chart_view(rrb, c) for c in run.cells[:4]]
        tabs.append(rrb.Horizontal(rrb.TextDocumentView(origin="overview", name="overview"),
                                   rrb.Grid(*charts, name="failure breakdown") if len(charts) > 1 else charts[0],
                                   column_shares=[1, 1], name="Failures"))
    if robust:
        from rbmc.dash.robust_view import views as robust_views

        tabs.append(robust_views(rrb, robust, cave_paths))
    if axes:
        views = []
        for axis, outs in axes.items():
            for o in outs:
                views.append(rrb.TimeSeriesView(origin=f"sweep/{axis}/{o}", name=f"{o} (%) vs {axis}"))
        tabs.append(rrb.Grid(*views, name="Sweep"))
    if cave_paths:
        views = [rrb.Spatial3DView(origin=p, name=p.split("/", 1)[1]) for p in cave_paths[:6]]
        tabs.append(rrb.Grid(*views, name="Caves") if len(views) > 1 else rrb.Vertical(views[0], name="Caves"))
    dist = []
    for g in first.groups[:8]:
        dist.append(rrb.Vertical(
            rrb.BarChartView(origin=f"distributions/{first.name}/{g.key}/margin", name=f"margin (N) {g.key}"),
            rrb.BarChartView(origin=f"distributions/{first.name}/{g.key}/p_success", name=f"P(success) {g.key}"),
            rrb.BarChartView(origin=f"distributions/{first.name}/{g.key}/tension",
                             name=f"max tension per boom (N) {g.key}"),
            name=g.key))
    dist.append(rrb.Spatial2DView(origin=f"samples/{first.name}", name="sample: margin (N) vs -100 P(success)"))
    tabs.append(rrb.Grid(*dist, name="Distributions"))
    if rollout_paths:
        views = [rrb.Spatial3DView(origin=p, name=p.split("/", 2)[2]) for p in rollout_paths[:9]]
        tabs.append(rrb.Vertical(
            rrb.Grid(*views),
            rrb.TextDocumentView(origin="rollouts_doc", name="rollouts"),
            row_shares=[5, 1], name="Rollouts"))
    # time-series views plot against the active timeline: the first sweep axis, else rollout time
    timeline = next(iter(axes), None) or ("rollout_time" if rollout_paths else None)
    if active_tab == "Rollouts":
        timeline = "rollout_time"
    panel = rrb.TimePanel(state="expanded" if timeline else "collapsed", timeline=timeline)
    names = tab_names(axes, cave_paths, rollout_paths, robust=bool(robust))
    if active_tab not in names:
        raise InputError(f"active_tab: must be one of {names} for this run, got {active_tab!r}")
    return rrb.Blueprint(rrb.Tabs(*tabs, active_tab=names.index(active_tab)), panel,
                         rrb.SelectionPanel(state="collapsed"), rrb.BlueprintPanel(state="collapsed"),
                         collapse_panels=False)


def _variant_names(run_dirs: list, names) -> list[str]:
    if names is None:
        names = [os.path.basename(os.path.normpath(d)) for d in run_dirs]
    names = [str(n) for n in names]
    if len(names) != len(run_dirs):
        raise InputError(f"names: {len(names)} names for {len(run_dirs)} run directories")
    for n in names:
        if not n or _safe(n) != n:
            raise InputError(f"names: variant name {n!r} must be non-empty and use only letters, digits and ._-=[],+")
    if len(set(names)) != len(names):
        raise InputError(f"names: variant names must be distinct, got {names} (pass names=...)")
    return names


def load_variants(run_dirs, names=None, **load) -> tuple[dd.Run, list | None]:
    """One run directory -> (its Run, None). Several -> one Run whose cells are named
    ``<variant>/<cell>`` (no sweep tab), and the variant names (default: directory base names)."""
    if isinstance(run_dirs, (str, os.PathLike)):
        return dd.load_run(str(run_dirs), **load), None
    run_dirs = [str(d) for d in run_dirs]
    if not run_dirs:
        raise InputError("run_dir: give at least one run directory")
    if len(run_dirs) == 1:
        return dd.load_run(run_dirs[0], **load), None
    variants = _variant_names(run_dirs, names)
    cells = []
    for v, d in zip(variants, run_dirs):
        r = dd.load_run(d, **load)
        for c in r.cells:
            c.name = f"{v}/{c.name}"
            c.point = {"variant": v, **c.point}
            cells.append(c)
    run = dd.Run(name="+".join(variants), path=os.path.abspath(run_dirs[0]), sweep={}, cells=cells,
                 summary={"n_cells": len(cells), "variants": dict(zip(variants, map(os.path.abspath, run_dirs)))})
    return run, variants


def build(run_dir, out: str | None = None, *, names=None, active_tab: str = "Failures", replay: bool = True,
          max_caves: int = 4, max_frames: int = 240, max_samples: int = 2000, bins: int = 40) -> str:
    """Write the dashboard of ``run_dir`` to ``out`` (default run_dir/dashboard.rrd); return its path.

    run_dir: a run directory, or a list of them (variants side by side; then ``out`` is required
    and ``names`` names the variants, default the directory base names). active_tab: the tab the
    viewer opens on (rbmc.dash.build.ALL_TABS; Robust only for runs with the robust planner). replay: physics cells without rollouts.npz get
    replayed rollouts (rbmc.dash.replay) for the Rollouts tab.
    """
    import rerun as rr
    import rerun.blueprint as rrb

    for name, v, lo in (("max_caves", max_caves, 0), ("max_frames", max_frames, 2), ("max_samples", max_samples, 0),
                        ("bins", bins, 1)):
        if not isinstance(v, (int, np.integer)) or v < lo:
            raise InputError(f"{name}: must be an integer >= {lo}, got {v!r}")
    if active_tab not in ALL_TABS:
        raise InputError(f"active_tab: must be one of {list(ALL_TABS)}, got {active_tab!r}")
    several = not isinstance(run_dir, (str, os.PathLike)) and len(run_dir) > 1
    if several and out is None:
        raise InputError("out: required with several run directories (e.g. --out fig7.rrd)")
    run, variants = load_variants(run_dir, names, bins=bins, max_samples=max_samples)
    out = os.path.abspath(out or os.path.join(run.path, "dashboard.rrd"))
    if not out.endswith(".rrd"):
        raise InputError(f"out: must name a .rrd file, got {out!r}")
    if os.path.isdir(out):
        raise InputError(f"out {out!r}: is a directory, expected a .rrd file path")
    os.makedirs(os.path.dirname(out), exist_ok=True)
    tmp = out + ".tmp"
    with open(tmp, "wb"):  # an unwritable folder fails here, as an OSError naming the file, before any work
        pass
    try:
        _write(rr, rrb, run, variants, tmp, max_caves, max_frames, active_tab, replay)
        os.replace(tmp, out)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return out


def _write(rr, rrb, run, variants, tmp: str, max_caves: int, max_frames: int, active_tab: str, replay: bool) -> None:
    """Record the whole dashboard of ``run`` into the file ``tmp``."""
    rec = rr.RecordingStream("rbmc_dashboard", recording_id=f"rbmc-{run.name}", send_properties=False)
    rec.set_log_time_enabled(False)
    rec.set_log_tick_enabled(False)
    rec.save(tmp)
    try:
        rec.log("overview", rr.TextDocument(overview_markdown(run), media_type="text/markdown"), static=True)
        cave_paths, rollout_paths = [], []
        for cell in run.cells:
            _log_failures(rec, rr, cell)
            _log_distributions(rec, rr, cell)
        axes = _log_sweep(rec, rr, run)
        for cell in run.cells[:4]:
            cave_paths += _log_caves(rec, rr, cell, max_caves)
        from rbmc.dash.robust_view import log_robust

        robust = [(cell, comps) for cell in run.cells if (comps := log_robust(rec, rr, cell, PLANNER_COLORS))]
        for i, cell in enumerate(run.cells):
            rollout_paths += _log_rollouts(rec, rr, cell, max_frames, replay=replay and i == 0)
        if rollout_paths:
            rec.log("rollouts_doc", rr.TextDocument(
                "Representative physics rollouts (best / median / worst peak position error per group); scrub the "
                "`rollout_time` timeline. Red spheres: sites whose grasp failed."
                + (" Replayed: fresh seeded trials of each group's cave-0 task-0 stance (rbmc.dash.replay), not the "
                   "records' trials." if replay and run.cells[0].has_physics and ro.load_rollouts(run.cells[0].path) is None
                   else ""),
                media_type="text/markdown"), static=True)
        rec.send_blueprint(blueprint(rrb, run, axes, cave_paths, rollout_paths, active_tab, variants, robust),
                           make_active=True,
                           make_default=True)
    except BaseException:
        rec.disconnect()
        if os.path.exists(tmp):
            os.remove(tmp)
        raise
    rec.flush()
    rec.disconnect()
