"""``plan_stance`` and its result record."""

from __future__ import annotations

import dataclasses
import logging
import math
import time

import numpy as np

from rbmc._validate import LIMITS, integer, number
from rbmc.errors import InputError
from rbmc.models import Cave, Robot, Task
from rbmc.plan.stance import cache as _cache
from rbmc.plan.stance.deadline import Deadline
from rbmc.plan.stance.evaluate import reported_metric
from rbmc.plan.stance.margins import Margins, check_margins, restrict
from rbmc.plan.stance.problem import StanceProblem, build_problem
from rbmc.plan.stance.quality import check_quality, site_qualities
from rbmc.plan.stance.solve import check_solver, solve_milp

METHODS = ("optimal", "naive", "heuristic")
FORMULATIONS = ("fast", "paper")
#: Statuses a plan can carry. "optimal": proven within the MIP gap; "time_limit": the best
#: incumbent when the limit hit (never called optimal); "gap_limit": the solver stopped with a
#: larger gap than asked; "feasible": a feasible stance without optimality claim (naive MILP is
#: solved to optimality of *its* objective, heuristic never claims anything); "infeasible": no
#: stance satisfies the constraints; "error": the solver failed.
STATUSES = ("optimal", "time_limit", "gap_limit", "feasible", "infeasible", "error")

_log = logging.getLogger("rbmc.stance")


def _name(field: str, value, allowed) -> str:
    name = str(value).strip().lower()
    if name not in allowed:
        raise InputError(f"{field}: {value!r} is not one of {list(allowed)}")
    return name


def _ro(a, dtype):
    a = np.array(a, dtype=dtype)
    a.setflags(write=False)
    return a


@dataclasses.dataclass(frozen=True)
class StancePlan:
    """A planned stance.

    Attributes:
      assignment: site index per boom (n_booms,) int; -1 everywhere when there is no stance.
      metric: the paper's stance metric (eq. 3) by ``rbmc.wrench.stance_metric``, N / Nm; -inf if none.
      status: one of ``STATUSES``.
      gap: proven relative optimality gap (bound - metric) / metric for "optimal" methods; inf when
        nothing is proven; nan for methods that make no optimality claim (naive, heuristic).
      bound: proven upper bound on the optimal metric (nan when none).
      solve_time_s: planning wall time (qualities, pruning, search / solver), s; the final scoring by
        ``stance_metric`` is in ``details["score_time_s"]``.
      method, formulation, solver: what produced it.
      incumbent_source: "heuristic" (the local search's stance survived) or "solver" (found by the
        MILP solver or, for formulation "fast", by the exact branch-and-bound).
      quality: site quality q of each boom's pair (n_booms,) in [0, 1].
      upper: tension bound t_max q per boom, N (n_booms,).
      quality_model: "unit" or "limit-surface".
      details: solver-specific numbers (nodes, heuristic metric, evaluations, ...).
      cached: True when read from the plan cache.
      candidates: the top-K list (``plan_stance(top_k=..., top_gap=...)``), best first, each
        {"assignment": site per boom, "metric": its stance metric (as ``metric``), "upper": its
        tension bounds per boom, N}; the first is the plan's own stance. Proven (the K best
        distinct assignments, within the search's relative tolerance MIP_REL_GAP / 2) when the
        status is "optimal". Empty (the default) when no top-K list was asked for.
    """

    assignment: np.ndarray
    metric: float
    status: str
    gap: float
    bound: float
    solve_time_s: float
    method: str
    formulation: str
    solver: str
    incumbent_source: str
    quality: np.ndarray
    upper: np.ndarray
    quality_model: str = "unit"
    details: dict = dataclasses.field(default_factory=dict)
    cached: bool = False
    candidates: tuple = ()

    @property
    def proven_optimal(self) -> bool:
        return self.status == "optimal"

    def to_dict(self) -> dict:
        """JSON-ready dict (non-finite floats become None)."""
        def f(x):
            return float(x) if x is not None and math.isfinite(x) else None
        return {
            "assignment": [int(a) for a in self.assignment], "metric": f(self.metric), "status": self.status,
            "gap": f(self.gap), "bound": f(self.bound), "solve_time_s": float(self.solve_time_s),
            "method": self.method, "formulation": self.formulation, "solver": self.solver,
            "incumbent_source": self.incumbent_source, "quality": [float(q) for q in self.quality],
            "upper": [float(u) for u in self.upper], "quality_model": self.quality_model, "details": self.details,
        } | ({"candidates": [{"assignment": [int(a) for a in c["assignment"]], "metric": f(c["metric"]),
                              "upper": [float(u) for u in c["upper"]]} for c in self.candidates]}
             if self.candidates else {})

    @classmethod
    def from_dict(cls, d: dict, *, cached: bool = False) -> "StancePlan":
        def f(x, none):
            return none if x is None else float(x)
        return cls(
            assignment=_ro(d["assignment"], np.int64), metric=f(d["metric"], -math.inf), status=d["status"],
            gap=f(d["gap"], math.inf if d["method"] == "optimal" else math.nan), bound=f(d["bound"], math.nan),
            solve_time_s=float(d["solve_time_s"]), method=d["method"], formulation=d["formulation"],
            solver=d["solver"], incumbent_source=d["incumbent_source"], quality=_ro(d["quality"], float),
            upper=_ro(d["upper"], float), quality_model=d.get("quality_model", "unit"),
            details=dict(d.get("details", {})), cached=cached,
            candidates=tuple({"assignment": [int(a) for a in c["assignment"]], "metric": f(c["metric"], -math.inf),
                              "upper": [float(u) for u in c["upper"]]} for c in d.get("candidates", ())),
        )


