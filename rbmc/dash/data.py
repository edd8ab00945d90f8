"""Reading a run directory and aggregating it for the dashboard (numpy + pyarrow only, no rerun).

Everything here reduces a cell's per-trial records to bounded statistics: per-group rates (taken
from the cell's summary.json, the authority), histograms on common bins, per-site failure counts
and a seeded, bounded sample of trials. The cost is a few vectorised passes over the columns, so a
1e6-trial cell aggregates in well under a second.
"""

from __future__ import annotations

import dataclasses
import json
import os

import numpy as np

from rbmc.errors import InputError
from rbmc.results.io import verify_cell_files
from rbmc.results.summary import wilson
from rbmc.vocab import LABELS, PHYSICS_OUTCOMES, RATED_OUTCOMES, StaticOutcome


COLUMNS = ("outcome", "planner", "morphology", "family", "cave", "task", "failed_boom", "margin", "p_success",
           "tension", "physics_outcome")


@dataclasses.dataclass
class Group:
    """One (planner, morphology, family) group of a cell.

    rates / ci95: outcome name -> rate in [0, 1] (None when nothing was evaluated) and its 95 %
    Wilson interval, from summary.json (static outcomes) or from the records (physics outcomes).
    """

    planner: str
    morphology: str
    family: str
    n_trials: int
    n_evaluated: int
    rates: dict
    ci95: dict
    counts: dict
    physics_n: int = 0
    summary: dict = dataclasses.field(default_factory=dict)

    @property
    def key(self) -> str:
        return f"{self.planner}/{self.morphology}/{self.family}"


@dataclasses.dataclass
class Histogram:
    """Counts on common bins: edges (n_bins + 1,), counts (n_bins,) int."""

    edges: np.ndarray
    counts: np.ndarray

    @property
    def centres(self) -> np.ndarray:
        return 0.5 * (self.edges[1:] + self.edges[:-1])


@dataclasses.dataclass
class Cell:
    """A finished cell: its summary, config dict, stances and aggregated records.

    site_fail / site_use: (n_caves_seen, n_planners, n_sites) int: grasp (stochastic) failures
    attributed to the site by failed_boom, and trials whose stance used the site.
    hist: group key -> {"margin": Histogram, "p_success": Histogram, "tension": [Histogram per boom]}.
    sample: a seeded sample of at most ``max_samples`` trials: dict of 1-D arrays (margin,
    p_success, outcome, group index into ``groups``).
    """

    name: str
    path: str
    point: dict
    summary: dict
    config: dict
    stances: list
    labels: dict
    groups: list
    hist: dict
    site_fail: np.ndarray
    site_use: np.ndarray
    sample: dict
    n_trials: int
    has_physics: bool


@dataclasses.dataclass
class Run:
    name: str
    path: str
    sweep: dict
    cells: list
    summary: dict


def _read_json(path: str):
    with open(path) as f:
        return json.load(f)


def read_records(path: str, columns=COLUMNS) -> tuple[dict[str, np.ndarray], dict]:
    """The given columns of records.parquet (those present) and the labels from its metadata."""
    import pyarrow.parquet as pq

    schema = pq.read_schema(path)
    meta = schema.metadata or {}
    labels = json.loads(meta[b"rbmc.labels"]) if b"rbmc.labels" in meta else None
    present = [c for c in columns if c in schema.names]
    table = pq.read_table(path, columns=present)
    out = {}
    for name in present:
        col = table.column(name).combine_chunks()
        if hasattr(col.type, "list_size"):
            out[name] = col.flatten().to_numpy(zero_copy_only=False).reshape(len(col), col.type.list_size)
        else:
            out[name] = col.to_numpy(zero_copy_only=False)
    return out, labels


