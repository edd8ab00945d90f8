"""Stance planning in a process pool (issue 18, ``rbmc.mc.planning.StancePlanner``): the pool's
plans are the in-process plans; identical planning inputs are planned once per run; a worker
that dies does not lose the run; a cave that cannot be built fails only its cell.

The spawned workers import this module to unpickle the job functions below (pytest puts its folder
on sys.path, which "spawn" hands to the workers), which is how a fault reaches a worker."""

import json
import os

import numpy as np

from rbmc.config import expand_sweep, load_config
from rbmc.mc import planning
from rbmc.mc import run as run_module
from rbmc.vocab import StaticOutcome
from rbmc.mc.planning import StancePlanner, _pool_job as REAL_JOB
from rbmc.mc.run import run
from rbmc.models import sample_cave
from rbmc.results import read_parquet

TINY = ["caves.sites=10", "tasks.trials=20", "tasks.families=['single_pose']", "robot.morphologies=['cable']",
        "evaluation.chunk_size=32", "evaluation.progress=false", "planning.time_limit=30", "planning.quality=unit"]
#: a sweep over a parameter the planner does not read: both cells have the same planning inputs
SAME_PLANS = "sweep.tasks.wrench_std=[[1.0, 1.0, 1.0, 0.1, 0.1, 0.1], [2.0, 2.0, 2.0, 0.3, 0.3, 0.3]]"
#: what a plan says about its problem (its solve time and timing details vary run to run)
PLAN_KEYS = ("assignment", "metric", "status", "gap", "bound", "method", "formulation", "solver", "quality",
             "upper", "quality_model")


def _quiet(*_):
    pass


def _plan_all(cells, cache_dir, workers):
    """{(cell key, cave, family, task, planner): plan} of every cell, through a StancePlanner."""
    plans, order = {}, []
    with StancePlanner(cells, cache_dir, workers) as planner:
        assert planner.workers == workers and (planner._pool is not None) == (workers > 1)
        while ready := planner.ready():
            for key, cell in ready:
                assert not isinstance(cell, BaseException), cell
                order.append(key)
                plans.update({(key, *k): p for k, p in cell.plans.items()})
    assert sorted(order) == [key for key, _ in cells]
    return plans


def _comparable(plan) -> dict:
    d = plan.to_dict()
    return {k: d[k] for k in PLAN_KEYS}


def test_pool_plans_equal_in_process_plans():
    cfg = load_config(None, TINY + ["caves.count=2", "sweep.robot.t_max=[25.0, 40.0]"])
    cells = [(k, c) for k, (_, c) in enumerate(expand_sweep(cfg))]
    alone = _plan_all(cells, None, 1)
    pooled = _plan_all(cells, None, 2)
    assert alone.keys() == pooled.keys() and len(alone) == 2 * 2 * 2  # cells x caves x planners
    for k in alone:
        assert _comparable(pooled[k]) == _comparable(alone[k]), k
        assert not pooled[k].cached
    assert any(p.status == "optimal" for p in alone.values())
    # t_max is live: the two cells' plans differ (the tension caps t_max q)
    assert [_comparable(alone[0, *k[1:]]) for k in alone if k[0] == 0] != \
           [_comparable(alone[1, *k[1:]]) for k in alone if k[0] == 1]


def test_identical_planning_inputs_are_planned_once(tmp_path):
    cfg = load_config(None, TINY + ["caves.count=2", SAME_PLANS])
    cells = [(k, c) for k, (_, c) in enumerate(expand_sweep(cfg))]
    assert planning.plan_inputs_digests(cells[0][1]) == planning.plan_inputs_digests(cells[1][1])
    plans = _plan_all(cells, str(tmp_path / "cache"), 2)
    # the first cell's caves are solved (in parallel), the second's read from the cache afterwards
    assert all(not p.cached for k, p in plans.items() if k[0] == 0)
    assert all(p.cached for k, p in plans.items() if k[0] == 1)
    for k, p in plans.items():
        if k[0] == 1:
            assert _comparable(p) == _comparable(plans[0, *k[1:]])
    assert len(list((tmp_path / "cache").rglob("stance-*.json"))) == 2 * 2  # caves x planners


def job_that_dies_on_cave_1(cfg, cave_index, cache_dir):
    """A pool job whose worker process dies (no exception, no result) when it plans cave 1."""
    if cave_index == 1:
        os._exit(3)
    return REAL_JOB(cfg, cave_index, cache_dir)


def test_a_dead_worker_does_not_lose_the_run(tmp_path, monkeypatch):
    # Cave 1 kills its worker: the pool breaks, every pending job fails, and the second cell's
    # jobs (held back until the first cell's identical caves are planned) cannot be submitted.
    # Every cave is then planned in this process and every cell finishes, as without the fault.
    monkeypatch.setattr(planning, "_pool_job", job_that_dies_on_cave_1)
    extra = ["caves.count=2", "planning.workers=2", SAME_PLANS]
    top = run(load_config(None, TINY + extra), str(tmp_path / "faulty"), log=_quiet)
    assert top["complete"] and [c["status"] for c in top["cells"]] == ["done", "done"], top
    monkeypatch.setattr(planning, "_pool_job", REAL_JOB)
    ref = run(load_config(None, TINY + extra[:1] + ["planning.workers=1", SAME_PLANS]), str(tmp_path / "ref"),
              log=_quiet)
    for name in ("summary.json", "cells/cell-0000/summary.json", "cells/cell-0001/summary.json"):
        assert (tmp_path / "faulty" / name).read_bytes() == (tmp_path / "ref" / name).read_bytes(), name
    for cell in ("cell-0000", "cell-0001"):
        stances = json.loads((tmp_path / "faulty/cells" / cell / "stances.json").read_text())
        assert sorted(s["cave"] for s in stances) == [0, 0, 1, 1]