def _assignment_from_x(prob: StanceProblem, x: np.ndarray) -> np.ndarray:
    chosen = np.flatnonzero(np.asarray(x) > 0.5)
    out = -np.ones(prob.n_booms, np.int64)
    out[prob.boom_of[chosen]] = prob.site_of[chosen]
    return out


def _none_plan(prob, method, formulation, solver, status, t0, quality_model, details=None) -> StancePlan:
    nb = prob.n_booms
    return StancePlan(
        assignment=_ro(-np.ones(nb), np.int64), metric=-math.inf, status=status,
        gap=math.inf if method == "optimal" else math.nan, bound=math.nan, solve_time_s=time.perf_counter() - t0,
        method=method, formulation=formulation, solver=solver, incumbent_source="solver",
        quality=_ro(np.zeros(nb), float), upper=_ro(np.zeros(nb), float), quality_model=quality_model,
        details=details or {},
    )


def plan_stance(robot: Robot, cave: Cave, task: Task, method: str = "optimal", *, formulation: str = "fast",
                quality: str = "unit", confidence: float = 0.95, solver: str = "highs", time_limit: float = 300.0,
                cache_dir=None, seed: int = 0, n_starts: int = 6, clock=None, top_k: int = 1,
                top_gap: float | None = None, chance_epsilon: float | None = None, cone_margin: float = 0.0,
                max_reach: float | None = None, pose_confidence: float | None = None) -> StancePlan:
    """Plan a stance.

    Main arguments:
      robot, cave, task: the models (``task.directions`` is the task polytope, lambda included).
      method: "optimal" | "naive" | "heuristic".
    Other arguments:
      formulation: for "optimal": "fast" (default) or "paper" (the literal eq. 3-9 transcription).
      quality: "unit" (q = 1, the original's) or "limit-surface" (lower confidence bound of the
        pull-out force along the nominal pull direction, first task pose, over t_max; per pair).
      confidence: the confidence of that bound, in (0, 1).
      solver: "highs" | "scip": the MILP solver of the paper formulation and the naive planner
        (the fast formulation solves by its own exact search and records solver "bnb"; the naive
        planner with "highs" solves its MILP by an LP branch-and-bound on HiGHS,
        ``rbmc.plan.stance.naive_bnb``, ``details["naive_solver"] == "lp-bnb"``).
      time_limit: planning wall-clock limit, s, in (0, 1e6]. A plan stopped by it is "time_limit".
        Every phase consults it (``rbmc.plan.stance.deadline``: what it bounds and what not);
        ``details["deadline"]`` records the consultations per phase and where it stopped.
      clock: callable returning seconds, for the time limit (default time.perf_counter; tests
        inject a deterministic one).
      cache_dir: folder of the on-disk plan cache (None: no caching).
      seed, n_starts: the local search's random starts.
    Top-K (method "optimal", formulation "fast" only; ``StancePlan.candidates``):
      top_k: how many best distinct assignments to return, integer in [1, MAX_TOP_K]; 1 (default)
        returns no list and plans exactly as without it.
      top_gap: relative gap in [0, 1e3], or None: keep only candidates with metric >=
        best - top_gap |best| (with a large top_k: every assignment within the gap).
    Constraints (every method; ``rbmc.plan.stance.margins``; all off by default):
      chance_epsilon: in (0, 1) or None: cap each pair's tension at the (1 - epsilon) lower bound of
        the site's strength along the nominal pull direction (pairs with cap <= 0 are forbidden).
      cone_margin: rad, in [0, robot.cone_half_angle): booms at least this far inside their cones
        at every nominal pose.
      max_reach: m, in (0, 1e6], or None: the longest boom at any nominal pose.
      pose_confidence: in (0, 1) or None: a per-pair cone margin from the task's pose uncertainty,
        so that with this probability every boom stays in its cone at a trial's sampled poses.
    Returns:
      StancePlan.
    Raises:
      ValueError naming the field for unknown names or out-of-range values.
    """
    method = _name("method", method, METHODS)
    formulation = _name("formulation", formulation, FORMULATIONS)
    quality = check_quality(quality)
    solver = check_solver(solver)
    time_limit = number("time_limit", time_limit, lo=0.0, hi=LIMITS["time"][1], lo_open=True, unit="s")
    for name, obj, cls in (("robot", robot, Robot), ("cave", cave, Cave), ("task", task, Task)):
        if not isinstance(obj, cls):
            raise InputError(f"{name}: expected an rbmc.models.{cls.__name__}, got {type(obj).__name__}")
    confidence = number("confidence", confidence, lo=0.0, hi=1.0, lo_open=True, hi_open=True)
    seed = integer("seed", seed, lo=0)
    n_starts = integer("n_starts", n_starts, lo=1)
    top = check_top(top_k, top_gap, method, formulation)
    margins = check_margins(robot, chance_epsilon, cone_margin, max_reach, pose_confidence)
    if method != "optimal":
        formulation = "-"
    key = rejected = None
    if cache_dir is not None:
        key = _plan_key(robot, cave, task, method, formulation, quality, confidence, solver, time_limit, seed, n_starts,
                        top, margins)
        try:
            hit = _cache.load(cache_dir, key)
            if hit is not None:
                return _valid_cached(hit, robot, cave, method, formulation, quality, _cache.entry_path(cache_dir, key))
        except _cache.BadEntry as e:
            rejected = str(e)
            _log.warning("stance cache: %s; re-planned and overwritten", rejected)
    plan = _plan(robot, cave, task, method, formulation, quality, confidence, solver, Deadline(time_limit, clock),
                 seed, n_starts, top, margins)
    if key is not None and plan.status != "error":  # a failed solve is retried, never cached
        _cache.store(cache_dir, key, plan.to_dict())
    elif rejected is not None:
        _cache.discard(cache_dir, key)
    if rejected is not None:  # reported in the plan (stances.json) and counted in the cell's timings.json
        plan = dataclasses.replace(plan, details={**plan.details, "cache_rejected": rejected})
    return plan


