"""The workspace study of a config (paper Fig. 6): naive vs optimal (and robust) stance, cable vs
boom, over seeded caves and filter variants. Used by ``rbmc workspace CONFIG`` and
experiments/fig6.py.

The config is an rbmc config (``rbmc.config.load_config``, the loader of ``rbmc run``): its
[workspace] section (``rbmc.config.schema.WorkspaceStudy``: grid, variants, cache_dir, samples,
metrics) and its [caves], [robot] and [planning] tables (e.g. configs/paper/fig6.toml). Every value
is validated there, once; this module only reads the validated config.

The task is fixed: hold the body (no object) at the origin, identity orientation, against gravity
(``study_task``). The "robust" planner (``planning.planners``) also reads the task's uncertainty
from [tasks] and the selection's model from [evaluation]. It lives in rbmc.mc, above this layer,
so ``run_study`` takes it as an argument (``robust_planner``); ``rbmc workspace`` and
experiments/fig6.py pass ``rbmc.mc.robust.plan_robust``.
"""

from __future__ import annotations

import math
import os

import numpy as np

from rbmc.config import Config, ConfigError, load_config
from rbmc.config.schema import WorkspaceStudy
from rbmc.models import Task, hold_task
from rbmc.scenario import margin_args, task_uncertainty
from rbmc.workspace.core import WorkspaceOptions, sample_volume, workspace


def load_study(path, overrides: list[str] | None = None) -> Config:
    """Read and validate a workspace-study config (``rbmc.config.load_config``, ``key=value``
    overrides included); a config without a [workspace] section gets its defaults. ConfigError
    (one line naming the key) on bad input."""
    cfg = load_config(path, overrides)
    src = os.fspath(path)
    if cfg.sweep:
        raise ConfigError(f"{src}: sweep: rbmc workspace does not expand sweep axes, got {sorted(cfg.sweep)}")
    if cfg.caves.sites < cfg.robot.n_booms:
        raise ConfigError(f"{src}: caves.sites: {cfg.caves.sites} sites cannot hold robot.n_booms = {cfg.robot.n_booms} "
                         f"booms; allowed range [{cfg.robot.n_booms}, 10000]")
    return cfg if cfg.workspace is not None else cfg.model_copy(update={"workspace": WorkspaceStudy()})


def variant_options(study: WorkspaceStudy) -> list[tuple[str, WorkspaceOptions]]:
    """(name, WorkspaceOptions) of each [[workspace.variants]] entry, in order."""
    return [(v.name, WorkspaceOptions(cone=v.cone, cave=v.cave, max_reach=v.max_reach)) for v in study.variants]


def study_task(cfg: Config, robot) -> Task:
    """The study's nominal task (``rbmc.models.hold_task`` at the origin, identity orientation, no
    object: the task Fig. 6 has always used) with the uncertainty ``rbmc.scenario.build_tasks``
    gives every task of the same config (``rbmc.scenario.task_uncertainty``). Only the robust
    planner reads the uncertainty: the stance-plan inputs (poses, wrenches, task polytope with sigma = 1 and no orientation heuristic)
    are those of ``hold_task(robot)``, so the naive and optimal plans and their cache keys are
    unchanged by [tasks]."""
    return hold_task(robot, **task_uncertainty(cfg))


def _robust_record(plan) -> dict:
    """What a plans record carries of a robust plan's selection (``rbmc.mc.robust`` details)."""
    d = plan.details or {}
    keys = ("candidates_status", "chosen", "estimate", "ci", "trials", "trials_chosen", "resolved", "spearman",
            "candidates_time_s", "selection_time_s")
    out = {k: d[k] for k in keys if k in d}
    out["candidates"] = len(plan.candidates or [])
    return out


