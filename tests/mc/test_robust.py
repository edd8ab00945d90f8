"""The robust planner in the Monte-Carlo runs (rbmc.mc.robust): its choice against the evaluator's
held-out trials, the disjoint selection seed stream, the stance cache, and its config keys."""

import json
import os

import jax
import numpy as np
import pytest

from rbmc.config import load_config
from rbmc.config.loader import ConfigError
from rbmc.mc import kernels
from rbmc.mc.batch import stack_tasks, task_key
from rbmc.mc.evaluator import evaluate_cell
from rbmc.vocab import labels
from rbmc.mc.planning import plan_cave
from rbmc.mc.robust import SELECTION_SALT, plan_robust, selection_key
from rbmc.mc.run import config_hash
from rbmc.scenario import build_caves, build_robot, build_tasks
from rbmc.stats import wilson

# A 10-site cave (the smoke config's first, unit quality) whose optimal pick-and-place stance fails often and whose top-8 list holds a much
# better stance (candidate 7 of 8 succeeded 55 / 64 selection trials against the optimum's 24).
SMOKE = os.path.join(os.path.dirname(__file__), "..", "..", "configs", "smoke.toml")
BASE = ["seed=1", "caves.count=1", "caves.sites=10", "tasks.families=['pick_and_place']", "tasks.trials=400",
        "robot.morphologies=['cable']", "planning.planners=['optimal', 'robust']", "planning.top_k=8",
        "planning.robust_max_trials=256", "planning.workers=1", "planning.time_limit=60",
        "evaluation.progress=false", "evaluation.chunk_size=4096", "evaluation.dtype=float64"]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    cfg = load_config(SMOKE, BASE)
    cache = str(tmp_path_factory.mktemp("stance-cache"))
    first = evaluate_cell(cfg, cache_dir=cache)
    second = evaluate_cell(cfg, cache_dir=cache)
    return cfg, cache, first, second


def _rates(res):
    rec = res.records
    code = {p: i for i, p in enumerate(labels(load_config(SMOKE, BASE).planning.planners)["planner"])}
    out = {}
    for name in ("optimal", "robust"):
        ok = rec["outcome"][rec["planner"] == code[name]] == 0  # Outcome.SUCCESS
        out[name] = (int(ok.sum()), int(ok.size))
    return out


def test_robust_beats_optimal_on_held_out_trials(runs):
    cfg, _, first, _ = runs
    stances = {s["planner"]: s for s in first.stances}
    rob, opt = stances["robust"], stances["optimal"]
    d = rob["details"]
    assert rob["method"] == "robust" and rob["status"] == "feasible"
    assert len(d["metrics"]) == 8 and d["metrics"][0] == pytest.approx(opt["metric"], rel=1e-12)
    # The optimum is the first candidate; robust chose another, by its selection successes.
    assert rob["candidates"][0]["assignment"] == opt["assignment"]
    assert rob["assignment"] != opt["assignment"]
    assert rob["assignment"] == rob["candidates"][d["chosen"]]["assignment"]
    assert d["successes"][d["chosen"]] == max(k for k, n in zip(d["successes"], d["trials_per_candidate"])
                                              if n == d["trials_chosen"])
    assert d["ci"] == pytest.approx(list(wilson(d["successes"][d["chosen"]], d["trials_chosen"])))
    assert d["trials"] == sum(d["trials_per_candidate"]) and -1 <= d["spearman"] <= 1
    # Held-out evaluation trials (the cell seed's own stream): robust succeeds more, CIs apart.
    r = _rates(first)
    (kr, nr), (ko, no) = r["robust"], r["optimal"]
    assert nr == no == cfg.tasks.trials
    assert kr / nr >= ko / no
    assert wilson(kr, nr)[0] > wilson(ko, no)[1], r
    # The selection estimate and the held-out rate agree within their intervals.
    assert wilson(kr, nr)[0] <= d["ci"][1] and d["ci"][0] <= wilson(kr, nr)[1]


