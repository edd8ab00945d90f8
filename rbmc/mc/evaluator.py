"""The Monte-Carlo study of one or many sweep cells: stances -> trial batches -> records.

``evaluate_planned`` is the pipeline of DESIGN.md, as the paper's Section III-D: for each (task
family, morphology) the trials of every given cell go through the batched stages (sample,
geometry, tensions and outcomes), a float64 re-check of the trials decided near a boundary
(float32 runs), and the physics rollouts; then each cell gets its own records. Cells evaluated
together share chunks: every stance carries its cell's parameters as data (``kernels.Groups``),
so a sweep of many small cells runs at the throughput of one large batch, and each stage is
compiled once per shape for the life of the process (``rbmc.mc.programs``). A cell's records
and summary do not depend on which cells it was evaluated with (tests/mc/test_batching.py).
``evaluate_cell`` plans one cell and evaluates it alone. The bookkeeping (stacking, padding,
chunking, program accounting) is ``rbmc.mc.batch``.

No process-wide JAX state is changed here: a float64 batch runs inside ``jax.enable_x64(True)``
and a float32 one inside ``jax.enable_x64(False)``, whatever the caller has set, and the
persistent compilation cache is the entry point's choice (``enable_compilation_cache``).
"""

from __future__ import annotations

import dataclasses
import time
from concurrent.futures import ThreadPoolExecutor
from typing import Callable, Iterator

import jax
import jax.numpy as jnp
import numpy as np

from rbmc.config import Config
from rbmc.mc.batch import EVALUABLE, Batch, Block, Data, _concat, capacity_of
from rbmc.mc.devices import Placement
from rbmc.mc.planning import PlannedCell, plan_cell, plan_stances
from rbmc.mc.programs import PROGRAMS, ProgramCache, enable_compilation_cache
from rbmc.mc.progress import NullProgress, Progress, as_progress
from rbmc.scenario import build_robot
from rbmc.vocab import FAMILY_INDEX, LABELS, MORPHOLOGIES, PLANNERS

__all__ = ["CellResult", "evaluate_cell", "evaluate_planned", "batch_signature", "resolve_dtype", "plan_stances",
           "enable_compilation_cache", "capacity_of", "LABELS", "EVALUABLE"]


@dataclasses.dataclass
class CellResult:
    """records: per-trial columns; stances: one dict per planned stance; timings: seconds per
    stage (planning, the cell's stance solves summed, and stances_ready, from the planner's start
    until they were handed over, are the cell's own; the others were measured on the batch the
    cell was evaluated in, shared by ``batch_cells`` cells: never add them up across those cells);
    programs: how each stage program of the batch was obtained (``rbmc.mc.programs``)."""

    records: dict[str, np.ndarray]
    stances: list[dict]
    timings: dict[str, float]
    dtype: str
    device: str
    batch_cells: int = 1
    programs: list[dict] = dataclasses.field(default_factory=list)


def resolve_dtype(cfg: Config) -> str:
    if cfg.evaluation.dtype != "auto":
        return cfg.evaluation.dtype
    return "float64" if jax.default_backend() == "cpu" else "float32"


def batch_signature(cfg: Config) -> tuple:
    """Cells with equal signatures can be evaluated together (same dtype, boom count, chunking)."""
    return (resolve_dtype(cfg), cfg.robot.n_booms, cfg.evaluation.chunk_size, cfg.evaluation.refine_chunk,
            cfg.evaluation.shard)


def evaluate_cell(cfg: Config, *, cache_dir: str | None = None,
                  progress: Progress | Callable[[int], None] | None = None,
                  placement: Placement | None = None, programs: ProgramCache | None = None) -> CellResult:
    """Plan and evaluate one cell; ``progress`` receives its stage events (``rbmc.mc.progress``;
    a plain callable gets the number of trials of each finished chunk)."""
    progress = as_progress(progress)
    cell = plan_cell(cfg, cache_dir, progress, workers=cfg.planning.workers)
    return evaluate_planned([cell], progress=progress, placement=placement, programs=programs)[0]