#: Largest top_k accepted.
MAX_TOP_K = 100_000


def check_top(top_k, top_gap, method: str = "optimal", formulation: str = "fast") -> tuple[int, float | None]:
    """Validated (top_k, top_gap); InputError naming the option and its allowed range."""
    top_k = integer("top_k", top_k, lo=1, hi=MAX_TOP_K)
    if top_gap is not None:
        top_gap = number("top_gap", top_gap, lo=0.0, hi=1e3)
    if (top_k > 1 or top_gap is not None) and (method != "optimal" or formulation != "fast"):
        name = "top_k" if top_k > 1 else "top_gap"
        raise InputError(f"{name}: a top-K list needs method 'optimal' with formulation 'fast' "
                         f"(got {method!r}/{formulation!r}); use top_k = 1 and top_gap = None otherwise")
    return top_k, top_gap


def _plan_key(robot, cave, task, method, formulation, quality, confidence, solver, time_limit, seed, n_starts,
              top=(1, None), margins=Margins()) -> str:
    """The stance cache's content key: everything a plan depends on. The top-K and constraint
    options enter it only when set, so default keys are those of the plans without them."""
    extra = {}
    if top != (1, None):
        extra["top"] = {"k": top[0], "gap": top[1]}
    if margins.active:
        extra["margins"] = margins.key()
    return _cache.content_key(**extra,
        robot={"attachments": robot.attachments, "cone_axes": robot.cone_axes, "cone": robot.cone_half_angle,
               "t_max": robot.t_max, "morphology": robot.morphology.value},
        sites=cave.positions, normals=cave.normals,
        strength=[cave.normal_force, cave.transverse_force, cave.normal_stdev, cave.transverse_stdev],
        task=[task.positions, task.quats, task.wrenches, task.directions], method=method,
        formulation=formulation, quality=quality, confidence=confidence if quality != "unit" else None,
        solver=solver, time_limit=time_limit, seed=seed, n_starts=n_starts)