def test_robust_stance_served_from_cache(runs):
    cfg, cache, first, second = runs
    a = {s["planner"]: s for s in first.stances}
    b = {s["planner"]: s for s in second.stances}
    assert b["robust"]["assignment"] == a["robust"]["assignment"]
    assert b["robust"]["details"]["successes"] == a["robust"]["details"]["successes"]
    for k in a["robust"]["details"]:  # the record is the stored one (times included)
        assert b["robust"]["details"][k] == a["robust"]["details"][k]
    np.testing.assert_array_equal(first.records["outcome"], second.records["outcome"])
    # The cache-only path (a resumed run) finds it; other selection settings do not.
    robot = build_robot(cfg, "cable")
    cave = build_caves(cfg)[0]
    task = build_tasks(cfg, robot, "pick_and_place", 0)[0]
    hit = plan_robust(cfg, robot, cave, task, 0, "pick_and_place", 0, cache, cache_only=True)
    assert hit is not None and hit.cached and list(hit.assignment) == a["robust"]["assignment"]
    other = load_config(SMOKE, BASE + ["planning.robust_confidence=0.9"])
    assert plan_robust(other, robot, cave, task, 0, "pick_and_place", 0, cache, cache_only=True) is None
    assert plan_cave(other, cave, 0, cache, cache_only=True) is None
    tasks, plans = plan_cave(cfg, cave, 0, cache, cache_only=True)
    assert plans[0, "pick_and_place", 0, "robust"].cached


def _draws(key, task, n):
    """The sampled (wrenches, z) of trials 0..n-1 of ``task`` drawn from ``key`` (float64)."""
    with jax.enable_x64(True):
        t = jax.tree_util.tree_map(jax.numpy.asarray, stack_tasks([(task, key)], np.float64))
        s = kernels.sample(t, np.zeros(n, np.int32), np.arange(n, dtype=np.int32), 8, np.float64)
        return np.concatenate([np.asarray(s.wrenches).reshape(n, -1), np.asarray(s.z),
                               np.asarray(s.positions).reshape(n, -1)], axis=1)


def test_selection_trials_are_disjoint_from_evaluation_trials():
    cfg = load_config(SMOKE, BASE + ["tasks.position_std=0.05"])
    robot = build_robot(cfg, "cable")
    task = build_tasks(cfg, robot, "pick_and_place", 0)[0]
    n = 512
    sel = _draws(selection_key(cfg.seed, 0, "pick_and_place", 0), task, n)
    # Evaluation trials of every nearby cell seed, cave and task index, and of the same cell.
    for seed, cave, ti in [(cfg.seed, 0, 0), (cfg.seed, 1, 0), (cfg.seed, 0, 1), (0, 0, 0), (SELECTION_SALT, 0, 0)]:
        ev = _draws(task_key(seed, cave, "pick_and_place", ti), task, n)
        equal = (sel[:, None, :] == ev[None, :, :]).all(axis=2)
        assert not equal.any(), (seed, cave, ti)
        # and no selection strength draw equals an evaluation one, even coordinate-wise per row
        assert not (sel[:, None, 24:32] == ev[None, :, 24:32]).all(axis=2).any()
    # The comparison detects equal trials: the evaluation stream against itself, shifted by one.
    ev = _draws(task_key(cfg.seed, 0, "pick_and_place", 0), task, n)
    assert (ev[1:, None, :] == ev[None, :, :]).all(axis=2).sum() == n - 1
    # Selection keys of all caves a config may have never equal an evaluation task key.
    ev_keys = {tuple(task_key(cfg.seed, c, "pick_and_place", 0)) for c in range(64)}
    sel_keys = {tuple(selection_key(cfg.seed, c, "pick_and_place", 0)) for c in range(64)}
    assert not ev_keys & sel_keys


def test_evaluation_keys_unchanged_by_the_refactor():
    # batch.task_key is the chain the evaluator always used (fold_in of the seed by cave, family, task).
    root = jax.random.PRNGKey(7)
    ref = jax.random.fold_in(jax.random.fold_in(jax.random.fold_in(root, 3), 1), 2)
    assert np.array_equal(task_key(7, 3, "pick_and_place", 2), np.asarray(ref))


@pytest.mark.parametrize("override, field", [
    ("planning.top_k=0", "planning.top_k"), ("planning.top_k=100001", "planning.top_k"),
    ("planning.top_k=2.5", "planning.top_k"), ("planning.robust_confidence=1.0", "planning.robust_confidence"),
    ("planning.robust_confidence=0", "planning.robust_confidence"),
    ("planning.robust_first_trials=0", "planning.robust_first_trials"),
    ("planning.robust_max_trials=32", "planning.robust_max_trials"),
    ("planning.chance_epsilon=1.5", "planning.chance_epsilon"), ("planning.max_reach=0", "planning.max_reach"),
    ("planning.cone_margin=-0.1", "planning.cone_margin"), ("planning.planners=['robust', 'best']", "planning.planners"),
    ("planning.robust_tolerance=1", "planning.robust_tolerance"),
    ("planning.robust_tolerance=-0.01", "planning.robust_tolerance"),
    ("planning.robust_score='sim'", "planning.robust_score"),
    ("planning.robust_prefer='workspace'", "planning.robust_prefer"),
    ("planning.robust_cone_margins=[-0.1]", "planning.robust_cone_margins"),
    ("planning.robust_cone_margins=[1.6]", "planning.robust_cone_margins"),  # past the 90-degree half-angle
])
def test_config_errors_name_the_key(override, field):
    with pytest.raises(ConfigError) as e:
        load_config(None, [override])
    msg = str(e.value)
    assert field in msg and "\n" not in msg, msg