def stance_metrics(robot, cave, plan, task, names, *, length: float = 1.0) -> dict:
    """The selected quality metrics (rbmc.workspace.quality) of a planned stance at the task's first
    pose, as floats: ball_radius (N, torques / ``length``), task_polytope (the paper's eq. 3),
    ellipsoid (scale of the task-noise ellipsoid diag(sqrt(task.wrench_var))), min_singular_value
    (of the scaled unit wrench matrix)."""
    import jax.numpy as jnp

    from rbmc.wrench import unit_wrenches
    from rbmc.workspace import quality
    from rbmc.workspace.core import stance_arrays

    att, _, _, sites, upper, *_ = stance_arrays(robot, cave, plan.assignment, upper=plan.upper)
    dt = att.dtype
    g, _, _ = unit_wrenches(att, sites, jnp.asarray(task.positions[0], dt), jnp.asarray(task.quats[0], dt))
    gen, w, s = g * upper[None, :], jnp.asarray(task.wrenches[0], dt), robot.total_shoulder()
    fns = {"ball_radius": lambda: quality.ball_radius(gen, w, shoulder=s, length=length),
           "task_polytope": lambda: quality.task_polytope_metric(gen, w, jnp.asarray(task.directions, dt), shoulder=s),
           "ellipsoid": lambda: quality.ellipsoid_scale(gen, w, jnp.diag(jnp.sqrt(jnp.asarray(task.wrench_var, dt))),
                                                        shoulder=s),
           "min_singular_value": lambda: quality.min_singular_value(g, length=length)}
    return {n: float(fns[n]()) for n in names}


def _finite(x):
    return x if math.isfinite(x) else None


def run_study(cfg: Config, *, log=print, robust_planner=None) -> dict:
    """Plan the stances and compute every workspace of a validated config (``load_study``).
    Returns a JSON-ready dict with one record per (cave, planner, morphology, variant) and the mean
    volumes / ratios per variant (plus "metrics" records when workspace.metrics selects any), and
    the boolean grids of cave 0 (key "grids", numpy, not JSON) for plotting.

    Planners: "naive" and "optimal" by ``plan_stance`` (optimal with the [planning] constraint
    options, as ``rbmc run``); "robust" by ``robust_planner(cfg, robot, cave, task, cave_index,
    family, task_index, cache_dir) -> StancePlan`` (the signature of rbmc.mc.robust.plan_robust),
    called with the cable robot, ``study_task``, the cave's index in the study (0, 1, ...: the
    index ``rbmc run`` gives cave ``caves.seed + i``), family "single_pose" and task 0, so its
    selection trials are seeded by (seed, cave index, family, 0). ConfigError when "robust" is
    planned and no robust_planner is given."""
    from rbmc.scenario import build_caves, build_robot
    from rbmc.plan.stance import plan_stance

    ws, p = cfg.workspace or WorkspaceStudy(), cfg.planning
    base = build_robot(cfg, "cable")
    cache = os.path.expanduser(ws.cache_dir) if ws.cache_dir and p.cache else None
    limits, spacing = ws.grid.limits, ws.grid.spacing
    variants = variant_options(ws)
    first_seed = cfg.seed if cfg.caves.seed is None else cfg.caves.seed
    planners, morphologies = p.planners, cfg.robot.morphologies
    if "robust" in planners and robust_planner is None:
        raise ConfigError("planning.planners: 'robust' needs the robust planner, which this layer cannot import: "
                          "run it by `rbmc workspace` or pass run_study(..., robust_planner=rbmc.mc.robust.plan_robust)")
    args = dict(formulation=p.formulation, quality=p.quality, confidence=p.confidence, solver=p.solver,
                time_limit=p.time_limit)
    records, plans, grids, metrics = [], [], {}, []
    t_ws = 0.0
    for ci, cave in enumerate(build_caves(cfg)):
        seed = first_seed + ci
        task = hold_task(base)  # the metrics' task (fixed wrench noise); plans are the same with study_task
        for planner in planners:
            if planner == "robust":
                plan = robust_planner(cfg, base, cave, study_task(cfg, base), ci, "single_pose", 0, cache)
            else:
                extra = margin_args(cfg) if planner == "optimal" else {}
                plan = plan_stance(base, cave, task, planner, cache_dir=cache, **args, **extra)
            plans.append({"cave_seed": seed, "planner": planner, "assignment": [int(a) for a in plan.assignment],
                          "metric": _finite(plan.metric), "status": plan.status, "gap": _finite(plan.gap),
                          "solve_time_s": plan.solve_time_s, "cached": plan.cached})
            if planner == "robust":
                plans[-1]["robust"] = _robust_record(plan)
            log(f"cave seed {seed}: {planner} stance {[int(a) for a in plan.assignment]} metric {plan.metric:.3f} ({plan.status})")
            if plan.assignment[0] < 0:
                continue
            for morph in morphologies:
                robot = base.replace(morphology=morph)
                if ws.metrics:
                    m = stance_metrics(robot, cave, plan, task, ws.metrics, length=ws.metric_length)
                    metrics.append({"cave_seed": seed, "planner": planner, "morphology": morph,
                                    **{k: _finite(v) for k, v in m.items()}})
                for vname, opts in variants:
                    w = workspace(robot, cave, plan.assignment, limits=limits, spacing=spacing, upper=plan.upper,
                                  options=opts)
                    t_ws += w.seconds
                    v = w.volume
                    rec = {"cave_seed": seed, "planner": planner, "morphology": morph, "variant": vname,
                           "volume_m3": v["volume"], "volume_error_m3": v["error"], "points": v["count"],
                           "touches_grid_edge": v["touches_grid_edge"],
                           "wrench_points": int(w.checks.wrench_ok.sum()),
                           "undecided": int(w.checks.undecided.sum()),
                           "degenerate": int(w.checks.degenerate.sum()), "seconds": w.seconds}
                    if ws.samples:
                        mc = sample_volume(robot, cave, plan.assignment, limits=limits, n_samples=ws.samples,
                                           seed=seed, upper=plan.upper, options=opts)
                        rec.update(sampled_volume_m3=mc["volume"], sampled_stderr_m3=mc["stderr"])
                    records.append(rec)
                    if ci == 0:
                        grids[(planner, morph, vname)] = (w.points, w.feasible)
    summary = {vname: _summary(records, vname, planners, morphologies) for vname, _ in variants}
    out = {"plans": plans, "records": records, "summary": summary, "workspace_seconds_total": t_ws}
    if ws.metrics:
        out["metrics"] = metrics
    return {**out, "grids": grids}