def cached_stance(robot: Robot, cave: Cave, task: Task, method: str = "optimal", *, formulation: str = "fast",
                  quality: str = "unit", confidence: float = 0.95, solver: str = "highs", time_limit: float = 300.0,
                  cache_dir, seed: int = 0, n_starts: int = 6, top_k: int = 1, top_gap: float | None = None,
                  chance_epsilon: float | None = None, cone_margin: float = 0.0,
                  max_reach: float | None = None, pose_confidence: float | None = None) -> StancePlan | None:
    """The plan ``plan_stance`` with these arguments would read from the cache in ``cache_dir``,
    or None when there is no valid entry (nothing is planned; a bad entry is left for
    ``plan_stance`` to re-plan and report). Arguments as ``plan_stance``; not validated here
    beyond what the key needs (a caller passes what it would pass to ``plan_stance``)."""
    top = (top_k, None if top_gap is None else float(top_gap))
    margins = Margins(None if chance_epsilon is None else float(chance_epsilon), float(cone_margin or 0.0),
                      None if max_reach is None else float(max_reach),
                      None if pose_confidence is None else float(pose_confidence))
    if method != "optimal":
        formulation = "-"
    key = _plan_key(robot, cave, task, method, formulation, quality, confidence, solver, float(time_limit), seed,
                    n_starts, top, margins)
    try:
        hit = _cache.load(cache_dir, key)
        if hit is not None:
            return _valid_cached(hit, robot, cave, method, formulation, quality, _cache.entry_path(cache_dir, key))
    except _cache.BadEntry:
        return None
    return None


#: Statuses a plan with a stance (every boom on a site) can carry; the others carry none.
_WITH_STANCE = ("optimal", "time_limit", "gap_limit", "feasible")
_NO_STANCE = ("time_limit", "gap_limit", "infeasible")


def _valid_cached(d: dict, robot: Robot, cave: Cave, method: str, formulation: str, quality: str,
                  path: str) -> StancePlan:
    """The cached plan ``d`` as a StancePlan if it is a possible plan of this problem, else raise
    BadEntry: this method/formulation/quality model, a known status ("error" is never cached), one
    site index per boom, either all -1 (no stance, metric -inf) or distinct sites in range with a
    metric that is a number < inf (-inf: the stance cannot hold the task, which the naive and
    heuristic planners can return), and per-boom bounds 0 <= upper = t_max * quality <= t_max."""
    def bad(why):
        return _cache.BadEntry(f"{path}: invalid cached plan ({why})")

    try:
        plan = StancePlan.from_dict(d, cached=True)
    except (KeyError, TypeError, ValueError, AttributeError) as e:
        raise bad(f"{type(e).__name__}: {e}") from None
    if (plan.method, plan.formulation, plan.quality_model) != (method, formulation, quality):
        raise bad(f"made by {plan.method}/{plan.formulation}/{plan.quality_model}")
    nb, ns = robot.n_booms, cave.n_sites
    a, up, q = plan.assignment, plan.upper, plan.quality
    if a.shape != (nb,) or up.shape != (nb,) or q.shape != (nb,):
        raise bad(f"assignment, upper and quality must have {nb} entries (one per boom)")
    if np.all(a == -1):
        if plan.status not in _NO_STANCE or plan.metric != -math.inf:
            raise bad(f"no stance with status {plan.status!r} and metric {plan.metric}")
        return plan
    if plan.status not in _WITH_STANCE:
        raise bad(f"status {plan.status!r} with a stance")
    if np.any(a < 0) or np.any(a >= ns):
        raise bad(f"site indices must be in [0, {ns - 1}], got {a.tolist()}")
    if np.unique(a).size != nb:
        raise bad(f"booms must be on distinct sites, got {a.tolist()}")
    if math.isnan(plan.metric) or plan.metric == math.inf:  # -inf: a stance that cannot hold the task (naive)
        raise bad(f"metric {plan.metric} is not a number below inf")
    if not (np.all(np.isfinite(up)) and np.all(up >= 0) and np.all(up <= robot.t_max * (1 + 1e-12))
            and np.allclose(q * robot.t_max, up, rtol=1e-12, atol=0)):
        raise bad(f"tension bounds {up.tolist()} are not t_max * quality in [0, {robot.t_max}]")
    for c in plan.candidates:
        ca, cu = np.asarray(c["assignment"]), np.asarray(c["upper"], float)
        if (ca.shape != (nb,) or cu.shape != (nb,) or np.any(ca < 0) or np.any(ca >= ns) or np.unique(ca).size != nb
                or not (np.all(np.isfinite(cu)) and np.all(cu >= 0) and np.all(cu <= robot.t_max * (1 + 1e-12)))):
            raise bad(f"top-K candidate {c['assignment']} is not a stance of {nb} booms on distinct sites")
    return plan


