"""Synthetic run directories in the exact on-disk format of rbmc.mc.run (for tests and the
dashboard benchmark): seeded random records, real stances format, summaries computed by
rbmc.results.summarise, optional rollouts.npz. No evaluation runs."""

from __future__ import annotations

import json
import os

import numpy as np

from rbmc.results import RESULTS_FORMAT, seal_cell, summarise, write_json, write_parquet
from rbmc.vocab import LABELS


def _cell_config(sites: int, caves: int, trials: int, seed: int, planners=("naive", "optimal")) -> dict:
    from rbmc.config.schema import Config

    cfg = Config.model_validate({"name": "synthetic", "seed": seed, "caves": {"count": caves, "sites": sites},
                                 "tasks": {"trials": trials}, "planning": {"planners": list(planners)}})
    return cfg.model_dump(mode="json")


def synthetic_records(n_per_group: int, n_caves: int, n_booms: int, rng: np.random.Generator,
                      physics: bool = False, planners: tuple = ("naive", "optimal")) -> dict[str, np.ndarray]:
    """Records of every (cave, family, planner, morphology) group, task 0, n_per_group trials each."""
    cols = {k: [] for k in ("cave", "task", "planner", "morphology", "family", "trial")}
    outs = []
    for ci in range(n_caves):
        for fa in range(2):
            for pl in (LABELS["planner"].index(p) for p in planners):
                for mo in range(2):
                    p = rng.dirichlet([4.0, 1.0 + pl, 1.5 + mo])  # distinct rates per group
                    outs.append(rng.choice(3, size=n_per_group, p=p))
                    for k, v in zip(("cave", "task", "planner", "morphology", "family"), (ci, 0, pl, mo, fa)):
                        cols[k].append(np.full(n_per_group, v, np.int32))
                    cols["trial"].append(np.arange(n_per_group, dtype=np.int32))
    rec = {k: np.concatenate(v) for k, v in cols.items()}
    outcome = np.concatenate(outs).astype(np.int8)
    n = outcome.size
    rec["outcome"] = outcome
    rec["failed_step"] = np.where(outcome == 0, -1, rng.integers(0, 4, n)).astype(np.int8)
    rec["failed_boom"] = np.where(outcome == 2, rng.integers(0, n_booms, n), -1).astype(np.int8)
    rec["margin"] = np.where(outcome == 1, rng.normal(-2, 1, n), rng.gamma(2.0, 3.0, n))
    rec["log_p"] = np.log(rng.uniform(0.05, 1.0, n))
    rec["p_success"] = np.exp(rec["log_p"])
    rec["tension"] = rng.uniform(0, 30, (n, n_booms))
    rec["tension_status"] = np.zeros(n, np.int8)
    if physics:
        rec["physics_outcome"] = np.where(outcome == 0, rng.integers(0, 4, n), -1).astype(np.int8)
    return rec


