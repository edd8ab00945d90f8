"""The ``robust`` stance planner: the best of the optimal planner's top-K stances by simulated success.

For one (cave, family, task) of a cell:

1. candidates: ``plan_stance(..., "optimal", formulation="fast", top_k=planning.top_k)`` with the
   cell's planning options and margins (``chance_epsilon``, ``cone_margin``, ``max_reach``), from
   the stance cache like any plan; with ``planning.robust_cone_margins`` one more top-K list per
   margin (the same options, the cone margin raised to it), joined in that order, each distinct
   assignment once (``candidate_pools``);
2. selection: ``rbmc.plan.stance.halving.successive_halving`` over the candidates (LUCB-style
   rounds of one evaluation chunk each, ``batch``), each scored on
   PAIRED trials (trial j is the same sampled task and the same strength draws for every
   candidate) by the evaluator's own kernels (``rbmc.mc.kernels``: sample -> geometry ->
   tensions_and_outcomes, stacked by ``rbmc.mc.batch.stack_tasks`` / ``stack_groups``). A trial
   is a success when the stance succeeds under every morphology of the cell (``robot.morphologies``:
   the stance is shared by them, as the evaluator does). With ``planning.robust_score =
   "physics"`` (physics in the loop) success also needs the trial's MJX rollout (``rbmc.mc.physics``,
   the [physics] table's options, the trial's own sampled task, strengths and disturbances) to end
   HELD or RECOVERED; the rollouts run only for the statically successful trials;
   With ``planning.robust_prefer = "cone_slack"`` the selection returns, among the candidates it
   can certify within ``robust_tolerance`` of the best, the one with the largest cone slack (the
   smallest angle by which a boom stays inside its cone at the nominal poses, ``cone_slack``):
   success first, then room for the body to move (the cone-checked workspace);
3. the result: a StancePlan of method "robust" with the chosen candidate's assignment and bounds,
   status "feasible" (the candidates' own status when it is not "optimal"), and in ``details``
   the selection estimate with its Wilson CI, the trials spent, the metric-vs-success Spearman
   correlation over the candidates and the candidates' metrics (``details`` keys below).

Selection trials never equal evaluation trials: the evaluator's trial j of task (cave c, family
f, task t) of a cell with seed s draws from fold_in(task_key, j) with task_key =
fold_in(fold_in(fold_in(PRNGKey(s), c), f), t) (``rbmc.mc.batch.task_key``); selection draws from
the same chain rooted at fold_in(PRNGKey(s), SELECTION_SALT) instead of PRNGKey(s). The salt is
larger than any cave index (caves.count <= 100000), so the first fold_in of the two chains never
has the same input, for any seeds.

Selection runs in float64 unless ``evaluation.dtype`` is "float32" (no float64 re-check then), so
a plan does not depend on where it was planned (a CPU worker or a GPU process). The robust plan is
cached in the stance cache under a key of everything it depends on (``robust_key``).
"""

from __future__ import annotations

import math
import time
from types import SimpleNamespace

import jax
import numpy as np

from rbmc.config import Config
from rbmc.mc import kernels
from rbmc.mc.batch import _STAGE_PROGRAMS, _bucket, _pad_rows, stack_groups, stack_tasks
from rbmc.mc.planning import margin_args
from rbmc.mc.programs import PROGRAMS
from rbmc.plan.stance import StancePlan, cached_stance, plan_stance
from rbmc.plan.stance import cache as _cache
from rbmc.plan.stance.halving import successive_halving
from rbmc.scenario import build_robot
from rbmc.vocab import FAMILY_INDEX, PhysicsOutcome, StaticOutcome

#: First fold_in of the selection key chain: above every cave index (rbmc.config: caves.count <= 100000).
SELECTION_SALT = 0x5E1EC7ED
#: Cumulative trial growth between halving rounds.
GROWTH = 2.0
#: Most (candidate, trial) pairs per chunk. Every chunk of a selection has the same size (the
#: first round's pairs, padded to a power of two, at most this), so each stage compiles once.
MAX_CHUNK = 1 << 14
_WITH_STANCE = ("optimal", "time_limit", "gap_limit", "feasible")