def test_config_hash_unchanged_without_the_new_keys():
    base = load_config(None, [])
    assert config_hash(load_config(None, ["planning.top_k=64", "planning.robust_confidence=0.95",
                                          "planning.cone_margin=0.0", "planning.robust_tolerance=0.02",
                                          "planning.robust_score='static'", "planning.robust_cone_margins=[]",
                                          "planning.robust_prefer='success'"])) == config_hash(base)
    assert config_hash(load_config(None, ["planning.robust_prefer='cone_slack'"])) != config_hash(base)
    assert config_hash(load_config(None, ["planning.robust_tolerance=0.01"])) != config_hash(base)
    assert config_hash(load_config(None, ["planning.top_k=8"])) != config_hash(base)
    dump = base.model_dump(mode="json")["planning"]
    assert not {"top_k", "robust_confidence", "robust_first_trials", "robust_max_trials", "robust_tolerance",
                "robust_score", "chance_epsilon", "cone_margin", "max_reach"} & set(dump)
    cfg = load_config(None, ["planning.planners=['robust']", "planning.max_reach=20", "planning.top_k=3"])
    assert cfg.planning.top_k == 3 and cfg.planning.max_reach == 20.0
    assert json.loads(json.dumps(cfg.model_dump(mode="json")))["planning"]["max_reach"] == 20.0
    assert labels(base.planning.planners)["planner"] == ["naive", "optimal"]
    assert labels(cfg.planning.planners)["planner"] == ["naive", "optimal", "robust"]


def test_cli_plan_method_robust(tmp_path, capsys):
    from rbmc.cli import main
    from rbmc.models import sample_cave

    sites = tmp_path / "cave.json"
    sample_cave(10, 3).save(sites)
    out = tmp_path / "plan.json"
    assert main(["plan", "--sites", str(sites), "--method", "robust", "--top-k", "3", "--max-trials", "128",
                 "--json", str(out)]) == 0
    printed = capsys.readouterr().out
    plan = json.loads(out.read_text())
    d = plan["details"]
    assert plan["method"] == "robust" and plan["assignment"] == plan["candidates"][d["chosen"]]["assignment"]
    k, n = d["successes"][d["chosen"]], d["trials_chosen"]
    assert d["estimate"] == k / n and 1 <= n <= 128 and d["ci"] == pytest.approx(list(wilson(k, n)))
    assert f"robust stance {' '.join(str(a) for a in plan['assignment'])}" in printed
    assert f"success {k / n:.3f}" in printed


@pytest.mark.slow
def test_physics_score_is_the_rollouts_of_the_static_successes():
    """robust_score = "physics": a pair succeeds when it is a static success AND its own rollout
    (rbmc.mc.physics.rollouts on exactly that trial, computed here unpadded) ends held or
    recovered; large impulses make some static successes fail in the physics score."""
    from rbmc.mc import physics
    from rbmc.mc.robust import Scorer, candidate_args, candidate_list
    from rbmc.plan.stance import plan_stance
    from rbmc.vocab import PhysicsOutcome

    cfg = load_config(SMOKE, BASE + ["planning.top_k=2", "planning.robust_score='physics'", "physics.duration=1.0",
                                     "physics.settle_time=0.5", "physics.impulse_count=1",
                                     "physics.impulse_force=20.0"])
    robot = build_robot(cfg, "cable")
    cave = build_caves(cfg)[0]
    task = build_tasks(cfg, robot, "pick_and_place", 0)[0]
    cands = candidate_list(plan_stance(robot, cave, task, "optimal", **candidate_args(cfg)))
    with jax.enable_x64(True):
        key = selection_key(cfg.seed, 0, "pick_and_place", 0)
        scorer = Scorer(cfg, cave, task, cands, key, np.float64, 8)
        got = scorer(np.arange(2), np.arange(8))
        static_cfg = load_config(SMOKE, BASE + ["planning.top_k=2"])
        static = Scorer(static_cfg, cave, task, cands, key, np.float64, 8)(np.arange(2), np.arange(8))
        tasks, groups = scorer.data["cable"]
        size = scorer.size
        gp, tp = np.zeros(size, np.int32), np.zeros(size, np.int32)
        gp[:16], tp[:16] = np.repeat(np.arange(2), 8), np.tile(np.arange(8), 2)
        _, chunk = scorer._static("cable", tasks, groups, gp, tp)
        idx = np.flatnonzero(static.ravel())
        sub = jax.tree.map(lambda x: x[idx], chunk)
        ref = physics.rollouts(cfg, robot, cave, groups, tasks, gp[idx], tp[idx], sub, np.float64)
    held = np.isin(ref["physics_outcome"], (PhysicsOutcome.HELD, PhysicsOutcome.RECOVERED))
    want = np.zeros(16, bool)
    want[idx] = held
    np.testing.assert_array_equal(got.ravel(), want)
    assert static.sum() > 0 and got.sum() < static.sum(), (got.sum(), static.sum())