def evaluate_planned(cells: list[PlannedCell], *, progress: Progress | None = None,
                     placement: Placement | None = None, programs: ProgramCache | None = None,
                     capacity: tuple[int, int] | None = None) -> list[CellResult]:
    """Evaluate planned cells of one ``batch_signature`` together; one CellResult per cell, in order.

    ``capacity`` (stances, tasks): pad the stacked stances and tasks to at least these many rows
    (then to a power of two), so that the programs' shapes do not depend on which cells happen
    to be ready together (``rbmc.mc.run`` passes the whole run's counts; default: these cells')."""
    if len({batch_signature(c.cfg) for c in cells}) != 1:
        raise ValueError("evaluate_planned: cells of different batch signatures (dtype, n_booms, chunking)")
    dtype_name = resolve_dtype(cells[0].cfg)
    placement = placement or Placement.create(cells[0].cfg.evaluation.shard, threads=cells[0].cfg.evaluation.host_threads)
    batch = Batch(cells, dtype_name, placement, PROGRAMS if programs is None else programs,
                  progress or NullProgress(), capacity or capacity_of(cells))
    with jax.enable_x64(dtype_name == "float64"):
        for block in batch.blocks():  # one (family, morphology), over the cells that have it
            if not block.entries:
                continue
            data = batch.arrays(block, batch.dtype, refine=batch.refine)  # stacked tasks and stances
            size = batch.chunk_size(block, data)
            chunks = batch.chunks(block.group_of, block.trial_of, size)
            t0, compile0 = time.perf_counter(), batch.timings["compile"]
            for chunk, out in _run_chunks(batch, block, data, chunks, batch.timings, x64=dtype_name == "float64"):
                block.add(chunk, out, batch.timings)
                batch.progress.advance(chunk.n)
            batch.timings["evaluating"] += time.perf_counter() - t0 - (batch.timings["compile"] - compile0)
            records = block.records()
            if batch.refine:
                _refine(batch, block, records)  # float64 re-check of the trials near a boundary
            else:
                records.pop("ambiguous")
                records["refined"] = np.zeros(block.group_of.size, bool)
            _split_by_cell(batch, block, data, records)  # each cell's rows, with its physics rollouts
    batch.progress.stage("done")
    return [_cell_result(batch, k, cell) for k, cell in enumerate(cells)]


def _refine(batch: Batch, block: Block, rec: dict[str, np.ndarray]) -> None:
    """Re-check in float64 the trials whose float32 outcome was decided within their cell's
    ``evaluation.refine_band`` of a boundary (``kernels.ambiguous``), in place: their record
    columns are replaced by the float64 ones and ``refined`` is set. The float64 run draws the
    same samples (every draw is made in float32, see ``rbmc.models.task.standard_normal``), so a
    refined trial is the float64 reference's trial. Every chunk has ``evaluation.refine_chunk``
    trials (padded; ``Placement.refine_trials``), so that one float64 program serves every batch."""
    amb = rec.pop("ambiguous")
    rec["refined"] = np.zeros(amb.size, bool)
    idx = np.flatnonzero(amb)
    if idx.size == 0:
        return
    batch.progress.stage("refining", int(idx.size), "float64 re-check near a boundary")
    t0 = time.perf_counter()
    part = dict.fromkeys(("compile", "sampling", "geometry", "tensions", "transfer", "evaluating"), 0.0)
    with jax.enable_x64(True):
        data = batch.arrays(block, jnp.float64, refine=False)
        chunks = batch.chunks(block.group_of[idx], rec["trial"][idx], batch.refine_chunk)
        for chunk, out in _run_chunks(batch, block, data, chunks, part, x64=True, where=f"{block.where} refine",
                                      announce=False, trials=int(idx.size)):
            rows = idx[chunk.start:chunk.start + chunk.n]
            for k, v in out._asdict().items():
                if k != "ambiguous":
                    rec[k][rows] = np.asarray(v)[: chunk.n]
            rec["refined"][rows] = True
            batch.progress.advance(chunk.n)
    batch.timings["compile"] += part["compile"]
    batch.timings["refine"] += time.perf_counter() - t0 - part["compile"]