def _plan(robot, cave, task, method, formulation, quality, confidence, solver, deadline, seed, n_starts,
          top=(1, None), margins=Margins()):
    from rbmc.plan.stance import fast, heuristic
    from rbmc.plan.stance.naive import naive_problem
    from rbmc.plan.stance.paper import paper_problem

    t0 = time.perf_counter()
    q = site_qualities(robot, cave, task, quality, confidence=confidence)
    prob = restrict(build_problem(robot, cave, task, q), robot, cave, task, margins)
    if heuristic._assign(prob, np.zeros((prob.n_booms, prob.n_sites))) is None:
        # No assignment respects the cones and one-boom-per-site (e.g. fewer allowed sites than booms).
        return _none_plan(prob, method, formulation, solver, "infeasible", t0, quality,
                          {"reason": "no assignment of every boom to a distinct allowed site"})
    details: dict = {"n_pairs": prob.n_pairs, "deadline": deadline.report()}
    plan = _plan_method(robot, cave, task, prob, method, formulation, quality, solver, deadline, seed, n_starts,
                        t0, details, top)
    plan.details["deadline"] = deadline.report()
    return plan


def _milp(problem, solver, deadline, phase):
    """Solve a built MILP with the time left (the build itself cannot be interrupted)."""
    from rbmc.plan.stance.solve import MilpOutcome

    left = deadline.remaining(phase)
    if left <= 0:
        return MilpOutcome("time_limit", math.nan, math.nan, math.inf, False, 0.0, "time limit reached before the solve")
    return solve_milp(problem, solver, left)


@dataclasses.dataclass(frozen=True)
class _NaiveResult:
    status: str
    objective: float
    gap: float
    has_solution: bool
    x: np.ndarray | None
    message: str
    details: dict


def _naive(prob, solver, deadline) -> _NaiveResult:
    """The naive MILP: with HiGHS by the LP branch-and-bound of ``naive_bnb`` (the cvxpy MILP only
    if a node LP fails), with SCIP as a cvxpy MILP."""
    from rbmc.plan.stance import naive_bnb
    from rbmc.plan.stance.naive import naive_problem

    if solver == "highs":
        if deadline.remaining("naive") <= 0:
            return _NaiveResult("time_limit", math.nan, math.inf, False, None,
                                "time limit reached before the solve", {"naive_solver": "lp-bnb"})
        try:
            res = naive_bnb.solve(prob, deadline)
        except naive_bnb.LpTrouble as e:
            _log.warning("naive planner: %s; solving the MILP instead", e)
        else:
            x = None
            if res.pairs is not None:
                x = np.zeros(prob.n_pairs)
                x[res.pairs] = 1.0
            gap = (abs(res.bound - res.objective) / max(abs(res.objective), 1e-10)
                   if res.pairs is not None and math.isfinite(res.bound) else math.inf)
            return _NaiveResult(res.status, res.objective, gap, res.pairs is not None, x,
                                f"lp branch-and-bound: {res.status}",
                                {"naive_solver": "lp-bnb", "naive_nodes": res.nodes})
    problem, xv = naive_problem(prob)
    out = _milp(problem, solver, deadline, "naive")
    return _NaiveResult(out.status, out.objective, out.gap, out.has_solution,
                        xv.value if out.has_solution else None, out.message, {"naive_solver": "milp"})