def _sites_file(path, seed):
    path.write_text(json.dumps(sample_cave(10, seed).to_sites()))
    return str(path)


def test_a_cave_that_cannot_be_built_fails_only_its_cell(tmp_path, monkeypatch):
    # A sites file is checked when the config loads (and again when the sweep expands), so this
    # one breaks while the run is under way, just before its caves are built.
    files = [_sites_file(tmp_path / f"sites-{k}.json", k) for k in range(3)]
    cfg = load_config(None, TINY + ["caves.count=1", "planning.workers=2", f"sweep.caves.sites_file={files}"])

    class SitesFileBreaks(StancePlanner):
        def __init__(self, *args, **kwargs):
            (tmp_path / "sites-1.json").write_text("{not json")
            super().__init__(*args, **kwargs)
            assert self._pool is not None  # two good cells: two jobs, planned in the pool

    monkeypatch.setattr(run_module, "StancePlanner", SitesFileBreaks)
    top = run(cfg, str(tmp_path / "r"), log=_quiet)
    assert [c["status"] for c in top["cells"]] == ["done", "error", "done"] and not top["complete"], top
    assert "sites-1.json" in top["cells"][1]["error"] and "JSON" in top["cells"][1]["error"], top["cells"][1]
    for cell in ("cell-0000", "cell-0002"):
        rec = read_parquet(str(tmp_path / "r/cells" / cell / "records.parquet"))
        assert rec["outcome"].size == 2 * 20 and np.any(rec["outcome"] != StaticOutcome.NOT_EVALUATED)
    assert not (tmp_path / "r/cells/cell-0001/checksums.json").exists()  # unsealed: a re-run redoes it


def _worker_cache_setting() -> tuple:
    import jax

    return jax.config.jax_compilation_cache_dir, os.environ.get("RBMC_JAX_CACHE")


def test_workers_follow_the_parents_persistent_compilation_cache(tmp_path, monkeypatch):
    """A worker uses the parent's persistent compilation cache (so a robust plan's selection
    loads what an earlier pool compiled), and none when the parent has none."""
    import concurrent.futures as cf
    import multiprocessing

    monkeypatch.delenv("RBMC_JAX_CACHE", raising=False)
    monkeypatch.delenv("JAX_COMPILATION_CACHE_DIR", raising=False)
    ctx = multiprocessing.get_context("spawn")
    for parent in (str(tmp_path / "jax-cache"), None):
        with cf.ProcessPoolExecutor(1, mp_context=ctx, initializer=planning._worker_init, initargs=(parent,)) as pool:
            folder, env = pool.submit(_worker_cache_setting).result()
        assert folder == parent and env == parent


def _search_threads() -> tuple:
    import numba

    from rbmc.plan.stance import search_kernels  # noqa: F401  (the search's import)

    return os.environ.get("NUMBA_NUM_THREADS"), numba.get_num_threads()


def test_workers_give_the_exact_search_their_share_of_the_cores(monkeypatch):
    """A worker's exact stance search runs its compiled loops on the threads the pool gives it
    (initargs), unless the user set NUMBA_NUM_THREADS, which is kept."""
    import concurrent.futures as cf
    import multiprocessing

    ctx = multiprocessing.get_context("spawn")
    for user, share, want in ((None, 1, 1), ("1", 2, 1)):
        if user is None:
            monkeypatch.delenv("NUMBA_NUM_THREADS", raising=False)
        else:
            monkeypatch.setenv("NUMBA_NUM_THREADS", user)
        with cf.ProcessPoolExecutor(1, mp_context=ctx, initializer=planning._worker_init,
                                    initargs=(None, share)) as pool:
            assert pool.submit(_search_threads).result() == (str(want), want)


def test_robust_selection_deferred_to_the_parent_gives_the_workers_plans():
    """On an accelerator the workers make a robust stance's top-K candidates and the parent runs
    its selection (``select_here``); forced here on the CPU, the plans (and each selection's
    trials and choice) equal those of planning in-process (the workers' own selection is the
    pool path of the test above)."""
    cfg = load_config(None, TINY + ["caves.count=2", "planning.planners=['optimal', 'robust']", "planning.top_k=4",
                                    "planning.robust_max_trials=128"])
    cells = [(0, cfg)]

    def plans(workers, select_here):
        with StancePlanner(cells, None, workers, select_here=select_here) as planner:
            assert planner.select_here is select_here
            (_, cell), = planner.ready()
        assert not isinstance(cell, BaseException), cell
        return cell.plans

    here, alone = plans(2, True), plans(1, False)
    assert here.keys() == alone.keys() and len(here) == 2 * 2  # caves x planners
    for k in here:
        assert not isinstance(here[k], planning.DeferredSelection)
        assert _comparable(here[k]) == _comparable(alone[k]), k
    robust = [k for k in here if k[-1] == "robust"]
    for k in robust:
        for key in ("chosen", "trials", "successes", "trials_per_candidate"):
            assert here[k].details[key] == alone[k].details[key], (k, key)
        assert here[k].details["candidates_time_s"] > 0
    assert any(len(here[k].details["metrics"]) == 4 for k in robust)