def selection_key(seed: int, cave: int, family: str, task: int) -> np.ndarray:
    """The selection stream's key (2,) uint32 of one nominal task (module docstring); trial j
    draws from fold_in(key, j), exactly as an evaluation trial does from ``batch.task_key``."""
    root = jax.random.fold_in(jax.random.PRNGKey(seed), SELECTION_SALT)
    return np.asarray(jax.random.fold_in(jax.random.fold_in(jax.random.fold_in(root, cave), FAMILY_INDEX[family]),
                                         task))


def candidate_args(cfg: Config, cone_margin: float | None = None) -> dict:
    """``plan_stance`` keyword arguments of the robust planner's top-K optimal plan (with
    ``cone_margin``: of the pool planned with that cone margin, at least the cell's own)."""
    p = cfg.planning
    args = dict(formulation="fast", quality=p.quality, confidence=p.confidence, solver=p.solver,
                time_limit=p.time_limit, top_k=p.top_k, **margin_args(cfg))
    if cone_margin is not None:
        args["cone_margin"] = max(float(args["cone_margin"] or 0.0), float(cone_margin))
    return args


def candidate_pools(cfg: Config, robot, cave, task, cache_dir: str | None, cache_only: bool = False) -> list | None:
    """The top-K optimal plans the robust planner chooses from: the cell's own, then one per
    ``planning.robust_cone_margins`` entry (``candidate_args``), from the stance cache like any
    plan. With ``cache_only``: None when one is not cached."""
    plans = []
    for margin in [None, *cfg.planning.robust_cone_margins]:
        args = candidate_args(cfg, margin)
        if cache_only:
            plan = cached_stance(robot, cave, task, "optimal", cache_dir=cache_dir, **args) if cache_dir else None
            if plan is None:
                return None
        else:
            plan = plan_stance(robot, cave, task, "optimal", cache_dir=cache_dir, **args)
        plans.append(plan)
    return plans


def join_candidates(plans: list) -> tuple[list[dict], list[int]]:
    """The candidates of several top-K plans, in order, each distinct assignment once, and the
    pool (index into ``plans``) each came from first."""
    cands, pools, seen = [], [], set()
    for k, plan in enumerate(plans):
        for c in candidate_list(plan):
            a = tuple(int(x) for x in c["assignment"])
            if a not in seen:
                seen.add(a)
                cands.append(c)
                pools.append(k)
    return cands, pools


def cone_slack(robot, cave, task, cands: list[dict]) -> np.ndarray:
    """(m,) rad: per candidate, the smallest angle by which a boom lies inside its cone (half-angle
    minus the angle between its direction and its cone axis) over the task's nominal poses."""
    from rbmc.plan.stance.problem import pair_geometry

    _, _, cos = pair_geometry(robot, cave, task)  # (P, nb, ns)
    inside = robot.cone_half_angle - np.arccos(np.clip(cos, -1.0, 1.0))
    pair = inside.min(axis=0)  # (nb, ns)
    booms = np.arange(robot.n_booms)
    return np.array([float(pair[booms, np.asarray(c["assignment"], np.int64)].min()) for c in cands])


def selection_dtype(cfg: Config) -> str:
    return "float32" if cfg.evaluation.dtype == "float32" else "float64"


def candidate_list(plan: StancePlan) -> list[dict]:
    """The candidates of a top-K plan ({"assignment", "metric", "upper"}), best first; the plan's
    own stance alone when it has no list (top_k = 1); [] when it has no stance."""
    if plan.status not in _WITH_STANCE or np.any(np.asarray(plan.assignment) < 0):
        return []
    if plan.candidates:
        return [dict(c) for c in plan.candidates]
    return [{"assignment": [int(a) for a in plan.assignment], "metric": float(plan.metric),
             "upper": [float(u) for u in plan.upper]}]