def test_margin_pools_and_the_cone_slack_preference(tmp_path):
    """robust_cone_margins joins the top-K lists planned with larger cone margins (each distinct
    stance once, every one of a margin pool at least that far inside its cones); with
    robust_prefer = "cone_slack" the choice is certified within the tolerance of the best, and on
    Fig. 7's first cave (whose hold succeeds in ~99-100 % of trials for most candidates: the
    near-ties the preference is for) it is a candidate of the largest slack, where the plain
    selection picks a tighter stance."""
    from rbmc.mc.robust import candidate_args
    from rbmc.plan.stance import plan_stance

    over = ["caves.count=1", "tasks.families=['single_pose']", "robot.morphologies=['cable']",
            "planning.planners=['optimal', 'robust']", "planning.top_k=8", "planning.robust_max_trials=2048",
            "planning.workers=1", "evaluation.progress=false", "evaluation.dtype=float64",
            "planning.robust_cone_margins=[0.35]"]
    fig7 = os.path.join(os.path.dirname(SMOKE), "paper", "fig7.toml")
    cfg = load_config(fig7, over)
    robot = build_robot(cfg, "cable")
    (cave,) = build_caves(cfg)
    (task,) = build_tasks(cfg, robot, "single_pose", 0)
    cache = str(tmp_path)
    chosen = {}
    for prefer in ("success", "cone_slack"):
        c = load_config(fig7, over + [f"planning.robust_prefer='{prefer}'"])
        chosen[prefer] = plan_robust(c, robot, cave, task, 0, "single_pose", 0, cache)
    d = chosen["cone_slack"].details
    pool = np.array(d["pool_of_candidate"])
    assert d["cone_margins"] == [0.0, 0.35] and set(pool) == {0, 1}
    own = plan_stance(robot, cave, task, "optimal", cache_dir=cache, **candidate_args(cfg))
    wide = plan_stance(robot, cave, task, "optimal", cache_dir=cache, **candidate_args(cfg, 0.35))
    slack = np.array(d["cone_slack"])
    assert np.all(slack[pool == 1] >= 0.35 - 1e-9) and slack[pool == 0].min() < 0.35
    key = lambda plan: [tuple(c["assignment"]) for c in plan.candidates]  # noqa: E731
    joined = key(own) + [a for a in key(wide) if a not in set(key(own))]
    assert key(chosen["cone_slack"]) == key(chosen["success"]) == joined  # the list the details index
    assert (pool == 1).sum() == len(joined) - len(key(own))
    # the recorded slack against the geometry computed here with scipy's rotations: per boom, the
    # cone half-angle minus the angle between (site - attachment at the pose) and the rotated axis
    from scipy.spatial.transform import Rotation

    def slack_of(assignment):
        worst = np.inf
        for pos, q in zip(task.positions, task.quats):
            rot = Rotation.from_quat([float(q[1]), float(q[2]), float(q[3]), float(q[0])])  # wxyz -> xyzw
            d = cave.positions[np.asarray(assignment)] - (pos + rot.apply(np.array(robot.attachments)))
            d /= np.linalg.norm(d, axis=1, keepdims=True)
            angle = np.arccos(np.clip(np.sum(d * rot.apply(np.array(robot.cone_axes)), axis=1), -1, 1))
            worst = min(worst, float(np.min(robot.cone_half_angle - angle)))
        return worst

    cands = chosen["cone_slack"].candidates
    assert [slack_of(c["assignment"]) for c in cands] == pytest.approx(list(slack), abs=1e-9)
    assert slack_of(chosen["cone_slack"].assignment) == pytest.approx(slack[d["chosen"]], abs=1e-9)
    assert d["resolved"] and d["prefer"] == "cone_slack"
    plain = chosen["success"].details
    # on this cave a largest-slack candidate (a margin stance) is tolerance-good: it is chosen, the
    # plain selection's choice (a tighter stance) is not, and the estimates are within the tolerance
    assert slack[d["chosen"]] == slack.max() > slack[plain["chosen"]]
    assert d["estimate"] >= plain["estimate"] - cfg.planning.robust_tolerance
