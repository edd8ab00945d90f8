"""The workspace study of a config (paper Fig. 6): naive vs optimal stance, cable vs boom, over
seeded caves and filter variants. Used by ``rbmc workspace CONFIG`` and experiments/fig6.py.

The config is a plain TOML file (configs/paper/fig6.toml) validated here; keys:
caves.count, caves.seed, caves.sites; robot.t_max, robot.cone_half_angle_deg,
robot.shoulder_moment, robot.mass; planner.time_limit, planner.cache_dir; grid.spacing,
grid.limits; [[variants]] name, cone, cave, max_reach.
"""

from __future__ import annotations

import math
import os
import time
import tomllib

import numpy as np

from rbmc._validate import LIMITS, bounded, integer, number, quantity
from rbmc.errors import InputError
from rbmc.models import Robot, hold_task, sample_cave
from rbmc.vocab import MORPHOLOGIES, PLANNERS
from rbmc.workspace.core import WorkspaceOptions, workspace

_KEYS = {
    "caves": {"count", "seed", "sites"},
    "robot": {"t_max", "cone_half_angle_deg", "shoulder_moment", "mass"},
    "planner": {"time_limit", "cache_dir"},
    "grid": {"spacing", "limits"},
}
_VARIANT_KEYS = {"name", "cone", "cave", "max_reach"}


def load_config(path) -> dict:
    """Read and validate a workspace-study TOML; ValueError naming the field on bad input."""
    p = os.fspath(path)
    try:
        with open(p, "rb") as f:
            raw = tomllib.load(f)
    except FileNotFoundError:
        raise InputError(f"config {p!r}: no such file") from None
    except IsADirectoryError:
        raise InputError(f"config {p!r}: is a directory, expected a TOML file") from None
    except UnicodeDecodeError:
        raise InputError(f"config {p!r}: not a text file") from None
    except tomllib.TOMLDecodeError as e:
        raise InputError(f"config {p!r}: not valid TOML ({e})") from None
    return validate(raw, source=f"config {p!r}")


def validate(raw: dict, source: str = "config") -> dict:
    """Validate a parsed workspace-study config; InputError naming the key on bad input."""
    unknown = sorted(set(raw) - set(_KEYS) - {"variants"})
    if unknown:
        raise InputError(f"{source}: unknown section(s) {unknown}; allowed: {sorted(_KEYS) + ['variants']}")
    for sec, keys in _KEYS.items():
        if not isinstance(raw.get(sec, {}), dict):
            raise InputError(f"{sec}: expected a table ([{sec}]), got {raw[sec]!r}"[:300])
        bad = sorted(set(raw.get(sec, {})) - keys)
        if bad:
            raise InputError(f"{sec}: unknown key(s) {bad}; allowed: {sorted(keys)}")
    c, r, pl, g = (raw.get(k, {}) for k in ("caves", "robot", "planner", "grid"))
    cache_dir = pl.get("cache_dir")
    if cache_dir is not None and (not isinstance(cache_dir, str) or not cache_dir.strip()):
        raise InputError(f"planner.cache_dir: expected a folder path (string), got {cache_dir!r}")
    cfg = {
        "caves": {"count": integer("caves.count", c.get("count", 1), lo=1, hi=1000),
                  "seed": integer("caves.seed", c.get("seed", 0), lo=0),
                  "sites": integer("caves.sites", c.get("sites", 20), lo=8, hi=200)},
        "robot": {"t_max": quantity("robot.t_max", r.get("t_max", 30.0), "force", unit="N"),
                  "cone_half_angle_deg": number("robot.cone_half_angle_deg", r.get("cone_half_angle_deg", 90.0),
                                                lo=0.0, hi=180.0, lo_open=True),
                  "shoulder_moment": quantity("robot.shoulder_moment", r.get("shoulder_moment", 1.0), "moment",
                                              unit="Nm"),
                  "mass": quantity("robot.mass", r.get("mass", 10.0), "mass", unit="kg")},
        "planner": {"time_limit": number("planner.time_limit", pl.get("time_limit", 60.0), lo=0.0,
                                         hi=LIMITS["time"][1], lo_open=True, unit="s"),
                    "cache_dir": cache_dir},
        "grid": {"spacing": number("grid.spacing", g.get("spacing", 1.0), lo=0.05, hi=20.0),
                 "limits": g.get("limits", [[-10.0, 10.0]] * 3)},
    }
    lim = bounded("grid.limits", cfg["grid"]["limits"], (3, 2), "length", unit="m")
    if np.any(lim[:, 1] <= lim[:, 0]):
        raise InputError(f"grid.limits: expected 3 [lo, hi] pairs with lo < hi, got {cfg['grid']['limits']!r}")
    cfg["grid"]["limits"] = lim.tolist()
    variants = raw.get("variants", [{"name": "paper", "cone": False, "cave": "center"}])
    if not isinstance(variants, list) or not variants or not all(isinstance(v, dict) for v in variants):
        raise InputError("variants: expected a non-empty array of tables ([[variants]])")
    out = []
    for i, v in enumerate(variants):
        bad = sorted(set(v) - _VARIANT_KEYS)
        if bad:
            raise InputError(f"variants[{i}]: unknown key(s) {bad}; allowed: {sorted(_VARIANT_KEYS)}")
        if not isinstance(v.get("name"), str) or not v["name"]:
            raise InputError(f"variants[{i}].name: a non-empty string is required")
        if not isinstance(v.get("cone", False), bool):
            raise InputError(f"variants[{i}].cone: expected true or false")
        if not isinstance(v.get("cave", "center"), str):
            raise InputError(f"variants[{i}].cave: expected a string, got {v['cave']!r}")
        try:
            opts = WorkspaceOptions(cone=v.get("cone", False), cave=v.get("cave", "center"), max_reach=v.get("max_reach"))
        except ValueError as e:
            raise InputError(f"variants[{i}].{e}") from None
        out.append((v["name"], opts))
    cfg["variants"] = out
    return cfg