def _run_chunks(batch: Batch, block: Block, data: Data, chunks, timings: dict, *, x64: bool,
                where: str | None = None, announce: bool = True, trials: int | None = None) -> Iterator[tuple]:
    """(chunk, its records on the device) for each chunk, in order, each through
    ``batch.stages`` (sample, geometry, tensions). The first chunk runs alone (it compiles the
    programs, and with ``announce`` reports how they were obtained); the others run on
    ``batch.placement.threads`` host threads, at most that many in flight, so a CPU's cores
    work on different chunks. Each chunk's stage seconds are added to ``timings`` as it is
    handed back, so with several threads they are thread-seconds (summed over the threads).
    ``trials``: the pass's trial count (default the block's; ``Batch.compaction``)."""
    threads = batch.placement.threads
    chunks = iter(chunks)
    first = next(chunks, None)
    if first is None:
        return
    yield first, batch.stages(block, data, first, timings, announce=announce, where=where, trials=trials)

    def run(chunk):
        own = dict.fromkeys(timings, 0.0)
        with jax.enable_x64(x64):  # the x64 switch is per thread
            return chunk, batch.stages(block, data, chunk, own, where=where, trials=trials), own

    def merge(done):
        chunk, out, own = done
        for k, v in own.items():
            timings[k] += v
        return chunk, out

    if threads <= 1:
        for chunk in chunks:
            yield merge(run(chunk))
        return
    with ThreadPoolExecutor(threads, thread_name_prefix="rbmc-chunk") as pool:
        pending = []
        for chunk in chunks:
            pending.append(pool.submit(run, chunk))
            if len(pending) >= threads:
                yield merge(pending.pop(0).result())
        for fut in pending:
            yield merge(fut.result())


def _split_by_cell(batch: Batch, block: Block, data: Data, rec: dict[str, np.ndarray]) -> None:
    """Append each member cell's evaluated rows of this block to its parts, with the physics
    columns when its config asks for rollouts."""
    for k in block.members:
        rows = block.cell_of == k
        if not rows.any():
            continue
        part = {key: v[rows] for key, v in rec.items()}
        cfg = batch.cells[k].cfg
        if cfg.physics.enabled:
            t = time.perf_counter()
            _physics_stage(cfg, build_robot(cfg, block.morphology), batch.cells[k].caves, batch.sampler(data),
                           data.groups, data.tasks, part, block.group_of[rows], batch.dtype, batch.progress)
            batch.timings["physics"] = batch.timings.get("physics", 0.0) + time.perf_counter() - t
        block.parts[k].append(part)


def _cell_result(batch: Batch, k: int, cell: PlannedCell) -> CellResult:
    """Cell k's records (its families and morphologies in config order), stances and timings."""
    parts = {(b.family, b.morphology): _concat(b.parts[k]) for b in batch.blocks_seen if k in b.parts}
    chunks = [parts.get((f, m)) for f in cell.cfg.tasks.families for m in cell.cfg.robot.morphologies]
    chunks = [c for c in chunks if c and c["outcome"].size]
    records = {key: np.concatenate([c[key] for c in chunks]) for key in chunks[0]} if chunks else {}
    stances = [dict(cave=ci, family=fam, task=ti, planner=pl, **cell.plans[ci, fam, ti, pl].to_dict())
               for (ci, fam, ti, pl) in cell.plans]
    timings = {"planning": cell.planning_s, "stances_ready": cell.ready_s, **batch.timings}
    return CellResult(records, stances, timings, batch.dtype_name, batch.placement.describe(), len(batch.cells),
                      list(batch.events))


def _physics_stage(cfg, robot, caves, sample, groups, tasks, rec, group_of, dtype, progress=None) -> None:
    """Add the physics columns to one cell's records of a batch (in place); ``group_of`` (n,)
    gives each record's row in ``groups``; ``sample(gi, tj)`` replays the trials' draws."""
    from rbmc.mc import physics

    cols = physics.empty_columns(rec["outcome"].size)
    chosen = physics.select(rec["outcome"], group_of, cfg.physics.max_trials)
    progress = progress or NullProgress()
    progress.stage("physics", int(chosen.size), "MJX rollouts")
    for ci in np.unique(rec["cave"][chosen]):
        idx = chosen[rec["cave"][chosen] == ci]
        samples = sample(jnp.asarray(group_of[idx], jnp.int32), jnp.asarray(rec["trial"][idx], jnp.int32))
        out = physics.rollouts(cfg, robot, caves[int(ci)], groups, tasks, group_of[idx], rec["trial"][idx], samples,
                               dtype)
        for k, v in out.items():
            cols[k][idx] = v
        progress.advance(int(idx.size))
    rec.update(cols)
