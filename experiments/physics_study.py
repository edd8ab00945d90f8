"""How often do statically "successful" stance plans fail dynamically? Naive vs optimal stances.

    python experiments/physics_study.py                   # CPU-sized default
    python experiments/physics_study.py --caves 10 --trials 2048     # e.g. on a GPU

For each cave (seeded 20-site caves; cave 0 = the original's seed-0 cave), each stance planner
(``rbmc.plan.stance.plan_stance`` "optimal" and "naive"; ``--fixed`` uses the known seed-0
assignments instead) and each disturbance level, ``--trials`` randomised hold tasks are drawn
(task wrench, position and orientation noise, per-site strength draws z). Per trial:

* static check (the paper's Monte-Carlo, at the sampled pose): the tension plan for the sampled
  wrench is feasible and no planned tension exceeds its site's sampled strength mu + z sigma;
* dynamic rollout (rbmc.sim, the same z): PD + tension planner at 60 Hz, physics at 240 Hz, the
  level's disturbances, grasps that fail detach and the controller re-plans.

Writes results/paper/physics.json: per (cave, planner, level) the static success rate and the
dynamic outcome counts, overall and among statically successful trials.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from rbmc.models import Cave, Robot, hold_task, sample_cave
from rbmc.results.provenance import provenance
from rbmc.models.limit_surface import pull_angle, strength
from rbmc.sim import PhysicsOptions, PhysicsOutcome, concat_trials, make_sim_model, make_trials, rollout_batch
from rbmc.sim.controller import default_planner
from rbmc.wrench.geometry import unit_wrenches

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SEED0_FIXED = {"optimal": [4, 9, 12, 7, 15, 11, 14, 0], "naive": [7, 1, 4, 10, 11, 17, 8, 2]}

LEVELS = {
    # task noise only (wrench var (1, 1, 1, .1, .1, .1), position stdev 0.1 m, orientation 2 deg)
    "quiet": dict(),
    # plus two random pushes and band-limited vibration
    "disturbed": dict(impulse_count=2, impulse_force=3.0, impulse_torque=0.3, vibration_force=1.0,
                      vibration_torque=0.1, vibration_bandwidth=2.0),
}


def static_check(model, trials, planner):
    """Per trial: (plan feasible at the sampled pose, and no tension above the sampled strength)."""

    def one(tr):
        g, d, _ = unit_wrenches(model.attachments, tr.sites, tr.positions[0], tr.quats[0])
        mu, sigma = strength(pull_angle(-d, tr.site_normals), tr.normal_force, tr.transverse_force,
                             tr.normal_stdev, tr.transverse_stdev)
        plan = planner(g, tr.wrenches[0], jnp.minimum(tr.upper, model.t_max), mu, sigma, None)
        return plan.feasible & jnp.all(plan.t <= mu + tr.strength_z * sigma)

    return np.asarray(jax.jit(jax.vmap(one))(trials))


def outcome_counts(codes: np.ndarray) -> dict:
    return {o.name.lower(): int(np.sum(codes == o)) for o in PhysicsOutcome}


def pooled(groups: list[dict]) -> list[dict]:
    """Counts summed over caves per (planner, level), with the conditional rates."""
    out = []
    for level in LEVELS:
        for name in ("optimal", "naive"):
            gs = [g for g in groups if g["planner"] == name and g["level"] == level]
            if not gs:
                continue
            n = sum(g["trials"] for g in gs)
            ok = sum(g["static_success"] for g in gs)
            dyn = {k: sum(g["dynamic"][k] for g in gs) for k in gs[0]["dynamic"]}
            dok = {k: sum(g["dynamic_given_static_success"][k] for g in gs) for k in gs[0]["dynamic"]}
            out.append({"planner": name, "level": level, "caves": len(gs), "trials": n, "static_success": ok,
                        "static_success_rate": ok / n, "dynamic": dyn, "dynamic_given_static_success": dok,
                        "lost_rate_given_static_success": dok["lost"] / ok if ok else None,
                        "not_held_rate_given_static_success": (ok - dok["held"]) / ok if ok else None})
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--caves", type=int, default=1, help="number of caves (seeds 0..caves-1)")
    ap.add_argument("--sites", type=int, default=20)
    ap.add_argument("--trials", type=int, default=256, help="trials per (cave, planner, level)")
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--chunk", type=int, default=4096)
    ap.add_argument("--fixed", action="store_true", help="seed-0 cave with the known assignments (no MILP)")
    ap.add_argument("--stances", default=None, help="JSON file of planned stances (from --save-stances): plan "
                    "once on a CPU host with cvxpy, simulate elsewhere")
    ap.add_argument("--save-stances", default=None, help="write the planned stances to this JSON file")
    ap.add_argument("--plan-only", action="store_true", help="plan (and save) the stances, do not simulate")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--quality", choices=["limit-surface", "unit"], default="limit-surface",
                    help="site quality in planning and in the tension caps t_max q (eq. 8, 11): the paper's "
                         "model (limit-surface, default) or the original code's q = 1 (unit)")
    ap.add_argument("--out", default=os.path.join(ROOT, "results", "paper", "physics.json"))
    ap.add_argument("--note", default="")
    args = ap.parse_args(argv)
    if args.caves < 1 or args.trials < 1:
        raise ValueError("--caves and --trials must be >= 1")

    robot = Robot()
    task = hold_task(robot, position_var=(0.01, 0.01, 0.01), orientation_var=math.radians(2.0) ** 2)
    planner = default_planner()
    caves = [sample_cave(args.sites, seed) for seed in range(1 if args.fixed else args.caves)]
    stances = []  # (cave_index, planner_name, assignment, metric, status, upper)
    if args.stances:
        with open(args.stances) as f:
            saved = json.load(f)
        if saved["caves"] != len(caves) or saved["sites"] != args.sites:
            raise ValueError(f"--stances: planned for {saved['caves']} caves of {saved['sites']} sites, "
                             f"asked for {len(caves)} of {args.sites}")
        if saved.get("quality", "unit") != args.quality:
            raise ValueError(f"--stances: planned with quality {saved.get('quality', 'unit')!r}, asked for {args.quality!r}")
        stances = [(s["cave"], s["planner"], np.array(s["assignment"]), s["metric"], s["status"],
                    np.array(s.get("upper", [robot.t_max] * robot.n_booms))) for s in saved["stances"]]
    for ci, cave in enumerate([] if args.stances else caves):
        for name in ("optimal", "naive"):
            if args.fixed:
                stances.append((ci, name, np.array(SEED0_FIXED[name]), None, "fixed", np.full(robot.n_booms, robot.t_max)))
                continue
            from rbmc.plan.stance import plan_stance

            plan = plan_stance(robot, cave, task, name, quality=args.quality, time_limit=120.0)
            stances.append((ci, name, np.asarray(plan.assignment), float(plan.metric), plan.status,
                            np.asarray(plan.upper, float)))
            print(f"cave {ci} {name:8s}: {plan.assignment.tolist()} metric {plan.metric:.3f} ({plan.status})",
                  flush=True)

    if args.save_stances:
        with open(args.save_stances, "w") as f:
            json.dump({"provenance": provenance(), "caves": len(caves), "sites": args.sites, "quality": args.quality,
                       "stances": [{"cave": ci, "planner": n, "assignment": [int(x) for x in a], "metric": m,
                                    "status": st, "upper": [float(u) for u in up]}
                                   for ci, n, a, m, st, up in stances]}, f, indent=1)
    if args.plan_only:
        return 0
    model = make_sim_model(robot, caves[0])  # the cave geometry is shared (same radius/axis); sites are per trial
    root = jax.random.PRNGKey(args.seed)
    groups = []
    t_total = time.perf_counter()
    for li, (level, dist_kw) in enumerate(LEVELS.items()):
        options = PhysicsOptions(duration=args.duration, settle_time=min(2.0, args.duration / 2),
                                 impulse_start=min(0.5, args.duration / 4), chunk_size=args.chunk, **dist_kw)
        parts, meta = [], []
        for si, (ci, name, assignment, metric, status, upper) in enumerate(stances):
            if np.any(assignment < 0):
                continue  # no stance: nothing to simulate
            # Same key per (cave, level) for both planners: common random numbers (same task draws).
            key = jax.random.fold_in(jax.random.fold_in(root, ci), li)
            parts.append(make_trials(model, options, caves[ci], assignment, task, args.trials, key, upper=upper))
            meta.append((ci, name, assignment, metric, status))
        trials = concat_trials(parts)
        t0 = time.perf_counter()
        static_ok = static_check(model, trials, planner)
        out = rollout_batch(model, options, trials)
        codes = np.asarray(out.outcome)
        wall = time.perf_counter() - t0
        print(f"level {level}: {trials.n_trials} rollouts in {wall:.1f} s (compile included)", flush=True)
        for k, (ci, name, assignment, metric, status) in enumerate(meta):
            sl = slice(k * args.trials, (k + 1) * args.trials)
            ok, c = static_ok[sl], codes[sl]
            n_ok = int(ok.sum())
            rec = {
                "cave": ci, "planner": name, "level": level, "assignment": [int(a) for a in assignment],
                "stance_metric": metric, "stance_status": status, "trials": args.trials,
                "static_success": n_ok, "static_success_rate": n_ok / args.trials,
                "dynamic": outcome_counts(c), "dynamic_given_static_success": outcome_counts(c[ok]),
                "lost_rate_given_static_success": float(np.mean(c[ok] == PhysicsOutcome.LOST)) if n_ok else None,
                "not_held_rate_given_static_success": float(np.mean(c[ok] != PhysicsOutcome.HELD)) if n_ok else None,
                "any_detachment": int(np.sum(np.asarray(out.n_detached)[sl] > 0)),
                "median_peak_position_error_m": float(np.median(np.asarray(out.peak_position_error)[sl])),
            }
            groups.append(rec)
            print(f"  cave {ci} {name:8s}: static {rec['static_success_rate']:.3f}, dynamic {rec['dynamic']}, "
                  f"lost | static ok {rec['lost_rate_given_static_success']}", flush=True)

    dev = jax.devices()[0]
    result = {
        "study": "dynamic (MJX) outcomes of statically successful plans, naive vs optimal stances",
        "provenance": provenance(),
        "note": args.note, "machine": platform.node(), "backend": jax.default_backend(), "device": str(dev),
        "wall_s": round(time.perf_counter() - t_total, 1), "seed": args.seed, "sites": args.sites,
        "quality": args.quality,
        "task": "hold at the origin, wrench var (1,1,1,.1,.1,.1), position var 0.01 m^2/axis, orientation 2 deg stdev",
        "physics": {k: v for k, v in options.__dict__.items() if k not in LEVELS["disturbed"]},
        "levels": LEVELS, "pooled": pooled(groups), "groups": groups,
    }
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    with open(args.out, "w") as f:
        json.dump(result, f, indent=1, default=float)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