def robust_key(cfg: Config, cave, task, cave_index: int, family: str, task_index: int, cands: list[dict]) -> str:
    """The stance-cache key of a robust plan: the candidates (which the top-K plan's own key
    determines), the cave's strengths, the task with its uncertainty, the robot per morphology,
    the evaluation model, the selection settings, dtype and seed stream."""
    p = cfg.planning
    return _cache.content_key(
        planner="robust", candidates=[[c["assignment"], c["upper"]] for c in cands],
        sites=cave.positions, normals=cave.normals,
        strength=[cave.normal_force, cave.transverse_force, cave.normal_stdev, cave.transverse_stdev],
        task=[task.positions, task.quats, task.wrenches, task.wrench_var, task.position_var,
              float(task.orientation_var)],
        robot=cfg.robot.model_dump(mode="json"),
        evaluation={"strength": cfg.evaluation.strength, "cone_check": cfg.evaluation.cone_check},
        physics=cfg.physics.model_dump(mode="json") if p.robust_score == "physics" else None,
        selection={"score": p.robust_score, "confidence": p.robust_confidence, "first": p.robust_first_trials,
                   "max": p.robust_max_trials, "tolerance": p.robust_tolerance, "growth": GROWTH,
                   "rounds": "lucb-chunk", "chunk": MAX_CHUNK, "dtype": selection_dtype(cfg), "salt": SELECTION_SALT,
                   **({"prefer": p.robust_prefer} if p.robust_prefer != "success" else {}),
                   **({"pools": "joined-v1"} if p.robust_cone_margins else {})},
        seed=[cfg.seed, cave_index, FAMILY_INDEX[family], task_index])


class Scorer:
    """``score(candidates (m,), trials (t,)) -> (m, t) bool`` for ``successive_halving``: success
    of candidate i on selection trial j under every morphology of the cell (static, or static and
    physics: module docstring)."""

    def __init__(self, cfg: Config, cave, task, cands: list[dict], key: np.ndarray, dtype, first: int):
        self.cfg, self.dtype = cfg, dtype
        self.size = _bucket(min(MAX_CHUNK, len(cands) * first))
        tasks = _pad_rows(stack_tasks([(task, key)], dtype), 8)
        self.n_steps = task.positions.shape[0]
        self.data = {}
        for morphology in cfg.robot.morphologies:
            robot = build_robot(cfg, morphology)
            groups = stack_groups([(cfg, robot, cave, _stance(c, robot.t_max), 0) for c in cands], dtype, refine=False)
            self.data[morphology] = (tasks, _pad_rows(groups, _bucket(len(cands))))
        self.n_booms = cfg.robot.n_booms
        self.cave, self.physics = cave, cfg.planning.robust_score == "physics"

    def __call__(self, cand: np.ndarray, trials: np.ndarray) -> np.ndarray:
        return self.pairs(np.repeat(cand, trials.size), np.tile(trials, cand.size)).reshape(cand.size, trials.size)

    def pairs(self, cand: np.ndarray, trial: np.ndarray) -> np.ndarray:
        """Success (m,) bool of candidate cand[i] on selection trial trial[i], in chunks of
        ``self.size`` pairs (the last one padded)."""
        gi, tj = np.asarray(cand, np.int32), np.asarray(trial, np.int32)
        ok = np.ones(gi.size, bool)
        size = self.size
        for morphology, (tasks, groups) in self.data.items():
            for start in range(0, gi.size, size):
                n = min(size, gi.size - start)
                g, t = np.zeros(size, np.int32), np.zeros(size, np.int32)
                g[:n], t[:n] = gi[start:start + n], tj[start:start + n]
                static, samples = self._static(morphology, tasks, groups, g, t)
                part = ok[start:start + n]
                part &= static[:n]
                if self.physics and part.any():
                    part[part] = self._held(morphology, tasks, groups, g, t, samples, np.flatnonzero(part))
        return ok

    def _run(self, name, morphology, *args):
        fn, static_of = _STAGE_PROGRAMS[name]
        # a selection scores ~1e4-1e5 pairs: far below COMPACT_MIN_SOLVES, never compacted
        program, _ = PROGRAMS.get(name, fn, static_of(self.n_booms, self.dtype, morphology, False), args)
        return program(*args)

    def _static(self, morphology, tasks, groups, g, t):
        """Static success (size,) bool of the (candidate g, trial t) pairs of one chunk, and the
        pairs' kernels.Samples."""
        samples = self._run("sampling", morphology, tasks, groups.task, g, t)
        geo = self._run("geometry", morphology, groups, g, samples)
        out = self._run("tensions", morphology, groups, g, geo, samples)
        return np.asarray(out.outcome) == StaticOutcome.SUCCESS, samples

    def _held(self, morphology, tasks, groups, g, t, samples, idx) -> np.ndarray:
        """Physics success (m,) bool of the chunk's pairs ``idx`` (m,) (statically successful):
        the rollout of each pair's own sampled trial ends HELD or RECOVERED
        (rbmc.mc.physics.rollouts). The batch is padded to a power of two (repeating the last
        pair) so that rollouts compile once per size bucket, not once per count."""
        from rbmc.mc import physics

        m = idx.size
        pad = np.concatenate([idx, np.full(_bucket(m) - m, idx[-1])])
        sub = jax.tree.map(lambda x: x[pad], samples)
        out = physics.rollouts(self.cfg, build_robot(self.cfg, morphology), self.cave, groups, tasks, g[pad], t[pad],
                               sub, self.dtype)
        return np.isin(out["physics_outcome"][:m], (PhysicsOutcome.HELD, PhysicsOutcome.RECOVERED))