def _summary(records: list[dict], vname: str, planners, morphologies) -> dict:
    """Mean / stdev volume per planner_morphology of one variant, and the optimal/naive,
    robust/naive and boom/cable ratios where both sides were computed."""
    s = {}
    for planner in planners:
        for morph in morphologies:
            vols = [r["volume_m3"] for r in records if r["variant"] == vname and r["planner"] == planner and r["morphology"] == morph]
            s[f"{planner}_{morph}"] = {"mean_m3": float(np.mean(vols)) if vols else None,
                                       "std_m3": float(np.std(vols)) if vols else None,
                                       "per_cave_m3": vols}
    ratios = {}
    for other in ("optimal", "robust"):
        for morph in morphologies if {"naive", other} <= set(planners) else ():
            pairs = [(a["volume_m3"], b["volume_m3"]) for a in records for b in records
                     if a["variant"] == b["variant"] == vname and a["morphology"] == b["morphology"] == morph
                     and a["cave_seed"] == b["cave_seed"] and a["planner"] == other and b["planner"] == "naive"]
            per = [o / n if n > 0 else None for o, n in pairs]
            ratios[f"{other}_over_naive_{morph}"] = {
                "ratio_of_means": (s[f"{other}_{morph}"]["mean_m3"] / s[f"naive_{morph}"]["mean_m3"])
                if s[f"naive_{morph}"]["mean_m3"] else None,
                "per_cave": per}
    for planner in planners if {"cable", "boom"} <= set(morphologies) else ():
        c, b = s[f"{planner}_cable"]["mean_m3"], s[f"{planner}_boom"]["mean_m3"]
        ratios[f"boom_over_cable_{planner}"] = b / c if c else None
    return {"volumes": s, "ratios": ratios}


def format_table(result: dict) -> str:
    """Mean volumes per variant, planner and morphology, and the opt/naive (robust/naive) ratios."""
    first = next(iter(result["summary"].values()))["volumes"]
    planners = list(dict.fromkeys(k.split("_")[0] for k in first))
    morphs = list(dict.fromkeys(k.split("_")[1] for k in first))
    lines = [f"{'variant':<8} {'planner':<8} " + " ".join(f"{m + ' m^3':>12}" for m in morphs)]
    fmt = lambda x: f"{x['mean_m3']:7.0f} ±{x['std_m3']:4.0f}" if x["mean_m3"] is not None else "      -"  # noqa: E731
    for vname, s in result["summary"].items():
        for planner in planners:
            lines.append(f"{vname:<8} {planner:<8} " + " ".join(f"{fmt(s['volumes'][f'{planner}_{m}']):>12}" for m in morphs))
        r = s["ratios"]
        for other, label in (("optimal", "opt/naive"), ("robust", "rob/naive")):
            if all(f"{other}_over_naive_{m}" in r for m in morphs):
                cells = [r[f"{other}_over_naive_{m}"]["ratio_of_means"] for m in morphs]
                lines.append(f"{vname:<8} {label:<8} " + " ".join(f"{x if x is None else round(x, 2)!s:>12}" for x in cells))
    return "\n".join(lines)