def _plan_method(robot, cave, task, prob, method, formulation, quality, solver, deadline, seed, n_starts, t0, details,
                 top=(1, None)):
    from rbmc.plan.stance import fast, heuristic
    from rbmc.plan.stance.paper import paper_problem

    bound, gap, source = math.nan, math.nan, "solver"
    if method == "heuristic":
        res = heuristic.search(prob, n_starts=n_starts, seed=seed, deadline=deadline)
        details.update(evaluations=res.evaluations)
        if res.pairs is None or not math.isfinite(res.metric):
            return _none_plan(prob, method, formulation, solver, "infeasible", t0, quality, details)
        assignment, status, source = prob.site_of[res.pairs], "feasible", "heuristic"
    elif method == "naive":
        out = _naive(prob, solver, deadline)
        details.update(solver_status=out.message, naive_objective=out.objective, naive_gap=out.gap,
                       **out.details)
        if not out.has_solution:
            return _none_plan(prob, method, formulation, solver, out.status, t0, quality, details)
        assignment = _assignment_from_x(prob, out.x)
        status = {"optimal": "feasible"}.get(out.status, out.status)
    elif formulation == "paper":
        problem, x = paper_problem(prob)
        out = _milp(problem, solver, deadline, "paper")
        details.update(solver_status=out.message, solver_objective=out.objective)
        if not out.has_solution:
            return _none_plan(prob, method, formulation, solver, out.status, t0, quality, details)
        assignment = _assignment_from_x(prob, x.value)
        status, bound, gap = out.status, out.bound, out.gap
    else:
        res = fast.solve(prob, seed=seed, n_starts=n_starts, deadline=deadline, top_k=top[0], top_gap=top[1])
        solver = "bnb"  # the fast formulation needs no LP/MILP solver
        details.update(res.details)
        if res.pairs is None:
            return _none_plan(prob, method, formulation, solver, res.status, t0, quality, details)
        assignment, status, bound, gap, source = prob.site_of[res.pairs], res.status, res.bound, res.gap, res.source
    idx = prob.pair_index()[np.arange(prob.n_booms), assignment]
    upper = prob.upper[idx]
    plan_time = time.perf_counter() - t0
    t1 = time.perf_counter()
    metric = reported_metric(robot, cave, task, assignment, upper)
    details["score_time_s"] = time.perf_counter() - t1  # the JAX stance_metric (compiles once per shape)
    if method == "optimal" and math.isfinite(bound) and math.isfinite(metric):
        gap = max(0.0, (bound - metric) / max(abs(metric), 1e-12)) if status != "optimal" else gap
    candidates = ()
    if top != (1, None) and formulation == "fast":
        candidates = _candidates(robot, cave, task, prob, res.top, assignment, metric)
    return StancePlan(
        assignment=_ro(assignment, np.int64), metric=metric, status=status, gap=gap, bound=bound,
        solve_time_s=plan_time, method=method, formulation=formulation, solver=solver,
        incumbent_source=source, quality=_ro(upper / robot.t_max, float), upper=_ro(upper, float),
        quality_model=quality, details=details, candidates=candidates,
    )


def _candidates(robot, cave, task, prob, top, assignment, metric) -> tuple:
    """The search's top-K list as ``StancePlan.candidates``, scored by ``reported_metrics`` (one
    batched call; the plan's own stance first, with the plan's metric), without the stances of negative metric
    after the first (they cannot hold the nominal task, and the search does not rank them)."""
    from rbmc.plan.stance.evaluate import reported_metrics

    # the list is complete for stances that hold the nominal task only
    kept = [np.asarray(pairs) for i, (pairs, m_search) in enumerate(top) if not (i and m_search < 0)]
    sites = [prob.site_of[p] for p in kept]
    ups = [prob.upper[p] for p in kept]
    own = [np.array_equal(a, assignment) for a in sites]
    rest = [i for i, o in enumerate(own) if not o]
    metrics = np.full(len(kept), metric)
    if rest:
        metrics[rest] = reported_metrics(robot, cave, task, np.stack([sites[i] for i in rest]),
                                         np.stack([ups[i] for i in rest]))
    out = [{"assignment": [int(v) for v in a], "metric": float(m), "upper": [float(u) for u in up]}
           for a, up, m in zip(sites, ups, metrics)]
    return tuple(out)