def _stance(c: dict, t_max: float) -> SimpleNamespace:
    """A candidate as the plan fields ``stack_groups`` and ``_as_robust`` read."""
    upper = np.asarray(c["upper"], float)
    return SimpleNamespace(assignment=np.asarray(c["assignment"], np.int64), upper=upper, metric=float(c["metric"]),
                           quality=upper / t_max)


def plan_robust(cfg: Config, robot, cave, task, cave_index: int, family: str, task_index: int,
                cache_dir: str | None, cache_only: bool = False, candidates: StancePlan | list | None = None,
                search_s: float = 0.0) -> StancePlan | None:
    """The robust stance of one nominal task of a cell (module docstring). ``robot``: the cable
    robot the stances are planned with; ``cache_dir``: the stance cache (None: none);
    ``cache_only``: read from the cache, None when missing (nothing planned or simulated);
    ``candidates``: the top-K optimal plans (``candidate_pools``; one StancePlan: the cell's own
    list alone) when they were made already (e.g. by a CPU planning worker, the selection running
    here on an accelerator), with ``search_s`` the seconds they took there (counted in the plan's
    candidates time and solve time)."""
    t0 = time.perf_counter() - search_s
    if candidates is not None:
        pools = [candidates] if isinstance(candidates, StancePlan) else list(candidates)
    else:
        pools = candidate_pools(cfg, robot, cave, task, cache_dir, cache_only)
        if pools is None:
            return None
    base = pools[0]
    cands, pool_of = join_candidates(pools)
    if not cands:  # no stance to choose from: the candidates' plan, as the robust planner's
        return _as_robust(base, base, {"candidates_status": base.status}, time.perf_counter() - t0)
    key = robust_key(cfg, cave, task, cave_index, family, task_index, cands) if cache_dir else None
    if key is not None:
        hit = _load(cache_dir, key, cands)
        if hit is not None or cache_only:
            return hit
    p = cfg.planning
    dtype_name = selection_dtype(cfg)
    t1 = time.perf_counter()
    with jax.enable_x64(dtype_name == "float64"):
        score = Scorer(cfg, cave, task, cands, selection_key(cfg.seed, cave_index, family, task_index),
                       np.float64 if dtype_name == "float64" else np.float32, p.robust_first_trials)
        metrics = np.array([c["metric"] for c in cands], float)
        slack = cone_slack(robot, cave, task, cands)
        res = successive_halving(score, len(cands), max_trials=p.robust_max_trials, confidence=p.robust_confidence,
                                 first=p.robust_first_trials, growth=GROWTH, metric=metrics,
                                 tolerance=p.robust_tolerance, batch=score.size,
                                 prefer=slack if p.robust_prefer == "cone_slack" else None)
    chosen = cands[res.chosen]
    fin = lambda x: float(x) if math.isfinite(x) else None  # noqa: E731
    details = {
        "candidates_status": base.status, "chosen": res.chosen, "estimate": res.estimate,
        "ci": [float(res.ci[0]), float(res.ci[1])], "confidence": p.robust_confidence,
        "tolerance": p.robust_tolerance, "score": p.robust_score,
        "trials": res.total_trials, "trials_chosen": int(res.trials[res.chosen]), "resolved": bool(res.resolved),
        "spearman": fin(res.spearman), "metrics": [fin(m) for m in metrics],
        "successes": [int(k) for k in res.successes], "trials_per_candidate": [int(n) for n in res.trials],
        "morphologies": list(cfg.robot.morphologies), "dtype": dtype_name,
        "prefer": p.robust_prefer, "cone_slack": [float(x) for x in slack],
        "cone_margins": [float(candidate_args(cfg, m)["cone_margin"] or 0.0)
                         for m in [None, *p.robust_cone_margins]],
        "pool_of_candidate": [int(k) for k in pool_of],
        "candidates_time_s": t1 - t0, "selection_time_s": time.perf_counter() - t1,
    }
    plan = _as_robust(base, _stance(chosen, robot.t_max), details, time.perf_counter() - t0, cands)
    if key is not None:
        _cache.store(cache_dir, key, plan.to_dict())
    return plan