def run_study(cfg: dict, *, log=print) -> dict:
    """Plan the stances and compute every workspace. Returns a JSON-ready dict with one record
    per (cave, planner, morphology, variant) and the mean volumes / ratios per variant, plus the
    boolean grids of cave 0 (key "grids", numpy, not JSON) for plotting."""
    from rbmc.plan.stance import plan_stance

    rc = cfg["robot"]
    base = Robot(t_max=rc["t_max"], cone_half_angle=math.radians(rc["cone_half_angle_deg"]),
                 shoulder_moment=rc["shoulder_moment"], mass=rc["mass"])
    cache = cfg["planner"]["cache_dir"]
    cache = os.path.expanduser(cache) if cache else None
    spacing, limits = cfg["grid"]["spacing"], cfg["grid"]["limits"]
    records, plans, grids = [], [], {}
    t_ws = 0.0
    for ci in range(cfg["caves"]["count"]):
        seed = cfg["caves"]["seed"] + ci
        cave = sample_cave(cfg["caves"]["sites"], seed)
        task = hold_task(base)
        for planner in PLANNERS:
            plan = plan_stance(base, cave, task, planner, time_limit=cfg["planner"]["time_limit"], cache_dir=cache)
            plans.append({"cave_seed": seed, "planner": planner, "assignment": [int(a) for a in plan.assignment],
                          "metric": plan.metric if math.isfinite(plan.metric) else None, "status": plan.status,
                          "gap": plan.gap if math.isfinite(plan.gap) else None, "solve_time_s": plan.solve_time_s,
                          "cached": plan.cached})
            log(f"cave seed {seed}: {planner} stance {[int(a) for a in plan.assignment]} metric {plan.metric:.3f} ({plan.status})")
            if plan.assignment[0] < 0:
                continue
            for morph in MORPHOLOGIES:
                robot = base.replace(morphology=morph)
                for vname, opts in cfg["variants"]:
                    ws = workspace(robot, cave, plan.assignment, limits=limits, spacing=spacing, options=opts)
                    t_ws += ws.seconds
                    v = ws.volume
                    records.append({"cave_seed": seed, "planner": planner, "morphology": morph, "variant": vname,
                                    "volume_m3": v["volume"], "volume_error_m3": v["error"], "points": v["count"],
                                    "touches_grid_edge": v["touches_grid_edge"],
                                    "wrench_points": int(ws.checks.wrench_ok.sum()),
                                    "undecided": int(ws.checks.undecided.sum()),
                                    "degenerate": int(ws.checks.degenerate.sum()), "seconds": ws.seconds})
                    if ci == 0:
                        grids[(planner, morph, vname)] = (ws.points, ws.feasible)
    summary = {}
    for vname, _ in cfg["variants"]:
        s = {}
        for planner in PLANNERS:
            for morph in MORPHOLOGIES:
                vols = [r["volume_m3"] for r in records if r["variant"] == vname and r["planner"] == planner and r["morphology"] == morph]
                s[f"{planner}_{morph}"] = {"mean_m3": float(np.mean(vols)) if vols else None,
                                           "std_m3": float(np.std(vols)) if vols else None,
                                           "per_cave_m3": vols}
        ratios = {}
        for morph in MORPHOLOGIES:
            pairs = [(a["volume_m3"], b["volume_m3"]) for a in records for b in records
                     if a["variant"] == b["variant"] == vname and a["morphology"] == b["morphology"] == morph
                     and a["cave_seed"] == b["cave_seed"] and a["planner"] == "optimal" and b["planner"] == "naive"]
            per = [o / n if n > 0 else None for o, n in pairs]
            ratios[f"optimal_over_naive_{morph}"] = {
                "ratio_of_means": (s[f"optimal_{morph}"]["mean_m3"] / s[f"naive_{morph}"]["mean_m3"])
                if s[f"naive_{morph}"]["mean_m3"] else None,
                "per_cave": per}
        for planner in PLANNERS:
            c, b = s[f"{planner}_cable"]["mean_m3"], s[f"{planner}_boom"]["mean_m3"]
            ratios[f"boom_over_cable_{planner}"] = b / c if c else None
        summary[vname] = {"volumes": s, "ratios": ratios}
    return {"plans": plans, "records": records, "summary": summary, "workspace_seconds_total": t_ws, "grids": grids}


def format_table(result: dict) -> str:
    """Mean volumes per variant, planner and morphology, and the opt/naive ratios."""
    lines = [f"{'variant':<8} {'planner':<8} {'cable m^3':>12} {'boom m^3':>12}"]
    for vname, s in result["summary"].items():
        for planner in PLANNERS:
            c, b = s["volumes"][f"{planner}_cable"], s["volumes"][f"{planner}_boom"]
            fmt = lambda x: f"{x['mean_m3']:7.0f} ±{x['std_m3']:4.0f}" if x["mean_m3"] is not None else "      -"  # noqa: E731
            lines.append(f"{vname:<8} {planner:<8} {fmt(c):>12} {fmt(b):>12}")
        r = s["ratios"]
        rc, rb = r["optimal_over_naive_cable"]["ratio_of_means"], r["optimal_over_naive_boom"]["ratio_of_means"]
        lines.append(f"{vname:<8} {'opt/naive':<8} {rc if rc is None else round(rc, 2)!s:>12} {rb if rb is None else round(rb, 2)!s:>12}")
    return "\n".join(lines)