def load_run(run_dir: str, *, bins: int = 40, max_samples: int = 2000, seed: int = 0) -> Run:
    """Read a run directory (or one cell directory) and aggregate every finished cell.

    Raises ValueError when ``run_dir`` holds neither summary.json + cells/ nor a finished cell.
    """
    run_dir = os.path.abspath(run_dir)
    if not os.path.isdir(run_dir):
        raise InputError(f"run_dir: {run_dir!r} is not a directory")
    top_path = os.path.join(run_dir, "summary.json")
    if os.path.isdir(os.path.join(run_dir, "cells")) and os.path.exists(top_path):
        top = _read_json(top_path)
        cells_of = top.get("cells") if isinstance(top, dict) else None
        if not isinstance(cells_of, list) or not all(isinstance(c, dict) and _plain_name(c.get("cell"))
                                                     for c in cells_of):
            raise InputError(f"{top_path}: not a run summary (expected a list of cells with plain names)")
        entries = [(c["cell"], os.path.join(run_dir, "cells", c["cell"]), c) for c in cells_of]
        name = top.get("name", os.path.basename(run_dir))
        sweep = top.get("sweep", {}) or {}
    elif os.path.exists(os.path.join(run_dir, "records.parquet")) and os.path.exists(top_path):
        summ = _read_json(top_path)
        entries = [(summ.get("cell", os.path.basename(run_dir)), run_dir, summ)]
        top = {"name": summ.get("cell"), "cells": [summ], "sweep": {}}
        name, sweep = os.path.basename(run_dir), {}
    else:
        raise InputError(f"run_dir: {run_dir!r} holds no run (expected summary.json and cells/, or a cell's "
                         "summary.json and records.parquet)")
    cells = []
    for i, (cell, path, summ) in enumerate(entries):
        if summ.get("status") != "done" or not os.path.exists(os.path.join(path, "records.parquet")):
            continue
        cells.append(load_cell(path, summ, bins=bins, max_samples=max_samples, seed=seed + i))
    if not cells:
        raise InputError(f"run_dir: {run_dir!r} has no finished cell (status 'done' with records.parquet)")
    return Run(name=name, path=run_dir, sweep=sweep, cells=cells, summary=top)


def _plain_name(name) -> bool:
    return isinstance(name, str) and name not in ("", ".", "..") and os.sep not in name and "/" not in name


def _edges(x: np.ndarray, bins: int) -> np.ndarray:
    x = x[np.isfinite(x)]
    if x.size == 0:
        return np.linspace(0.0, 1.0, bins + 1)
    lo, hi = float(x.min()), float(x.max())
    if hi - lo < 1e-12:
        lo, hi = lo - 0.5, hi + 0.5
    return np.linspace(lo, hi, bins + 1)


def _binned(x: np.ndarray, gidx: np.ndarray, n_groups: int, edges: np.ndarray, keep: np.ndarray) -> np.ndarray:
    """Counts (n_groups, n_bins) of x on edges, for rows where keep & finite."""
    nb = edges.size - 1
    ok = keep & np.isfinite(x)
    b = np.clip(np.searchsorted(edges, x[ok], side="right") - 1, 0, nb - 1)
    return np.bincount(gidx[ok] * nb + b, minlength=n_groups * nb).reshape(n_groups, nb)