def _as_robust(base: StancePlan, chosen, details: dict, seconds: float, cands: list | None = None) -> StancePlan:
    """The robust planner's StancePlan: ``chosen`` (a candidate, or ``base`` itself when it has no
    stance) with the candidates' plan's solver and quality model, and as its ``candidates`` the
    joined list it chose from (``cands``; ``details`` index it; without margin pools it is the
    top-K list itself); status "feasible" where the candidates were proven (the choice claims no
    metric optimality), else theirs."""
    status = "feasible" if base.status == "optimal" and chosen is not base else base.status
    ro = lambda a, dt: np.array(a, dt)  # noqa: E731
    return StancePlan(
        assignment=ro(chosen.assignment, np.int64), metric=float(chosen.metric), status=status, gap=math.nan,
        bound=math.nan, solve_time_s=seconds, method="robust", formulation="fast", solver=base.solver,
        incumbent_source="simulation" if chosen is not base else base.incumbent_source,
        quality=ro(chosen.quality, float), upper=ro(chosen.upper, float), quality_model=base.quality_model,
        details=details, candidates=base.candidates if cands is None else tuple(
            {"assignment": [int(a) for a in c["assignment"]], "metric": float(c["metric"]),
             "upper": [float(u) for u in c["upper"]]} for c in cands))


def _load(cache_dir: str, key: str, cands: list[dict]) -> StancePlan | None:
    """The cached robust plan, if its entry is sound and its stance is one of the candidates."""
    try:
        d = _cache.load(cache_dir, key)
    except _cache.BadEntry:
        return None
    if d is None or d.get("method") != "robust":
        return None
    if not any(list(d.get("assignment", [])) == list(c["assignment"]) for c in cands):
        return None
    return StancePlan.from_dict(d, cached=True)