def write_synthetic_run(path: str, *, n_trials: int = 4000, sweep_sites: tuple = (10, 12), n_caves: int = 2,
                        seed: int = 0, physics: bool = False, rollouts: bool = False,
                        planners: tuple = ("naive", "optimal")) -> str:
    """A run directory with one cell per value of the sweep axis ``caves.sites``, about n_trials
    records per cell (n_caves x 2 families x 2 planners x 2 morphologies groups). Returns path.

    planners: the two planners of the run; a "robust" one gets stances with a selection's
    ``details`` (rbmc.mc.robust.plan_robust's keys, seeded random numbers)."""
    rng = np.random.default_rng(seed)
    n_booms = 8
    n_groups = n_caves * 8
    per = max(1, n_trials // n_groups)
    cells = []
    for i, sites in enumerate(sweep_sites):
        name = f"cell-{i:04d}"
        cdir = os.path.join(path, "cells", name)
        cfg = _cell_config(sites, n_caves, per, seed, planners)
        write_json(os.path.join(cdir, "config.json"), cfg)
        stances = []
        for ci in range(n_caves):
            for fam in LABELS["family"]:
                for pl in planners:
                    a = rng.choice(sites, size=n_booms, replace=False)
                    stances.append({"cave": ci, "family": fam, "task": 0, "planner": pl, "assignment": a.tolist(),
                                    "metric": float(rng.uniform(1, 30)), "status": "optimal" if pl == "optimal"
                                    else "feasible", "gap": 0.0, "upper": [30.0] * n_booms})
                    if pl == "robust":
                        stances[-1]["details"] = synthetic_selection(rng, stances[-2] if len(stances) > 1 and
                                                                     stances[-2]["planner"] == "optimal" else None,
                                                                     stances[-1], sites)
        write_json(os.path.join(cdir, "stances.json"), stances)
        rec = synthetic_records(per, n_caves, n_booms, rng, physics=physics, planners=planners)
        write_parquet(os.path.join(cdir, "records.parquet"), rec,
                      metadata={"rbmc.labels": json.dumps(LABELS), "rbmc.format": str(RESULTS_FORMAT)})
        summary = {"format": RESULTS_FORMAT, "hash": "synthetic", "cell": name, "point": {"caves.sites": sites},
                   "status": "done", "dtype": "float64", "n_trials": int(rec["outcome"].size),
                   "groups": summarise({k: v for k, v in rec.items() if k != "physics_outcome"}, LABELS),
                   "stances": {f"{p}:{'optimal' if p == 'optimal' else 'feasible'}": 2 * n_caves for p in planners}}
        write_json(os.path.join(cdir, "summary.json"), summary)
        seal_cell(cdir, name, "synthetic", ["config.json", "stances.json", "records.parquet", "summary.json"])
        if rollouts:
            write_synthetic_rollouts(cdir, stances, sites, rng)
        cells.append(summary)
    top = {"format": RESULTS_FORMAT, "name": "synthetic", "n_cells": len(cells),
           "sweep": {"caves.sites": list(sweep_sites)} if len(sweep_sites) > 1 else {}, "cells": cells,
           "complete": True}
    write_json(os.path.join(path, "config.json"), _cell_config(sweep_sites[0], n_caves, per, seed, planners))
    write_json(os.path.join(path, "summary.json"), top)
    return path


def synthetic_selection(rng: np.random.Generator, optimal: dict | None, robust: dict, n_sites: int, k: int = 6) -> dict:
    """A robust stance's ``details`` (the keys of rbmc.mc.robust.plan_robust): k candidates with
    falling metrics, the first the optimal stance; the chosen one (the best selection rate, at
    least 1) gets ``robust``'s assignment and metric, which are set here."""
    from rbmc.stats import wilson

    metrics = np.sort(rng.uniform(5, 30, k))[::-1]
    trials = np.where(rng.uniform(size=k) < 0.5, 64, 256).astype(np.int64)
    successes = rng.binomial(trials, rng.uniform(0.4, 0.95, k))
    chosen = 1 + int(np.argmax(successes[1:] / trials[1:]))
    trials[chosen] = 512
    successes[chosen] = rng.binomial(512, 0.97)
    robust["metric"] = float(metrics[chosen])
    if optimal is not None:
        optimal["metric"] = float(metrics[0])
        while robust["assignment"] == optimal["assignment"]:
            robust["assignment"] = rng.choice(n_sites, size=len(robust["assignment"]), replace=False).tolist()
    est = float(successes[chosen] / trials[chosen])
    lo, hi = wilson(int(successes[chosen]), int(trials[chosen]))
    rank = lambda x: np.argsort(np.argsort(x)).astype(float)  # noqa: E731 (no ties: continuous draws)
    rho = float(np.corrcoef(rank(metrics), rank(successes / trials + 1e-9 * np.arange(k)))[0, 1])
    return {"candidates_status": "optimal", "chosen": chosen, "estimate": est, "ci": [float(lo), float(hi)],
            "confidence": 0.95, "trials": int(trials.sum()), "trials_chosen": int(trials[chosen]), "resolved": True,
            "spearman": rho, "metrics": metrics.tolist(),
            "successes": successes.tolist(), "trials_per_candidate": trials.tolist(), "morphologies": ["cable", "boom"],
            "dtype": "float64", "candidates_time_s": 0.1, "selection_time_s": 0.2}


def write_synthetic_rollouts(cell_dir: str, stances: list, n_sites: int, rng: np.random.Generator,
                             per_group: int = 4, steps: int = 50) -> None:
    """Rollouts of every (planner, morphology) on family 0, cave 0: the body
    sways and sinks; some booms detach mid-way (see rbmc.dash.rollouts for the format)."""
    from rbmc.dash.rollouts import write_rollouts
    from rbmc.models import cube_corners

    att = cube_corners(1.0)
    time = np.linspace(0.0, 2.0, steps)
    site_pos = rng.uniform(-8, 8, (n_sites, 3))
    fields = {k: [] for k in ("position", "quat", "sites", "detach_time", "planner", "morphology", "family", "cave",
                              "task", "trial", "outcome", "peak_position_error")}
    for pl in range(2):
        a = np.asarray([s for s in stances if s["cave"] == 0 and s["family"] == "single_pose"
                        and s["planner"] == LABELS["planner"][pl]][0]["assignment"])
        for mo in range(2):
            for r in range(per_group):
                amp = 0.05 * (r + 1)
                pos = np.stack([amp * np.sin(3 * time), np.zeros_like(time), -amp * time], 1)
                ang = amp * time
                quat = np.stack([np.cos(ang / 2), np.zeros_like(ang), np.zeros_like(ang), np.sin(ang / 2)], 1)
                det = np.full(8, np.inf)
                det[: r] = np.linspace(0.5, 1.5, r) if r else det[:0]
                fields["position"].append(pos)
                fields["quat"].append(quat)
                fields["sites"].append(site_pos[a])
                fields["detach_time"].append(det)
                for k, v in (("planner", pl), ("morphology", mo), ("family", 0), ("cave", 0), ("task", 0),
                             ("trial", r), ("outcome", min(r, 3))):
                    fields[k].append(v)
                fields["peak_position_error"].append(float(np.abs(pos).max()))
    write_rollouts(os.path.join(cell_dir, "rollouts.npz"), time=time, attachments=att,
                   **{k: np.asarray(v) for k, v in fields.items()})