def load_cell(path: str, summ: dict | None = None, *, bins: int = 40, max_samples: int = 2000, seed: int = 0) -> Cell:
    """Aggregate one finished cell directory (see rbmc.mc.run for its files). Every file of the
    cell is first checked against its seal (checksums.json): a damaged, edited or swapped file
    raises ValueError naming it. The cell's own (verified) summary.json is the authority; ``summ``
    (its entry in the run's summary) is only used to skip cells that are not done."""
    verify_cell_files(path)
    summ = _read_json(os.path.join(path, "summary.json"))
    config = _read_json(os.path.join(path, "config.json")) if os.path.exists(os.path.join(path, "config.json")) else {}
    stances_path = os.path.join(path, "stances.json")
    stances = _read_json(stances_path) if os.path.exists(stances_path) else []
    rec, labels = read_records(os.path.join(path, "records.parquet"))
    if labels is None:  # older files without metadata
        labels = LABELS
    n = int(rec["outcome"].size)
    lp, lm, lf = (len(labels[k]) for k in ("planner", "morphology", "family"))
    code = (rec["planner"].astype(np.int64) * lm + rec["morphology"]) * lf + rec["family"]
    present = np.unique(code)
    gidx = np.searchsorted(present, code)
    by_key = {(g["planner"], g["morphology"], g["family"]): g for g in summ.get("groups", [])}
    phys = rec.get("physics_outcome")
    has_physics = phys is not None and bool(np.any(phys >= 0))
    groups = []
    for c in present:
        c = int(c)
        pl, mo, fa = labels["planner"][c // (lm * lf)], labels["morphology"][(c // lf) % lm], labels["family"][c % lf]
        g = by_key.get((pl, mo, fa))
        if g is None:  # records without a summary entry (not expected): recompute, hide nothing
            from rbmc.results.summary import rates as outcome_rates

            g = {"planner": pl, "morphology": mo, "family": fa, **outcome_rates(rec["outcome"][code == c])}
        rates = {o: g[o]["rate"] for o in RATED_OUTCOMES}
        ci95 = {o: tuple(g[o]["ci95"]) for o in RATED_OUTCOMES}
        counts = {o: int(g[o]["count"]) for o in RATED_OUTCOMES}
        groups.append(Group(pl, mo, fa, int(g["n_trials"]), int(g["n_evaluated"]), rates, ci95, counts, summary=g))
    if has_physics:
        k = np.bincount(gidx * 4 + np.clip(phys, 0, 3), weights=(phys >= 0), minlength=len(present) * 4)
        k = k.reshape(len(present), 4).astype(np.int64)
        for gi, grp in enumerate(groups):
            nph = int(k[gi].sum())
            grp.physics_n = nph
            for j, name in enumerate(PHYSICS_OUTCOMES):
                grp.rates[name] = (k[gi, j] / nph) if nph else None
                grp.ci95[name] = tuple(wilson(int(k[gi, j]), nph))
                grp.counts[name] = int(k[gi, j])

    ng = len(present)
    evaluated = rec["outcome"] != StaticOutcome.NOT_EVALUATED
    geo_ok = (rec["outcome"] == StaticOutcome.SUCCESS) | (rec["outcome"] == StaticOutcome.STOCHASTIC_FAILURE)
    hist = {g.key: {} for g in groups}
    for name, keep in (("margin", evaluated), ("p_success", geo_ok)):
        x = np.asarray(rec[name], float)
        edges = _edges(x[keep], bins) if name == "margin" else np.linspace(0.0, 1.0, bins + 1)
        counts = _binned(x, gidx, ng, edges, keep)
        for gi, g in enumerate(groups):
            hist[g.key][name] = Histogram(edges, counts[gi])
    tension = np.asarray(rec["tension"], float)
    if tension.ndim == 1:
        tension = tension[:, None]
    t_edges = _edges(tension[geo_ok].ravel(), bins)
    for g in groups:
        hist[g.key]["tension"] = []
    for b in range(tension.shape[1]):
        counts = _binned(tension[:, b], gidx, ng, t_edges, geo_ok)
        for gi, g in enumerate(groups):
            hist[g.key]["tension"].append(Histogram(t_edges, counts[gi]))

    site_fail, site_use = _site_counts(rec, stances, labels, config)
    rng = np.random.default_rng(seed)
    pick = np.sort(rng.choice(n, size=min(n, max_samples), replace=False)) if n else np.zeros(0, int)
    sample = {"margin": np.asarray(rec["margin"], float)[pick], "p_success": np.asarray(rec["p_success"], float)[pick],
              "outcome": np.asarray(rec["outcome"])[pick].astype(np.int64), "group": gidx[pick]}
    name = summ.get("cell", os.path.basename(path))
    return Cell(name=name, path=path, point=summ.get("point", {}) or {}, summary=summ, config=config,
                stances=stances, labels=labels, groups=groups, hist=hist, site_fail=site_fail, site_use=site_use,
                sample=sample, n_trials=n, has_physics=has_physics)


def _site_counts(rec, stances, labels, config) -> tuple[np.ndarray, np.ndarray]:
    """(n_caves, n_planners, n_sites) grasp failures and uses per site (see Cell)."""
    n_caves = int(rec["cave"].max()) + 1 if rec["cave"].size else 0
    n_sites = int((config.get("caves") or {}).get("sites", 0))
    ok = [s for s in stances if s.get("assignment") and min(s["assignment"]) >= 0]
    if ok:
        n_sites = max(n_sites, max(max(s["assignment"]) for s in ok) + 1)
        n_caves = max(n_caves, max(int(s["cave"]) for s in stances) + 1)
    lp, lf = len(labels["planner"]), len(labels["family"])
    n_tasks = max([int(rec["task"].max()) + 1 if rec["task"].size else 1] + [int(s["task"]) + 1 for s in stances])
    n_booms = max([len(s["assignment"]) for s in ok], default=1)
    fail = np.zeros((n_caves, lp, max(n_sites, 1)), np.int64)
    use = np.zeros_like(fail)
    if not ok or n_caves == 0:
        return fail, use
    table = np.full((n_caves, lf, n_tasks, lp, n_booms), -1, np.int64)
    for s in ok:
        if s["planner"] in labels["planner"] and s["family"] in labels["family"]:
            table[int(s["cave"]), labels["family"].index(s["family"]), int(s["task"]),
                  labels["planner"].index(s["planner"]), : len(s["assignment"])] = s["assignment"]
    ev = rec["outcome"] != 3
    skey = (((rec["cave"].astype(np.int64) * lf + rec["family"]) * n_tasks + rec["task"]) * lp + rec["planner"])
    n_per_stance = np.bincount(skey[ev], minlength=table[..., 0].size)
    flat = table.reshape(-1, n_booms)
    cave_pl = np.broadcast_to(np.arange(n_caves)[:, None, None, None] * lp + np.arange(lp), table.shape[:-1]).reshape(-1)
    for b in range(n_booms):
        site = flat[:, b]
        m = (site >= 0) & (n_per_stance > 0)
        np.add.at(use.reshape(-1), cave_pl[m] * use.shape[2] + site[m], n_per_stance[m])
    st = (rec["outcome"] == 2) & (rec["failed_boom"] >= 0)
    site = flat[skey[st], rec["failed_boom"][st].astype(np.int64)]
    cp = rec["cave"][st].astype(np.int64) * lp + rec["planner"][st]
    m = site >= 0
    fail = np.bincount(cp[m] * fail.shape[2] + site[m], minlength=fail.size).reshape(fail.shape).astype(np.int64)
    return fail, use


# --- the robust planner against the optimal one -------------------------------------------------

@dataclasses.dataclass
class Selection:
    """The robust planner's choice for one nominal task (cave, family, task) of a cell, from the
    "robust" entry of stances.json (rbmc.mc.robust.plan_robust's ``details``).

    metrics / successes / trials_per_candidate: (K,) per candidate, in the top-K list's order (best
    metric first); chosen: index into them. estimate and ci (lo, hi): the chosen candidate's
    selection success rate and its Wilson interval at ``confidence``, from the selection trials
    (a seed stream disjoint from the evaluation's). spearman: metric-vs-success rank correlation
    over the candidates (None when undefined). same_as_optimal: the chosen assignment equals the
    optimal planner's stance of the same nominal task (None when that stance is missing).
    """

    cave: int
    family: str
    task: int
    assignment: list
    status: str
    chosen: int
    trials: int
    trials_chosen: int
    estimate: float
    ci: tuple
    confidence: float
    spearman: float | None
    resolved: bool
    metrics: np.ndarray
    successes: np.ndarray
    trials_per_candidate: np.ndarray
    same_as_optimal: bool | None

    @property
    def n_candidates(self) -> int:
        return int(self.metrics.size)

    @property
    def rates(self) -> np.ndarray:
        """Selection success rate per candidate (K,), NaN where it got no trial."""
        n = self.trials_per_candidate.astype(float)
        return np.divide(self.successes, n, out=np.full(n.shape, np.nan), where=n > 0)


@dataclasses.dataclass
class Comparison:
    """One (morphology, family) of a cell run with both the optimal and the robust planner: the two
    groups (rates and 95 % CIs from summary.json) and the robust selections of that family (the
    stance, and so its selection, is shared by the morphologies)."""

    morphology: str
    family: str
    optimal: Group
    robust: Group
    selections: list


def robust_selections(stances: list) -> list[Selection]:
    """Every robust stance of stances.json that made a selection (details with "chosen"), in file
    order; robust entries without a stance to choose from are left out."""
    optimal = {(int(s["cave"]), s["family"], int(s["task"])): list(s.get("assignment") or [])
               for s in stances if s.get("planner") == "optimal"}
    out = []
    for s in stances:
        d = s.get("details") or {}
        if s.get("planner") != "robust" or "chosen" not in d:
            continue
        key = (int(s["cave"]), s["family"], int(s["task"]))
        opt = optimal.get(key)
        out.append(Selection(
            cave=key[0], family=key[1], task=key[2], assignment=list(s["assignment"]), status=s.get("status", ""),
            chosen=int(d["chosen"]), trials=int(d["trials"]), trials_chosen=int(d.get("trials_chosen", 0)),
            estimate=float(d["estimate"]), ci=(float(d["ci"][0]), float(d["ci"][1])),
            confidence=float(d.get("confidence", 0.95)), spearman=None if d.get("spearman") is None
            else float(d["spearman"]), resolved=bool(d.get("resolved", False)),
            metrics=np.array([np.nan if m is None else m for m in d["metrics"]], float),
            successes=np.asarray(d["successes"], np.int64), trials_per_candidate=np.asarray(d["trials_per_candidate"],
                                                                                           np.int64),
            same_as_optimal=None if opt is None else opt == list(s["assignment"])))
    return out


def robust_comparison(cell: Cell) -> list[Comparison]:
    """The (morphology, family) cells where both the optimal and the robust planner were
    evaluated, in the order of the cell's groups; [] for a run without both planners."""
    by = {(g.planner, g.morphology, g.family): g for g in cell.groups}
    selections = robust_selections(cell.stances)
    out = []
    for g in cell.groups:
        if g.planner != "optimal" or ("robust", g.morphology, g.family) not in by:
            continue
        out.append(Comparison(g.morphology, g.family, g, by["robust", g.morphology, g.family],
                              [s for s in selections if s.family == g.family]))
    return out
