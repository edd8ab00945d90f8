"""The README's results tables, generated from the JSONs under results/, and its quoted numbers.

    python experiments/readme_tables.py --check   # exit 1 (with a diff) when README.md disagrees
    python experiments/readme_tables.py --write   # rewrite the generated blocks of README.md

A generated block is the text between ``<!-- generated: NAME -->`` and ``<!-- /generated -->``;
TABLES maps NAME to the function that writes it. Numbers in prose are listed in QUOTES: a README
phrase (exact substring) with ``{}`` where the number goes, the JSON it comes from and how the
number is computed and formatted. tests/test_readme_numbers.py runs the check. The paper's and
the original code's figures and the targets (columns of the performance table) are quoted from
the paper and the issues, not measured, so they are constants here.

A value taken from a JSON that an older rbmc made and that results/ARCHIVAL.toml does not list is
marked with a dagger (see tests/test_results_fresh.py): regenerate the JSON, then ``--write``.
"""

from __future__ import annotations

import argparse
import difflib
import json
import math
import os
import re
import statistics
import sys
import tomllib
from dataclasses import dataclass
from typing import Callable

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BLOCK = re.compile(r"(<!-- generated: (?P<name>[\w-]+) -->\n)(?P<body>.*?)(<!-- /generated -->)", re.S)
STALE = "\u2020"  # marks a value from a JSON made by older code, not listed as archival
HISTORICAL = "\u2021"  # marks a value from a JSON listed as historical in results/ARCHIVAL.toml (older code, not re-run)


class SourceError(ValueError):
    """A JSON the README needs is missing or lacks a key (one line: the file and the key)."""


def _version() -> str:
    sys.path.insert(0, ROOT)
    import rbmc

    return rbmc.__version__


class Results:
    """Reads results/*.json once each and tells whether a file is current."""

    def __init__(self, root: str = ROOT):
        self.root = root
        self._cache: dict[str, dict] = {}
        path = os.path.join(root, "results", "ARCHIVAL.toml")
        self.archival = {}
        if os.path.exists(path):
            with open(path, "rb") as f:
                self.archival = tomllib.load(f).get("archival", {})
        self.version = _version()
        self.used: set[str] = set()

    def __call__(self, rel: str):
        if rel not in self._cache:
            try:
                with open(os.path.join(self.root, rel)) as f:
                    self._cache[rel] = json.load(f)
            except (OSError, ValueError) as e:
                raise SourceError(f"{rel}: cannot read ({e})") from None
        self.used.add(rel)
        return self._cache[rel]

    def get(self, rel: str, *keys):
        node = self(rel)
        for k in keys:
            try:
                node = node[k]
            except (KeyError, IndexError, TypeError):
                raise SourceError(f"{rel}: no {'/'.join(map(str, keys))} (stopped at {k!r})") from None
        return node

    def mark(self, rel: str) -> str:
        """'' when rel is current or archival, else the stale marker."""
        prov = self(rel).get("provenance") if isinstance(self(rel), dict) else None
        current = isinstance(prov, dict) and prov.get("rbmc") == self.version and prov.get("commit")
        if current:
            return ""
        if rel in self.archival:
            return HISTORICAL if self.archival[rel].get("kind") == "historical" else ""
        return STALE


# --- number formats ----------------------------------------------------------------------------

def sig(x: float, n: int = 2) -> str:
    """x to n significant digits, trailing zeros kept below 10 (0.50, 2.7, 22, 120)."""
    if x == 0:
        return "0"
    digits = n - 1 - math.floor(math.log10(abs(x)))
    return f"{x:.{max(digits, 0)}f}" if digits > 0 else f"{round(x, digits):.0f}"


def sci(x: float) -> str:
    """1.4e4 style (two significant digits)."""
    mant, exp = f"{x:.1e}".split("e")
    return f"{mant}e{int(exp)}"


def pct(x: float) -> str:
    """A fraction as a percentage with up to 3 decimals, trailing zeros dropped (100, 99.99, 99.975)."""
    return f"{100 * x:.3f}".rstrip("0").rstrip(".")


def small(x: float) -> str:
    """A small positive number as 2.6e-3 (or 0.05 from 0.01 up)."""
    return sig(x) if x >= 0.01 else sci(x)


def span(values, fmt=sig, unit: str = "") -> str:
    lo, hi = fmt(min(values)), fmt(max(values))
    return f"{lo}{unit}" if lo == hi else f"{lo}-{hi}{unit}"


# --- stance -----------------------------------------------------------------------------------

STANCE_ALONE = "results/bench/stance-fast-alone.json"
GEOMETRY = ("results/bench/geometry-cpu.json", "results/bench/geometry-h100.json", "results/bench/geometry-h200.json")
STANCE_BOTH = "results/bench/stance.json"
STANCE_ALONE_BEFORE = "results/bench/stance-fast-alone-before.json"  # the previous revision, run right after


def stance_50_hold_vs_milp(r: Results) -> tuple:
    """50-site hold: on how many of the caves the fast search's incumbent (alone, 30 s) is at least
    the paper MILP's after its 120 s (stance.json), and the smallest margin fast - MILP."""
    def metrics(rel, form):
        return {x["seed"]: x["metric"] for x in r.get(rel, "rows") if x["n_sites"] == 50 and x["task"] == "hold"
                and x["formulation"] == form and x["method"] == "optimal"}
    fast, milp = metrics(STANCE_ALONE, "fast"), metrics(STANCE_BOTH, "paper")
    seeds = sorted(set(fast) & set(milp))
    ok = sum(fast[k] >= milp[k] - 1e-9 for k in seeds)
    return str(ok), str(len(seeds)), f"{min(fast[k] - milp[k] for k in seeds):+.2f}"
BOLD = {("hold", 30), ("pick_and_place", 20), ("pick_and_place", 50)}  # the targets' rows
TASK_NAME = {"hold": "hold", "pick_and_place": "pick-and-place"}


def _statuses(s: dict, rows: list[dict] | None = None) -> str:
    order = ["optimal", "time_limit", "infeasible", "feasible", "error"]
    parts = []
    for name in sorted(s["statuses"], key=lambda k: order.index(k) if k in order else len(order)):
        n = s["statuses"][name]
        text = f"{n} {name.replace('_', ' ')}"
        if name == "time_limit" and s.get("max_gap") is not None:
            text += f" (gap <= {sig(s['max_gap'])})"
        if name == "optimal" and rows is not None:
            text += " (" + ", ".join(f"{r['solve_time_s']:.0f} s" for r in rows if r["status"] == "optimal") + ")"
        parts.append(text)
    return ", ".join(parts)


def _stance_cell(s: dict, limit: float, bold: bool, rows: list[dict] | None) -> str:
    if set(s["statuses"]) == {"time_limit"}:
        return f"{limit:g} (limit), {_statuses(s)}"
    med = sig(s["median_s"])
    med = f"**{med}**" if bold else med
    at_limit = s["median_s"] >= 0.99 * limit
    if at_limit:  # most timed out: say when the rest proved optimality
        return f"{med} / {sig(s['max_s'])}, " + _statuses(s, rows)
    return f"{med} / {sig(s['max_s'])}, {_statuses(s)}"


def _ratios(s: dict) -> str:
    if s.get("median_ratio") is None:
        return sig(s["median_s"])
    return f"{sig(s['median_s'])}; median {s['median_ratio']:.2f}, min {s['min_ratio']:.2f}"


def stance_table(r: Results) -> str:
    alone, both = r(STANCE_ALONE), r(STANCE_BOTH)
    fast_limit = r.get(STANCE_BOTH, "args", "fast_time_limit")
    paper_limit = r.get(STANCE_BOTH, "args", "paper_time_limit")
    ma, mb = r.mark(STANCE_ALONE), r.mark(STANCE_BOTH)
    lines = [f"| task / sites | fast, alone{ma} | fast, beside the paper run{mb} | paper (HiGHS, {paper_limit:g} s "
             f"limit){mb} | heuristic (s); metric / optimum{ma} |", "|---|---|---|---|---|"]
    for task in r.get(STANCE_BOTH, "args", "tasks"):
        for n in r.get(STANCE_BOTH, "args", "sizes"):
            key = f"{task}/{n}"
            a = r.get(STANCE_ALONE, "summary", f"{key}/fast")
            b = r.get(STANCE_BOTH, "summary", f"{key}/fast")
            p = r.get(STANCE_BOTH, "summary", f"{key}/paper")
            h = r.get(STANCE_ALONE, "summary", f"{key}/heuristic")
            prows = [x for x in both["rows"] if x["n_sites"] == n and x["task"] == task and x["formulation"] == "paper"]
            beside = _stance_cell(b, fast_limit, False, None)
            if b["statuses"] == a["statuses"] and b.get("max_gap") == a.get("max_gap") and "(limit)" not in beside:
                beside = f"{sig(b['median_s'])} / {sig(b['max_s'])}, same"
            lines.append(f"| {TASK_NAME.get(task, task)} / {n} | {_stance_cell(a, fast_limit, (task, n) in BOLD, None)} "
                         f"| {beside} | {_stance_cell(p, paper_limit, False, prows)} | {_ratios(h)} |")
    return "\n".join(lines) + "\n"


# --- tension ----------------------------------------------------------------------------------

TENSION_CPU = "results/bench/tension.json"
TENSION_GPU = "results/bench/tension-h100.json"  # lane compaction on; "before": the TF32-product tree, same run
TENSION_GPU_PLAIN = "results/bench/tension-h100-uncompacted.json"  # compaction off (d39cdc8, one H100 call)
TENSION_GPU_COMPACTED = "results/bench/tension-h100-compacted-d39cdc8.json"  # compaction on, the next call
#: float32, the fastest of 3 timed passes per program (bench_tension --repeats 3; a52caf0, one H100 call)
TENSION_GPU_REPEATS = "results/bench/tension-h100-repeats.json"
TENSION_GPU_BUDGET = "results/bench/tension-h100-compaction-budget.json"  # compaction variants, booms, same call


def _tension_rows(r: Results, rel: str, key: str, part: str = "jax") -> dict[int, float]:
    """Solves/s per batch of one (morphology/dtype) in one file; part "before": the earlier tree
    measured in the same run (bench_tension --before)."""
    return {row["batch"]: row["solves_per_s"] for row in r(rel).get(part, {}).get(key, [])}


def tension_table(r: Results) -> str:
    """Solves/s per (morphology, dtype) and batch: the CPU file's sizes, then the H100's (compacted,
    the default there; and uncompacted, as before issue 21's compaction); '-' where not measured."""
    cpu_sizes = [row["batch"] for row in r.get(TENSION_CPU, "jax", "cable/float32")]
    gpu_sizes = sorted({row["batch"] for rel in (TENSION_GPU, TENSION_GPU_PLAIN, TENSION_GPU_REPEATS)
                        for row in r.get(rel, "jax", "cable/float32")})
    mc, mg, mp = r.mark(TENSION_CPU), r.mark(TENSION_GPU), r.mark(TENSION_GPU_PLAIN)
    mr = r.mark(TENSION_GPU_REPEATS)
    e = lambda s: sci(s).replace("1.0e", "1e")  # noqa: E731
    head = [f"CPU {e(cpu_sizes[0])}{mc}"] + [e(s) for s in cpu_sizes[1:]]
    head += [f"H100 {e(gpu_sizes[0])}"] + [e(s) for s in gpu_sizes[1:]]
    lines = ["| | " + " | ".join(head) + " |", "|---" * (len(head) + 1) + "|"]
    cell = lambda rows, s: sci(rows[s]) if s in rows else "-"  # noqa: E731
    for morph in ("cable", "boom"):
        for dt in ("float32", "float64"):
            key = f"{morph}/{dt}"
            c, g = _tension_rows(r, TENSION_CPU, key), _tension_rows(r, TENSION_GPU, key)
            cells = [cell(c, s) for s in cpu_sizes] + [cell(g, s) for s in gpu_sizes]
            lines.append(f"| {morph}s {dt}{mg if dt == 'float32' else ''} | " + " | ".join(cells) + " |")
            b = _tension_rows(r, TENSION_CPU, key, "before")
            if b:  # the previous revision in the same CPU run
                cells = [cell(b, s) for s in cpu_sizes] + ["-" for _ in gpu_sizes]
                lines.append(f"| {morph}s {dt}, CPU previous revision | " + " | ".join(cells) + " |")
            if dt == "float32" and _tension_rows(r, TENSION_GPU, key, "before"):
                g = _tension_rows(r, TENSION_GPU, key, "before")  # same H100 run, TF32 products
                cells = ["-" for _ in cpu_sizes] + [cell(g, s) for s in gpu_sizes]
                lines.append(f"| {morph}s {dt}, H100 previous revision (TF32 products) | " + " | ".join(cells) + " |")
            if dt == "float32":
                g = _tension_rows(r, TENSION_GPU_REPEATS, key)  # another call: warm-up excluded
                cells = ["-" for _ in cpu_sizes] + [cell(g, s) for s in gpu_sizes]
                lines.append(f"| {morph}s {dt}, H100 fastest of 3 passes{mr} | " + " | ".join(cells) + " |")
                g = _tension_rows(r, TENSION_GPU_PLAIN, key)
                cells = ["-" for _ in cpu_sizes] + [cell(g, s) for s in gpu_sizes]
                lines.append(f"| {morph}s {dt}, H100 uncompacted{mp} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def tension_cpu_targets(r: Results) -> tuple:
    """The CPU rows against the 1e5/s target (batches of 1e4 and more), the gain over the previous
    revision (same run) and the plans' agreement."""
    rows = r.get(TENSION_CPU, "jax")
    label = {"cable/float32": "float32 cables", "cable/float64": "float64 cables",
             "boom/float32": "float32 booms", "boom/float64": "float64 booms"}
    e = lambda v: sci(v).replace("1.0e", "1e")  # noqa: E731
    parts = []
    for k, name in label.items():
        big = [x for x in rows[k] if x["batch"] >= 1e4]
        rate = [x["solves_per_s"] for x in big]
        met = [e(x["batch"]) for x in big if x["solves_per_s"] > 1e5]
        parts.append(f"{name} {span(rate, sci)} " + (f"(> 1e5/s at batch {' and '.join(met)})" if met
                                                    else f"({span([1e5 / v for v in rate])}x short)"))
    gain = [g for k in rows for g in _cpu_ratios(r, k)]
    agree = list(r.get(TENSION_CPU, "agreement").values())
    phase2 = {"0", "3", "6"}  # OPTIMAL, MAX_ITERATIONS, NEAR_OPTIMAL: the labels rounding may move between
    assert all(set(p.split("->")) <= phase2 for a in agree for p in a["pairs"]), "README says phase-2 labels only"
    return (", ".join(parts), span(gain),
            sum(a["status_differs"] for a in agree), sum(a["n"] for a in agree),
            small(max(a["max_abs_log_p_diff"] for a in agree)))


def tension_gpu_targets(r: Results) -> tuple:
    """The H100's float32 rows, fastest of 3 passes, against > 1e7/s: per morphology the rate at
    each batch, the target met or the shortfall; the MAX_ITERATIONS shares; the three passes of
    booms at 1e6 (s)."""
    parts = []
    for m in ("cable", "boom"):
        rows = r.get(TENSION_GPU_REPEATS, "jax", f"{m}/float32")
        at = lambda x: f"{x['batch']:,}".replace("1,000,000", "1e6")  # noqa: E731
        rates = " and ".join(f"{sci(x['solves_per_s'])} at {at(x)}" for x in rows)
        met = [at(x) for x in rows if x["solves_per_s"] > 1e7]
        short = [f"{1e7 / x['solves_per_s']:.2f}x short at {at(x)}" for x in rows if x["solves_per_s"] <= 1e7]
        parts.append(f"{m}s {rates} solves/s ("
                     + "; ".join(([f"> 1e7/s met at {' and '.join(met)}"] if met else []) + short) + ")")
    (boom,) = [x for x in r.get(TENSION_GPU_REPEATS, "jax", "boom/float32") if x["batch"] == 1000000]
    return ("; ".join(parts), tension_max_iterations(r, TENSION_GPU_REPEATS, "cable"),
            tension_max_iterations(r, TENSION_GPU_REPEATS, "boom"), _and([f"{t:.3f}" for t in boom["run_s_all"]]))


TENSION_PROFILE_CPU_BEFORE = "results/bench/tension-profile-cpu-before.json"  # 09c48c3's planner
TENSION_PROFILE_CPU = "results/bench/tension-profile-cpu.json"


def _ynn_launches(r: Results, rel: str, dtype: str) -> tuple[list[float], float]:
    """(us per launch of each YNNPACK kernel among a CPU boom profile's heaviest, us per launch on
    average over every kernel) of one dtype."""
    (run,) = [x for x in r.get(rel, "runs") if x["dtype"] == dtype and x["morphology"] == "boom"]
    return [t["us_per_launch"] for t in run["top"] if t["kernel"].startswith("ynn_")], run["us_per_launch"]


def tension_cpu_profile_before(r: Results) -> tuple:
    """The previous revision's YNNPACK calls: how many, us per launch in float64 and float32, and
    the average launch of each dtype."""
    y64, a64 = _ynn_launches(r, TENSION_PROFILE_CPU_BEFORE, "float64")
    y32, a32 = _ynn_launches(r, TENSION_PROFILE_CPU_BEFORE, "float32")
    one = lambda v: f"{v:.1f}"  # noqa: E731
    return str(len(y64)), span(y64, one), span(y32, one), f"{a64:.2f}", f"{a32:.2f}"


def tension_cpu_profile_now(r: Results) -> tuple:
    """YNNPACK calls among this revision's heaviest float64 boom kernels, and how many were listed."""
    now, _ = _ynn_launches(r, TENSION_PROFILE_CPU, "float64")
    (run,) = [x for x in r.get(TENSION_PROFILE_CPU, "runs") if x["dtype"] == "float64"]
    return str(len(now)), str(len(run["top"]))


IDENTICAL = "results/bench/identical.json"


def _identical_changes(r: Results, study: str) -> list[tuple[str, str, str]]:
    """(key, before, after) of every value check_identical found changed in a study's cell summaries."""
    out = []
    for f, changes in r.get(IDENTICAL, "studies", study, "changes").items():
        if "cells/" in f:  # each cell once (the run summary.json repeats them)
            out += [tuple([c.split(": ")[0]] + c.split(": ", 1)[1].split(" -> ")) for c in changes]
    return out


def identical_plan_counts(r: Results) -> tuple:
    """The largest change of a plan count in the smoke run, and the smallest and largest in Fig. 7's
    groups; asserts that nothing but those counts and a few rounding-level statistics changed."""
    changes = {study: _identical_changes(r, study) for study in ("smoke", "fig7")}
    assert all("/tension_" in k or k.endswith(("/p_success/mean", "/predicted_rate", "/margin/median"))
               for rows in changes.values() for k, _, _ in rows), "README says only these changed"
    deltas = {study: [abs(int(b) - int(a)) for k, b, a in rows if "/tension_" in k]
              for study, rows in changes.items()}
    return str(max(deltas["smoke"])), str(min(deltas["fig7"])), str(max(deltas["fig7"]))


def identical_p_success(r: Results) -> tuple:
    """The first changed p_success mean of Fig. 7's cells (before, after)."""
    return next((b, a) for k, b, a in _identical_changes(r, "fig7") if k.endswith("/p_success/mean"))


def _cpu_ratios(r: Results, key: str, min_batch: float = 0) -> list[float]:
    """This revision's solves/s over the previous revision's (same run), per batch >= min_batch."""
    now, before = (r.get(TENSION_CPU, part, key) for part in ("jax", "before"))
    return [x["solves_per_s"] / b["solves_per_s"] for x, b in zip(now, before) if x["batch"] >= min_batch]


def tension_cpu_float32_spread(r: Results) -> str:
    """float32 rows, every batch: this revision / the previous one (same run). Both trees trace the
    same float32 programs (asserted: their plans agree exactly), so this is the machine's spread."""
    agree = r.get(TENSION_CPU, "agreement")
    assert all(a["status_differs"] == 0 and a["max_abs_log_p_diff"] == 0 for k, a in agree.items()
               if "/float32/" in k), "README says the float32 programs are the same"
    return span(_cpu_ratios(r, "cable/float32") + _cpu_ratios(r, "boom/float32"))


def tension_cpu_boom64_gain(r: Results) -> str:
    """float64 booms, batches of 1e4 and more: this revision / the previous one (same run)."""
    return span(_cpu_ratios(r, "boom/float64", 1e4))


def tension_max_iterations(r: Results, rel: str, morph: str, part: str = "jax") -> str:
    """Share of float32 benchmark plans ending MAX_ITERATIONS in one file, as '1.8-2.0 %'."""
    return span([row["max_iterations_share"] for row in r.get(rel, part, f"{morph}/float32")],
                lambda x: f"{100 * x:.1f}", " %")


# --- the performance table ----------------------------------------------------------------------

WRENCH_CPU, WRENCH_GPU = "results/bench/wrench.json", "results/bench/wrench-h100.json"
SIM_CPU, SIM_GPU = "results/bench/sim.json", "results/bench/sim-h100.json"
WS_CPU, WS_GPU = "results/bench/workspace.json", "results/bench/workspace-h100.json"
MC_CPU, MC_GPU = "results/bench/mc.json", "results/bench/mc-h100.json"
#: one H200 call at df78c98: the float64 re-check in chunks of 16384 (the accelerator default since
#: then) and, in the same call, of 1024 (evaluation.refine_chunk=1024, the width before)
MC_H200, MC_H200_NARROW = "results/bench/mc-h200.json", "results/bench/mc-h200-refine1024.json"
MC_GPU_PREV = "results/bench/mc-h100-fbaf1ea.json"  # fbaf1ea beside d39cdc8, one call (before per-pass compaction)
FIRST_RUN = "results/bench/first-run.json"
AGREE, AGREE_ALONE, AGREE_GPU = ("results/bench/agreement-cpu.json", "results/bench/agreement-cpu-float32-alone.json",
                                 "results/bench/agreement-h100.json")
AGREE_GPU_ALONE = "results/bench/agreement-h100-float32-alone.json"
AGREE_GPU_ALONE_BEFORE = "results/bench/agreement-h100-float32-alone-before-precision.json"  # TF32 products
WRENCH_GPU_BEFORE = "results/bench/wrench-h100-before-precision.json"  # the same batches, TF32 products
DASH = "results/bench/dashboard.json"
COMPACTION_STAGES = "results/bench/tension-h100-compaction-stages.json"


def _agreement(r: Results, rel: str) -> str:
    d = r(rel)
    worst = max(d["max_abs_margin_of_disagreements"], d["max_abs_slack_of_disagreements"])
    if d.get("n_refined_float64"):
        text = f"{pct(d['identical_fraction'])} % identical with the float64 re-check ({d['n_refined_float64']} trials re-checked)"
    else:
        text = f"{pct(d['identical_fraction'])} % identical without the float64 re-check"
    if d["n_disagree"]:
        text += f" ({d['n_disagree']} differ, all within {small(worst)} N of a boundary)"
    return f"{text}, {d['n_trials']:,} trials (`{os.path.basename(rel)}`){r.mark(rel)}"


def _stage(t: dict, *names: str) -> str:
    return ", ".join(f"{n} {sig(t[n])} s" for n in names)


def _trial_seconds(t: dict) -> float:
    """Seconds spent on the trials: the chunk loops' wall time where recorded (host threads
    overlap the stage seconds) plus the float64 re-check, else the stages' sum."""
    stages = ("evaluating", "refine") if "evaluating" in t else ("sampling", "geometry", "tensions", "transfer", "refine")
    return sum(t.get(k, 0.0) for k in stages)


def _mc_run(x: dict) -> str:
    """A bench_mc run: wall time, with its compile and kernel seconds (each measured)."""
    t = x["timings_s"]
    kernels = _trial_seconds(t)
    return f"{sig(x['wall_s'])} s (compile {sig(t['compile'])} s, kernels {sig(kernels)} s)"


def compaction_stages(r: Results) -> tuple:
    """Per run (4 stages, 2 stages, off): compile-second ranges (cables, booms), then solves/s ranges."""
    out = []
    for run in ("stages_4", "stages_2", "off"):
        rows = r.get(COMPACTION_STAGES, "runs", run, "jax")
        comp = [f"{min(x['compile_s'] for x in rows[k]):.1f}-{max(x['compile_s'] for x in rows[k]):.1f}"
                for k in ("cable/float32", "boom/float32")]
        rate = [f"{sci(min(x['solves_per_s'] for x in rows[k]))}-{sci(max(x['solves_per_s'] for x in rows[k]))}"
                for k in ("cable/float32", "boom/float32")]
        out += comp + rate
    return tuple(out)


def _program_range(r: Results, rel: str, stage: str, dtype: str | None = None) -> str:
    """min-max compile seconds of a bench_mc cold run's programs of one stage (and dtype), "a-b"."""
    secs = [p["seconds"] for p in r.get(rel, "runs", "cold", "programs")
            if p["program"].startswith(stage + "[") and p["source"] == "compiled"
            and (dtype is None or f", {dtype}," in p["program"])]
    return f"{min(secs):.1f}-{max(secs):.1f}"


FIG6_LADDER = "results/paper/fig6-robust-ladder-099.json"  # the pose confidence of robust.py's variants


def robust_ladder(r: Results) -> tuple:
    """robust.json's cone-margin-ladder variant: hold / pick-and-place tasks whose robust stance came from
    the margin pool, the largest robust geometric failure %, pick-and-place success % (robust
    cables, booms; optimal cables, booms) and the range of the robust hold success %."""
    v = r.get(ROBUST, "variants", "cone-margin-ladder")
    pool = {f: sum(1 for x in v["robust_stances"] if x["family"] == f and x.get("pool") == 1)
            for f in ("single_pose", "pick_and_place")}
    rows = {(x["morphology"], x["family"]): x for x in v["comparison"]}
    geo = max(x["robust"]["geometric_failure"]["rate"] for x in v["comparison"])
    pnp = [_p1(rows[m, "pick_and_place"][k]["rate"]) for k in ("robust", "optimal") for m in ("cable", "boom")]
    hold = sorted(rows[m, "single_pose"]["robust"]["rate"] for m in ("cable", "boom"))
    return (pool["single_pose"], pool["pick_and_place"], _p1(geo), *pnp, _p1(hold[0]), _p1(hold[-1]))


def _fig6_mean(r: Results, variant: str, col: str) -> float:
    return r.get(FIG6, "summary", variant, "volumes", col, "mean_m3")


def _wrench_rows(r: Results, impl: str, dtype: str, rel: str = WRENCH_GPU) -> list[dict]:
    return sorted((x for x in r.get(rel, "rows") if x.get("impl", "facets") == impl and x["dtype"] == dtype),
                  key=lambda x: x["batch"])


def _against_float64(x: dict) -> str:
    """How a bench_wrench row's decisions compare with the float64 facets' on the same batch."""
    n = x["decisions_differ_from_float64_facets"]
    if n == 0:
        return "decisions of float64"
    return f"{n} of {sci(x['batch']).replace('1.0e', '1e')} decisions differ from float64, within {small(x['max_abs_float64_margin_where_differ'])} N"


def wrench_gpu_text(r: Results) -> str:
    """The H100's geometric checks at the largest batch: the one-pass check (float32, float64) and
    the facets path, each against the float64 facets' decisions on the same batch."""
    c32, c64, f32 = (_wrench_rows(r, *k)[-1] for k in (("check", "float32"), ("check", "float64"), ("facets", "float32")))
    exact = _wrench_rows(r, "exact", "float32")
    lead = (f"exact path (float32 check, float64 re-check within {exact[-1]['band_N']:g} N) "
            f"{sci(exact[-1]['checks_per_s'])}/s ({_against_float64(exact[-1])}); " if exact else "")
    return (lead + f"one-pass check {sci(c32['checks_per_s'])}/s float32 ({_against_float64(c32)}), "
            f"{sci(c64['checks_per_s'])}/s float64 ({_against_float64(c64)}); facets {sci(f32['checks_per_s'])}/s float32 "
            f"(batch {sci(c32['batch']).replace('1.0e', '1e')})")


def _proven(s: dict, limit: float) -> str:
    """'5/5 proven (median 16 s)', or with the largest gap at the limit when some were not proven."""
    done = s["statuses"].get("optimal", 0)
    text = f"{done}/{s['n']} proven (median {sig(s['median_s'])} s)"
    return text if done == s["n"] else text + f", gap <= {sig(s['max_gap'])} at {limit:g} s"


def performance_table(r: Results) -> str:
    a, b = (lambda k: r.get(STANCE_ALONE, "summary", k)), (lambda k: r.get(STANCE_BOTH, "summary", k))
    ms, mb = r.mark(STANCE_ALONE), r.mark(STANCE_BOTH)
    paper_limit = r.get(STANCE_BOTH, "args", "paper_time_limit")
    fast_limit = r.get(STANCE_BOTH, "args", "fast_time_limit")
    h30, p30, h50, p50 = a("hold/30/fast"), b("hold/30/paper"), a("hold/50/fast"), a("pick_and_place/50/fast")
    rows = [
        ("stance, 8 booms, 20 sites, proven optimal", "9.6 s MOSEK; 33 s HiGHS transcription", "-",
         f"{sig(a('hold/20/fast')['median_s'])} s median (fast){ms}, {sig(b('hold/20/paper')['median_s'])} s "
         f"(paper formulation){mb}", "-"),
        ("stance, 30 sites, proven optimal", "31 s MOSEK; 246 s HiGHS", "< 3 s",
         f"{sig(h30['median_s'])} s median, {h30['statuses'].get('optimal', 0)}/{h30['n']} proven (alone{ms}; "
         f"{sig(b('hold/30/fast')['median_s'])} s beside another job); paper formulation "
         f"{p30['statuses'].get('optimal', 0)}/{p30['n']} proven in {paper_limit:g} s{mb}", "-"),
        ("stance, 50 sites", "-", "< 30 s",
         f"hold {_proven(h50, fast_limit)}; pick-and-place {_proven(p50, fast_limit)}{ms}", "-"),
        ("stance, 4-pose pick-and-place, 20 sites", "123 s HiGHS (original check)", "< 10 s",
         f"{sig(a('pick_and_place/20/fast')['median_s'])} s median{ms}", "-"),
    ]
    cpu = [row["solves_per_s"] for rows_ in r.get(TENSION_CPU, "jax").values() for row in rows_]
    gpu32 = {m: _tension_rows(r, TENSION_GPU_REPEATS, f"{m}/float32")[1000000] for m in ("cable", "boom")}
    rows.append(("tension plan, solves/s", "1.4 ms ECOS (714/s)", "> 1e5 CPU, > 1e7 GPU",
                 f"{span(cpu, sci)}{r.mark(TENSION_CPU)}",
                 f"{sci(gpu32['boom'])} booms, {sci(gpu32['cable'])} cables (float32, batch 1e6, fastest of 3 "
                 f"passes){r.mark(TENSION_GPU_REPEATS)}"))
    wc = max(r.get(WRENCH_CPU, "rows"), key=lambda x: x["checks_per_s"])
    rows.append(("geometric check (cable zonotope per trial)", "one LP per trial", "> 5e7/s GPU at batch 1e6, exact",
                 f"{sci(wc['checks_per_s'])}/s ({wc['dtype']}, loaded){r.mark(WRENCH_CPU)}",
                 wrench_gpu_text(r) + r.mark(WRENCH_GPU)))
    sc = [x["body_steps_per_s"] for x in r.get(SIM_CPU, "rows") if x["kind"] == "planner"]
    sg = max((x for x in r.get(SIM_GPU, "rows") if x["kind"] == "planner"), key=lambda x: x["body_steps_per_s"])
    rows.append(("MJX rollout with tension control, body-steps/s", "none", "> 1e7 body-steps/s",
                 f"{span(sc, sci)}{r.mark(SIM_CPU)}",
                 f"{sci(sg['body_steps_per_s'])} (batch {sci(sg['batch']).replace('1.0e', '1e')}){r.mark(SIM_GPU)}"))

    def ws(rel, morph, scale, unit):
        return span([x["run_s_median"] * scale for x in r.get(rel, "rows") if x["morphology"] == morph], sig, unit)

    rows.append(("workspace, 21^3 grid (median; float32 and float64, both filter sets)", "95-140 s ECOS",
                 "< 1 s cables, < 10 s booms",
                 f"{ws(WS_CPU, 'cable', 1, ' s')} / {ws(WS_CPU, 'boom', 1, ' s')}{r.mark(WS_CPU)}",
                 f"{ws(WS_GPU, 'cable', 1e3, ' ms')} / {ws(WS_GPU, 'boom', 1e3, ' ms')}{r.mark(WS_GPU)}"))
    mc = r.get(MC_CPU, "runs")
    fr = r.get(FIRST_RUN, "cold")
    rows.append(("Fig. 7 Monte-Carlo, 80,000 trials", "not reported", "< 60 s end to end; < 30 s cold, plans cached",
                 f"plans cached, empty compilation cache: {_mc_run(mc['cold'])}; second process: "
                 f"{_mc_run(mc['warm'])}"
                 + (f"; the earlier revision, cold: {_mc_run(mc['before_cold'])}" if "before_cold" in mc else "")
                 + (f"; the previous revision in the same run, cold: {_mc_run(mc['before']['cold'])}, warm: "
                    f"{_mc_run(mc['before']['warm'])}" if "before" in mc else "")
                 + (f"; planning included: {sig(mc['uncached']['wall_s'])} s" if "uncached" in mc else "")
                 + f" (`mc.json`){r.mark(MC_CPU)}; a first `rbmc run`, empty JAX and numba caches: {fr['wall_s']:.0f} s "
                 f"(`first-run.json`){r.mark(FIRST_RUN)}", "-"))
    g = r.get(MC_GPU, "runs")
    if "cold" in g:
        n = g["cold"]["n_trials"]
        gpu = (f"cold {_mc_run(g['cold'])}; warm {_mc_run(g['warm'])}; kernels "
               f"{sci(g['cold']['trials_per_s_kernels'])} trials/s, "
               f"{sci(n / _trial_seconds(g['cold']['timings_s']))} with the float64 re-check"
               + (f"; earlier revision, cold: {_mc_run(g['before_cold'])}" if "before_cold" in g else "")
               + (f"; the previous revision in the same run (facets, uncompacted tensions): cold "
                  f"{_mc_run(g['before']['cold'])}, warm {_mc_run(g['before']['warm'])}, kernels "
                  f"{sci(g['before']['cold']['trials_per_s_kernels'])} trials/s" if "before" in g else "")
               + r.mark(MC_GPU))
    else:
        n = g["cached"]["n_trials"]
        gpu = (f"{sig(g['cached']['wall_s'], 3)} s (compile {sig(g['cached']['timings_s']['compile'])} s; kernels "
               f"{sci(g['cached']['trials_per_s_kernels'])} trials/s){r.mark(MC_GPU)}")
    rows.append((f"Monte-Carlo, {sci(n).replace('1.0e', '1e')} trials (Fig. 7 config), plans cached", "-",
                 "< 10 s cold, < 3 s warm", "-", gpu))
    rows.append(("float32 vs float64 outcomes, same trials", "-", ">= 99.99 % identical, rest in band",
                 f"{_agreement(r, AGREE)}; {_agreement(r, AGREE_ALONE)}", _agreement(r, AGREE_GPU)))
    rows.append((f"dashboard, {sci(r.get(DASH, 'n_trials')).replace('1.0e', '1e')} trials (synthetic run)", "-",
                 "< 30 s, < 50 MB",
                 f"{sig(r.get(DASH, 'best_build_s'), 1)} s, {sig(r.get(DASH, 'rrd_mb'))} MB (a synthetic run from "
                 f"`rbmc.dash.synthetic`, not an evaluated one){r.mark(DASH)}", "-"))
    lines = ["| stage | paper / original | target | CPU, 2 cores (shared) | one H100 |", "|---|---|---|---|---|"]
    lines += ["| " + " | ".join(row) + " |" for row in rows]
    if any(STALE in row for row in lines):
        lines += ["", f"{STALE} from a JSON made by an older rbmc, to be regenerated (`tests/test_results_fresh.py` "
                      "lists them)."]
    return "\n".join(lines) + "\n"


# --- Fig. 6 -----------------------------------------------------------------------------------

FIG6_ROBUST = ("results/paper/fig6-robust.json", "results/paper/fig6-robust-margin20.json",
               "results/paper/fig6-robust-margin34.json", "results/paper/fig6-robust-ladder.json",
               "results/paper/fig6-robust-ladder-099.json")


def _robust_pools(overrides: list[str]) -> str:
    """How a fig6 --robust run's overrides widen the robust planner's candidates, in words."""
    sets = dict(o.split("=", 1) for o in overrides or [])
    text = ""
    if "planning.robust_cone_margins" in sets:
        margins = [float(x) for x in sets["planning.robust_cone_margins"].strip("[]").split(",") if x.strip()]
        text += "; robust also from the " + ", ".join(f"{math.degrees(m):.0f} deg" for m in margins) + " pool"
    if sets.get("planning.robust_prefer", "").strip("'\"") == "cone_slack":
        text += ", preferring cone slack among the near-best"
    return text


def fig6_robust_table(r: Results) -> str:
    """fig6.py --robust: the cone-checked Fig. 6 workspace (mean m^3 over the caves) of the naive,
    optimal, optimal + margin and robust + margin stances, per morphology, one row per margin
    setting (the pose-confidence margin, and each fixed planning.cone_margin beside it), with the
    caves where robust + margin >= naive."""
    lines = ["| cone margin of the margin stances | morphology | naive | optimal | optimal + margin | robust + margin | "
             "caves with robust + margin >= naive |", "|---|---|---|---|---|---|---|"]
    for rel in FIG6_ROBUST:
        if not os.path.exists(os.path.join(r.root, rel)):
            continue
        d = r(rel)
        fixed = d.get("cone_margin_rad") or 0.0
        pose = math.degrees(d["largest_pair_cone_margin_rad"])
        what = (f"pose confidence {d['pose_confidence']:g} (per pair, up to {pose:.1f} deg)"
                + (f" and {math.degrees(fixed):.0f} deg fixed" if fixed else "") + _robust_pools(d.get("margin_overrides")))
        for morph, x in d["summary"].items():
            lines.append(f"| {what}{r.mark(rel)} (`{os.path.basename(rel)}`) | {morph} | {x['naive_m3']:.0f} | "
                         f"{x['optimal_m3']:.0f} | {x['optimal_margin_m3']:.0f} | {x['robust_margin_m3']:.0f} | "
                         f"{x['robust_at_least_naive']} of {x['caves']} |")
    return "\n".join(lines) + "\n"



FIG6 = "results/paper/fig6.json"
FIG6_ROWS = {"paper": "paper (wrench only, body centre in cave)", "cones": "+ cones at displaced pose, body in cave",
             "full": "+ 20 m reach"}
FIG6_COLS = ("naive_cable", "naive_boom", "optimal_cable", "optimal_boom")


def fig6_table(r: Results) -> str:
    recs = r.get(FIG6, "records")
    m = r.mark(FIG6)
    lines = [f"| filters (mean of {len({x['cave_seed'] for x in recs})} caves, m^3 +- mean boundary-cell error){m} "
             "| naive cable | naive boom | opt cable | opt boom |", "|---|---|---|---|---|"]
    for variant, label in FIG6_ROWS.items():
        cells = []
        for col in FIG6_COLS:
            planner, morph = col.split("_")
            sel = [x for x in recs if x["variant"] == variant and x["planner"] == planner and x["morphology"] == morph]
            vol = r.get(FIG6, "summary", variant, "volumes", col, "mean_m3")
            err = statistics.fmean(x["volume_error_m3"] for x in sel)
            cells.append(f"{vol:.0f} +- {err:.0f}")
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


# --- Fig. 7 -----------------------------------------------------------------------------------

FIG7 = "results/paper/fig7.json"
FIG7_FAMILY = {"single_pose": "hold", "pick_and_place": "pick-and-place"}
FIG7_CLAIMS = {
    "a_naive_failures_mostly_geometric": "(a) naive failures mostly geometric",
    "b_naive_booms_adequate_simple_degrading_complex": "(b) naive booms adequate on simple tasks, degrading on complex ones",
    "c_optimal_high_simple_and_complex": "(c) optimal high across simple and complex tasks",
    "d_stochastic_always_present_mitigated_by_good_stances": "(d) stochastic failure always present, mitigated by good stances",
}


def _p1(x: float) -> str:
    return f"{100 * x:.1f}"


def _rate_ci(e: dict) -> str:
    lo, hi = e["ci95"]
    return f"{_p1(e['rate'])} [{_p1(lo)}, {_p1(hi)}]"


def fig7_table(r: Results) -> str:
    """Success / geometric / stochastic % per (planner, morphology, task): the headline variant with
    its 95 % Wilson intervals, the other variants' rates beside it."""
    variants = r.get(FIG7, "variants")
    head = r.get(FIG7, "headline_variant")
    others = [v for v in variants if v != head]
    m = r.mark(FIG7)
    lines = [f"| planner / morphology / task | {head}: success / geometric / stochastic %, [95 % CI]{m} | "
             + " | ".join(f"{v}{m}" for v in others) + " |", "|---" * (2 + len(others)) + "|"]
    for g in variants[head]["groups"]:
        key = (g["planner"], g["morphology"], g["family"])
        row = [f"{g['planner']} {g['morphology']} {FIG7_FAMILY[g['family']]}",
               " / ".join(_rate_ci(g[k]) for k in ("success", "geometric_failure", "stochastic_failure"))]
        for v in others:
            (o,) = [x for x in variants[v]["groups"] if (x["planner"], x["morphology"], x["family"]) == key]
            row.append(" / ".join(_p1(o[k]["rate"]) for k in ("success", "geometric_failure", "stochastic_failure")))
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines) + "\n"


# --- robust vs optimal (issue 19) -------------------------------------------------------------

ROBUST = "results/paper/robust.json"
#: A top-K list that took less than this was read from the stance cache (a K = 64 search of a
#: 20-site cave takes more than 10 s on these 2 cores).
CACHED_CANDIDATES_S = 1.0


def robust_table(r: Results) -> str:
    """Held-out success and geometric failure %, optimal vs robust, per (variant, morphology,
    task), with 95 % Wilson intervals; whether robust's interval lies above optimal's."""
    m = r.mark(ROBUST)
    lines = [f"| variant | morphology / task | optimal success % [95 % CI]{m} | robust success % [95 % CI] | "
             "geometric failure %, optimal / robust | robust above optimal |", "|---|---|---|---|---|---|"]
    for name, v in r.get(ROBUST, "variants").items():
        for row in v["comparison"]:
            o, b = row["optimal"], row["robust"]
            lines.append(f"| {name} | {row['morphology']} {FIG7_FAMILY[row['family']]} | {_rate_ci(o)} | {_rate_ci(b)} | "
                         f"{_p1(o['geometric_failure']['rate'])} / {_p1(b['geometric_failure']['rate'])} | "
                         f"{'yes' if row['robust_above'] else 'no'} |")
    return "\n".join(lines) + "\n"


ROBUST_BENCH = ("results/bench/robust-cpu.json", "results/bench/robust-h100.json")


def robust_cost_table(r: Results) -> str:
    """Seconds per robust stance (20 sites, K = top_k) per variant: top-K search, selection, total,
    median and max, and the selection trials, with the machine each part ran on."""
    m = r.mark(ROBUST)
    lines = [f"| variant | stances (top-K lists from the cache) | top-K search s, median / max{m} | "
             "selection s, median / max | total s, median / max | selection trials, median / max | machine |",
             "|---|---|---|---|---|---|---|"]
    top = r(ROBUST)
    for name, v in r.get(ROBUST, "variants").items():
        c = v["cost"]
        mach = v.get("machine") or top.get("machine") or {}
        where = f"{mach.get('device', '?')}, {mach.get('cpus', '?')} cores, load {mach.get('load_average', ['?'])[0]}"
        cell = lambda k, f=sig: f"{f(c[k]['median'])} / {f(c[k]['max'])}" if c[k]["median"] is not None else "-"  # noqa: E731
        cached = sum(1 for x in v["robust_stances"] if x["candidates_time_s"] is not None
                     and x["candidates_time_s"] < CACHED_CANDIDATES_S)
        lines.append(f"| {name} | {c['stances']} ({cached}) | {cell('candidates_s')} | {cell('selection_s')} | {cell('total_s')} | "
                     f"{cell('trials', lambda x: str(int(x)))} | {where} |")
    for rel in ROBUST_BENCH:
        if not os.path.exists(os.path.join(r.root, rel)):
            continue
        rows = r.get(rel, "rows")
        d, mach = r.get(rel, "device"), r.get(rel, "machine")
        med_max = lambda k: f"{sig(statistics.median(x[k] for x in rows))} / {sig(max(x[k] for x in rows))}"  # noqa: E731
        trials = [int(x["trials"]) for x in rows]
        where = (f"{d['kind']}, {mach['cpus']} cores, load {mach['load_avg_1_5_15_before'][0]:.1f}; one process: "
                 f"the first selection {sig(r.get(rel, 'first_selection_s'))} s (compiles), later "
                 f"{sig(r.get(rel, 'selection_s_after_first', 'median'))} s median")
        lines.append(f"| paper, `{os.path.basename(rel)}`{r.mark(rel)} | {len(rows)} (0) | {med_max('candidates_s')} | "
                     f"{med_max('selection_s')} | {med_max('total_s')} | {int(statistics.median(trials))} / {max(trials)} | "
                     f"{where} |")
    return "\n".join(lines) + "\n"


def _group_name(key: str) -> str:
    """'cable/pick_and_place' -> 'cable pick-and-place'."""
    morph, family = key.split("/")
    return f"{morph} {FIG7_FAMILY[family]}"


def _claim_evidence(name: str, c: dict) -> str:
    """The numbers behind one claim's verdict, in a few words."""
    if name.startswith("a_"):
        return f"geometric share of naive failures {_rate_ci(c['geometric_share_of_failures_pooled'])} %"
    if name.startswith("b_"):
        return (f"naive boom success: hold {_rate_ci(c['naive_boom_single_pose_success'])} %, pick-and-place "
                f"{_rate_ci(c['naive_boom_pick_and_place_success'])} %")
    if name.startswith("c_"):
        worst = min(c["success"].items(), key=lambda kv: kv[1]["optimal_success"]["ci95"][0])
        failing = [k for k, ok in c["parts"].items() if not ok]
        text = f"lowest optimal success {_group_name(worst[0])} {_rate_ci(worst[1]['optimal_success'])} %"
        for k in failing:
            e = c["success"][k]
            text += f"; {_group_name(k)}: optimal {_p1(e['optimal_success']['rate'])} vs naive {_p1(e['naive_success']['rate'])} %"
        return text
    if name.startswith("d_"):
        pairs = [f"{_group_name(k)} {_p1(v['optimal']['rate'])} vs {_p1(v['naive']['rate'])}"
                 for k, v in c["stochastic_given_geometric_ok"].items() if v["naive"]["rate"] is not None]
        return "stochastic % among feasible trials, optimal vs naive: " + ", ".join(pairs)
    return ""


def fig7_claims_table(r: Results) -> str:
    """Each of the paper's Fig. 7 statements, per variant: holds or fails, and the numbers why."""
    variants = r.get(FIG7, "variants")
    m = r.mark(FIG7)
    lines = ["| statement | " + " | ".join(f"{v}{m}" for v in variants) + " |", "|---" * (1 + len(variants)) + "|"]
    for name, label in FIG7_CLAIMS.items():
        cells = []
        for v in variants:
            c = r.get(FIG7, "variants", v, "claims", name)
            cells.append(f"**{'holds' if c['holds'] else 'fails'}**: {_claim_evidence(name, c)}")
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


FIG7_SENS = "results/paper/fig7-sensitivity.json"
SENS_COLUMNS = (("naive", "cable", "single_pose", "geometric_failure", "naive cable hold geometric"),
                ("naive", "boom", "pick_and_place", "success", "naive boom pick-and-place success"),
                ("optimal", "cable", "single_pose", "success", "optimal cable hold success"),
                ("optimal", "cable", "pick_and_place", "success", "optimal cable pick-and-place success"),
                ("optimal", "boom", "pick_and_place", "stochastic_failure", "optimal boom pick-and-place stochastic"))


def fig7_sensitivity_table(r: Results) -> str:
    """One row per setting of the sensitivity study: the overrides, which claims hold, key rates."""
    settings = r.get(FIG7_SENS, "settings")
    m = r.mark(FIG7_SENS)
    lines = [f"| setting{m} | overrides | claims holding | " + " | ".join(f"{c[-1]} %" for c in SENS_COLUMNS) + " |",
             "|---" * (3 + len(SENS_COLUMNS)) + "|"]
    for name, st in settings.items():
        holds = "".join(k[0] for k, v in st["claims"].items() if v["holds"]) or "none"
        by = {(g["planner"], g["morphology"], g["family"]): g for g in st["groups"]}
        vals = [_rate_ci(by[(p, mo, f)][k]) for p, mo, f, k, _ in SENS_COLUMNS]
        over = ", ".join(f"`{o}`" for o in st["overrides"]) or "-"
        lines.append(f"| {name} | {over} | {holds} | " + " | ".join(vals) + " |")
    return "\n".join(lines) + "\n"


SWEEP = "results/bench/sweep.json"


def sweep_table(r: Results) -> str:
    """bench_sweep.py: one seed sweep batched, cell by cell, in a second process, on loopback Ray
    clusters and by an earlier revision, measured in one run; then the issue-18 targets."""
    d = r(SWEEP)
    m = r.mark(SWEEP)
    runs = d["runs"]
    names = {"local": "local, batched (default)", "second": "local, second process (compilation cache warm)",
             "cellwise": "local, cell by cell (`evaluation.batch_cells = false`)", "ray1": "Ray, 1 worker CPU",
             "ray2": "Ray, 2 worker CPUs", "before": f"local, earlier revision ({d.get('before_tree') or '-'})"}
    lines = [f"| run ({d['cells']} cells){m} | sweep wall | planning (sum over cells) | compile | kernels | "
             "persistent-cache misses | summaries identical to batched |", "|---|---|---|---|---|---|---|"]
    for key in ("local", "second", "cellwise", "ray1", "ray2", "before"):
        x = runs.get(key)
        if x is None:
            continue
        miss = x.get("persistent_cache_in_sweep", {}).get("misses", "-")
        kern = f"{x['kernels_s']:.1f} s" if "kernels_s" in x else "-"
        same = "-" if key in ("local", "before") else (
            "yes" if x["summary_identical_to_local"] and x["cell_summaries_identical_to_local"] else "NO")
        lines.append(f"| {names[key]} | {x['wall_s']:.1f} s | {x['planning_s']:.1f} s | {x['compile_s']:.1f} s | "
                     f"{kern} | {miss} | {same} |")
    t = d["targets"]
    lines += ["", "| target (issue 18) | measured |", "|---|---|"]
    fmt = {"further_cells_compile_share_max (< 0.05)": lambda v: f"{100 * v:.1f} % (largest of cells 2-{d['cells']})",
           "second_process_cache_misses (0)": lambda v: str(v),
           "local_wall_over_planning_plus_kernels (<= 2)": lambda v: f"{v:.2f}",
           "ray2_speedup_over_ray1 (>= 1.6)": lambda v: f"{v:.2f}x",
           "local_speedup_over_before": lambda v: f"{v:.1f}x"}
    for k, v in t.items():
        lines.append(f"| {k.replace('_', ' ')} | {fmt.get(k, str)(v)} |")
    load = d["machine"]["load"]
    lines += ["", f"Load average (1 min) before / after: {load['before'][0]:.1f} / {load['after'][0]:.1f} "
                  f"({d['machine']['cpu_count']} cores)."]
    return "\n".join(lines) + "\n"


GRID_GPU = "results/bench/grid-h100.json"


def grid_table(r: Results) -> str:
    """bench_grid.py on one GPU: the 100-cell sweep cold, warm and by an earlier revision."""
    if not os.path.exists(os.path.join(r.root, GRID_GPU)):
        return (f"Not measured yet (`{GRID_GPU}` does not exist): no GPU machine could be started in the session "
                "that built the batched evaluator. Run `STEPS=grid bash experiments/gpu_host/run_all.sh OUT` on a GPU "
                "host and copy `OUT/grid-gpu.json` there.\n")
    d = r(GRID_GPU)
    m = r.mark(GRID_GPU)
    lines = [f"| run{m} | cells | wall | per cell | compile | kernels | batches |", "|---|---|---|---|---|---|---|"]
    for key, name in (("cold", "cold compilation cache"), ("warm", "second process, cache warm"),
                      ("before_cold", f"earlier revision ({d.get('before_tree') or '-'}), cold")):
        x = d["runs"].get(key)
        if x is None:
            continue
        lines.append(f"| {name} | {x['cells']} | {x['wall_s']:.1f} s | {x['per_cell_wall_s']:.2f} s | "
                     f"{x['compile_s']:.1f} s | {x['kernels_s']:.2f} s | {x['batches']} |")
    lines += ["", f"Device: {d['device']}; each run in its own process, stances read from a prepared cache."]
    return "\n".join(lines) + "\n"


def _skipped(e: dict) -> str:
    return f" ({e['skipped']} skipped)" if e["skipped"] else ""


def reliability_table(r: Results) -> str:
    """tests/reliability by category: test cases tried and clean, in every recorded run of the suite."""
    runs = r.get(SUITE, "runs")
    m = r.mark(SUITE)
    cats = runs[-1]["reliability"]
    lines = [f"| category (tests/reliability){m} | file | test cases | clean in each of the {len(runs)} runs |",
             "|---|---|---|---|"]
    for module, e in cats.items():
        clean = [x["reliability"].get(module, {}).get("clean", 0) for x in runs]
        lines.append(f"| {e['category']} | `{module}.py` | {e['tried']} | "
                     f"{'all' if all(c == e['tried'] - e['skipped'] for c in clean) else ', '.join(map(str, clean))}"
                     f"{_skipped(e)} |")
    total = sum(e["tried"] for e in cats.values())
    lines.append(f"| **total** | | **{total}** | |")
    return "\n".join(lines) + "\n"


PHYSICS = "results/paper/physics.json"
SIM_GPU = "results/bench/sim-h100.json"
SIM_CPU = "results/bench/sim.json"
SIM_SUMMED, SIM_PREV = "results/bench/sim-cfd6c60.json", "results/bench/sim-c030a72.json"


def physics_table(r: Results) -> str:
    """physics_study.py pooled over caves: static success, and dynamic outcomes of the statically
    successful trials, per planner and disturbance level; then MJX throughput with the planner."""
    m = r.mark(PHYSICS)
    lines = [f"| planner / level{m} | trials | static success % | lost % of static successes | not held % of static successes |",
             "|---|---|---|---|---|"]
    for g in r.get(PHYSICS, "pooled"):
        lines.append(f"| {g['planner']} / {g['level']} | {g['trials']} | {_p1(g['static_success_rate'])} | "
                     f"{_p1(g['lost_rate_given_static_success'])} | {_p1(g['not_held_rate_given_static_success'])} |")
    lines.append("")
    parts = []
    for rel, where in ((SIM_GPU, "one H100"), (SIM_CPU, "2 shared CPU cores")):
        rows = [x for x in r.get(rel, "rows") if x["kind"] == "planner"]
        best = max(rows, key=lambda x: x["body_steps_per_s"])
        parts.append(f"{sci(best['body_steps_per_s'])} body-steps/s on {where} at batch {best['batch']}{r.mark(rel)}")
    lines.append("MJX throughput with the tension planner in the loop (`experiments/bench_sim.py`, float32): "
                 + "; ".join(parts) + ".")
    return "\n".join(lines) + "\n"


# --- quick start --------------------------------------------------------------------------------

SUITE = "results/bench/suite.json"


COMPILE = "results/bench/compile.json"


def geometry_table(r: Results) -> str:
    """bench_geometry.py: zonotope facets by Laplace minors (the one construction rbmc uses) vs
    per-subset SVD null spaces, per device, dtype and batch."""
    lines = ["| device | dtype | batch | Laplace checks/s | SVD checks/s | Laplace numpy (stance search) | "
             "max rel. error float32 vs float64: Laplace / SVD |", "|---|---|---|---|---|---|---|"]
    found = False
    for rel in GEOMETRY:
        if not os.path.exists(os.path.join(r.root, rel)):
            continue
        found = True
        d, m = r(rel), r.mark(rel)
        rows = {(x["method"], x["dtype"], x["batch"]): x for x in d["rows"]}
        dev = d["device"] if d["device"] != "cpu" else f"2-core CPU, load {d['machine']['load_avg'][0]:.0f}"
        for (method, dtype, batch), x in sorted(rows.items(), key=lambda kv: (kv[0][1], kv[0][2])):
            if method != "laplace":
                continue
            svd = rows.get(("svd", dtype, batch), {})
            npy = rows.get(("laplace-numpy", dtype, batch))
            err = (f"{x['max_rel_err_vs_float64']:.1e} / {svd.get('max_rel_err_vs_float64', float('nan')):.1e}"
                   if dtype == "float32" else "")
            lines.append(f"| {dev}{m} | {dtype} | {batch:,} | {x['checks_per_s']:.3g} | "
                         f"{svd.get('checks_per_s', float('nan')):.3g} | "
                         f"{npy['checks_per_s']:.3g} |" if npy else
                         f"| {dev}{m} | {dtype} | {batch:,} | {x['checks_per_s']:.3g} | "
                         f"{svd.get('checks_per_s', float('nan')):.3g} | |")
            lines[-1] += f" {err} |"
    if not found:
        return "Not measured yet.\n"
    return "\n".join(lines) + "\n"


def compile_table(r: Results) -> str:
    """bench_compile.py: trace + lower and XLA compile seconds and size of every stage program."""
    d = r.get(COMPILE, "runs", "current")
    m = r.mark(COMPILE)
    lines = [f"| program{m} | dtype | trace + lower | compile | StableHLO ops |", "|---|---|---|---|---|"]
    for x in d["programs"]:
        name = x["program"].split("[")[0]
        lines.append(f"| {name}, {x['family']} ({x['trials']} trials x {x['steps']} steps) | {x['dtype']} | "
                     f"{x['lower_s']:.2f} s | {x['compile_s']:.1f} s | {x['stablehlo_ops']:,} |")
    tot = d["totals_s"]
    share = {dt: sum(v for k, v in tot.items() if k.startswith("tensions/") and k.endswith(dt))
             / sum(v for k, v in tot.items() if k.endswith(dt)) for dt in ("float64", "float32")
             if any(k.endswith(dt) for k in tot)}
    lines += ["", "Tension programs' share of all programs' build time: "
              + ", ".join(f"{100 * v:.0f} % ({dt})" for dt, v in share.items())
              + f"; load average {d['load_average_before'][0]:.1f} before, {d['load_average_after'][0]:.1f} after."]
    return "\n".join(lines) + "\n"


def _load(values) -> str:
    return f"load {min(values):.0f}-{max(values):.0f}" if round(min(values)) != round(max(values)) else f"load {min(values):.0f}"


def _ignored(command: str) -> str:
    files = re.findall(r"--ignore=(\S+)", command)
    return f"; these runs left out {', '.join(f'`{f}`' for f in files)} (checked on the final tree)" if files else ""


def quickstart_table(r: Results) -> str:
    fr, st = r(FIRST_RUN), r(SUITE)
    mf, ms = r.mark(FIRST_RUN), r.mark(SUITE)
    cold = fr["cold"]
    t = cold["cell_timings_s"]
    walls = [x["wall_s"] for x in st["runs"]]
    loads = [v for x in st["runs"] for v in (x["load_average_start"][0], x["load_average_end"][0])]
    passed = sum(x["returncode"] == 0 for x in st["runs"])
    lines = ["| command | wall time | notes |", "|---|---|---|",
             f"| `rbmc run`, first time{mf} | {cold['wall_s'] / 60:.1f} min | empty JAX and numba caches: stances "
             + (f"ready after {t['stances_ready']:.0f} s ({t['planning']:.0f} s of solves, in parallel)"
                if "stances_ready" in t else f"planned in {t['planning']:.0f} s")
             + f", compiling {t['compile']:.0f} s, trials "
             f"{_trial_seconds(t):.0f} s; "
             f"table {'equals' if fr['table_equals_headline_fig7'] else 'DIFFERS from'} the headline Fig. 7 |",
             f"| `rbmc run` again{mf} | {fr['again']['wall_s']:.0f} s | every cell kept |",
             f"| `rbmc --help`{mf} | {fr['help_wall_s']:.1f} s | |",
             f"| `python -m pytest`{ms} | {span([w / 60 for w in walls], lambda x: f'{x:.0f}')} min | {passed} of {len(walls)} runs "
             f"passed in a row, {_load(loads)}{'; ' + st['label'] if st.get('label') else ''}"
             f"{_ignored(st['command'])} |"]
    return "\n".join(lines) + "\n"


TABLES: dict[str, Callable[[Results], str]] = {
    "performance": performance_table,
    "tension-throughput": tension_table,
    "stance": stance_table,
    "fig6": fig6_table,
    "fig6-robust": fig6_robust_table,
    "fig7": fig7_table,
    "fig7-claims": fig7_claims_table,
    "quickstart-timings": quickstart_table,
    "fig7-sensitivity": fig7_sensitivity_table,
    "sweep": sweep_table,
    "grid": grid_table,
    "compile": compile_table,
    "geometry": geometry_table,
    "reliability": reliability_table,
    "physics": physics_table,
    "robust": robust_table,
    "robust-cost": robust_cost_table,
}


# --- numbers quoted in prose ----------------------------------------------------------------------

@dataclass(frozen=True)
class Quote:
    """A README phrase with {} where the number goes; value(results) gives the formatted number(s)."""

    text: str
    source: str
    value: Callable[[Results], str | tuple]

    def expected(self, r: Results) -> str:
        v = self.value(r)
        return self.text.format(*(v if isinstance(v, tuple) else (v,)))


def _strict_xfails(r: Results) -> str:
    count = 0
    for folder, _, names in os.walk(os.path.join(r.root, "tests")):
        for name in names:
            if name.endswith(".py"):
                with open(os.path.join(folder, name)) as f:
                    count += len(re.findall(r"@pytest\.mark\.xfail\(strict=True", f.read()))
    return str(count)


TIME_LIMIT = "results/bench/time_limit.json"


def _time_limit_row(r: Results, sites: int, limit: float) -> dict:
    (row,) = [x for x in r.get(TIME_LIMIT, "rows") if x["sites"] == sites and x["time_limit_s"] == limit]
    return row


def _and(items: list[str]) -> str:
    """'a, b, c and d'."""
    return items[0] if len(items) == 1 else ", ".join(items[:-1]) + " and " + items[-1]


SCHEDULE_MODEL = "results/bench/tension-schedule-model.json"


def _schedule(r: Results, morphology: str, schedule: str, batch: int = 262144) -> dict:
    (row,) = [x for x in r.get(SCHEDULE_MODEL, "rows")
              if x["morphology"] == morphology and x["schedule"] == schedule and x["batch"] == batch]
    return row


SCHEDULE_GPU_262K = "results/bench/tension-schedule-h100-262144.json"
SCHEDULE_GPU_1E6 = "results/bench/tension-schedule-h100-1e6.json"
PROFILE_GPU = "results/bench/tension-profile-h100.json"


def _budget_pairs(r: Results) -> list[tuple[dict, dict]]:
    """(batch 262,144 row, batch 1e6 row) per compaction variant of TENSION_GPU_BUDGET, in run order."""
    rows = r.get(TENSION_GPU_BUDGET, "rows")
    names = list(dict.fromkeys(x["schedule"] for x in rows))
    pick = lambda n, b: next(x for x in rows if x["schedule"] == n and x["batch"] == b)  # noqa: E731
    return [(pick(n, 262144), pick(n, 1000000)) for n in names]


STANCE_RELAX = "results/bench/stance-relaxation.json"
STANCE_RELAX_BEFORE = "results/bench/stance-relaxation-before.json"  # 7fbdc6a: the numpy passes (380b075's search)


def stance_50(r: Results) -> tuple:
    """50-site hold and pick-and-place, this tree (stance-fast-alone.json) and the previous one
    (stance-fast-alone-before.json): proven count, median and max seconds."""
    out = []
    for task in ("hold", "pick_and_place"):
        now, before = (r.get(rel, "summary", f"{task}/50/fast") for rel in (STANCE_ALONE, STANCE_ALONE_BEFORE))
        out += [str(now["statuses"].get("optimal", 0)), sig(now["median_s"]), sig(now["max_s"]),
                str(before["statuses"].get("optimal", 0)), sig(before["median_s"])]
    return tuple(out)


def _stance_metric(r: Results, rel: str, sites: int, seed: int, task: str, formulation: str) -> float:
    """The metric of one optimal-method row of a bench_stance JSON."""
    return next(x["metric"] for x in r.get(rel, "rows") if x["n_sites"] == sites and x["seed"] == seed
                and x["task"] == task and x["formulation"] == formulation and x["method"] == "optimal")


def stance_same_search(r: Results) -> tuple:
    """Instances both trees proved (or proved infeasible) in stance-fast-alone(-before).json: how
    many, and on how many of them the node count, the optimum and the stance are the same."""
    key = lambda x: (x["n_sites"], x["seed"], x["task"])  # noqa: E731
    fast = lambda rel: {key(x): x for x in r.get(rel, "rows") if x["formulation"] == "fast"}  # noqa: E731
    now, before = fast(STANCE_ALONE), fast(STANCE_ALONE_BEFORE)
    both = [k for k in now if now[k]["status"] == "optimal" and before.get(k, {}).get("status") == "optimal"]
    same = sum(now[k]["details"]["nodes"] == before[k]["details"]["nodes"] and now[k]["assignment"] == before[k]["assignment"]
               and now[k]["metric"] == before[k]["metric"] for k in both)
    return str(same), str(len(both))


def stance_relaxation(r: Results) -> tuple:
    """The probe's five caves: statuses, optima, search seconds, nodes, root bounds (one cut, LP),
    the one-pair LP's minimum, pairs eliminated, the MILP's limit and bounds."""
    rows, before = r.get(STANCE_RELAX, "rows"), {x["seed"]: x for x in r.get(STANCE_RELAX_BEFORE, "rows")}
    same = sum(x["nodes"] == before[x["seed"]]["nodes"] for x in rows if x["seed"] in before)
    return (f"{sum(x['status'] == 'optimal' for x in rows)} of {len(rows)}",
            span([x["metric"] for x in rows], lambda v: f"{v:.1f}"), span([x["search_s"] for x in rows], sig),
            span([x["nodes"] for x in rows], sci), span([x["search_s"] for x in before.values()], sig),
            str(same), str(len(rows)), span([x["per_cut_root"] for x in rows], lambda v: f"{v:.0f}"),
            span([x["lp_root"] for x in rows], lambda v: f"{v:.1f}"),
            f"{min(x['lp_one_pair']['min'] for x in rows):.1f}", sum(x["lp_one_pair"]["eliminated"] for x in rows),
            sum(x["n_pairs"] for x in rows), f"{rows[0]['milp']['time_limit_s']:g}",
            span([x["milp"]["dual_bound"] for x in rows], lambda v: f"{v:.1f}"))


def stance_lp_depth2(r: Results) -> tuple:
    """The probe's caves searched again with the LP at depth 2 too: on how many the nodes are the
    same, and the two searches' seconds."""
    rows = r.get(STANCE_RELAX, "rows")
    same = sum(x["lp_depth2"]["nodes"] == x["nodes"] and x["lp_depth2"]["metric"] == x["metric"] for x in rows)
    return (str(same), str(len(rows)), span([x["lp_depth2"]["search_s"] for x in rows], sig),
            span([x["bnb_s"] for x in rows], sig))


def _timed_schedule(r: Results, rel: str, morphology: str, schedule: str) -> dict:
    (row,) = [x for x in r.get(rel, "rows") if x["morphology"] == morphology and x["schedule"] == schedule]
    return row


def _profile(r: Results, morphology: str) -> tuple:
    (run,) = [x for x in r.get(PROFILE_GPU, "runs") if x["morphology"] == morphology]
    return (f"{run['launches_per_run']:,.0f}", f"{run['kernel_ms_per_run']:.1f}",
            f"{1e3 * run['kernel_ms_per_run'] / run['launches_per_run']:.0f}")


QUOTES = [
    Quote("it takes {} s per stance median ({} s max) on the 20-site Fig. 7 inputs against {} s for the cvxpy MILP",
          "results/bench/naive.json",
          lambda r: (sig(r.get("results/bench/naive.json", "new", "wall", "median_s")),
                     sig(r.get("results/bench/naive.json", "new", "wall", "max_s")),
                     sig(r.get("results/bench/naive.json", "before", "wall", "median_s")))),
    Quote("at 500 sites a 5 s limit ended after {} s and a 30 s limit after {} s (stopped in {})", TIME_LIMIT,
          lambda r: (f"{_time_limit_row(r, 500, 5.0)['solve_time_s']:.1f}", f"{_time_limit_row(r, 500, 30.0)['solve_time_s']:.1f}",
                     _time_limit_row(r, 500, 30.0)["stopped_in"])),
    Quote("`MAX_ITERATIONS` ends {} of cable and {} of boom float32 benchmark plans on the CPU (target < 1 %), "
          "{} and {} on the H100 ({} and {} for the previous revision in the same run, whose float32 products were "
          "TensorFloat-32)", TENSION_GPU,
          lambda r: (tension_max_iterations(r, TENSION_CPU, "cable"), tension_max_iterations(r, TENSION_CPU, "boom"),
                     tension_max_iterations(r, TENSION_GPU, "cable"), tension_max_iterations(r, TENSION_GPU, "boom"),
                     tension_max_iterations(r, TENSION_GPU, "cable", "before"),
                     tension_max_iterations(r, TENSION_GPU, "boom", "before"))),
    Quote("at batch 1e6, {} -> {} solves/s for cables and {} -> {} for booms (`tension-h100-uncompacted.json` -> "
          "`tension-h100-compacted-d39cdc8.json`, two calls on one H100), with {} s compile per program uncompacted "
          "and {} s compacted", TENSION_GPU_COMPACTED,
          lambda r: (*(sci(_tension_rows(r, rel, f"{m}/float32")[1000000]) for m in ("cable", "boom")
                       for rel in (TENSION_GPU_PLAIN, TENSION_GPU_COMPACTED)),
                     span([row["compile_s"] for k in ("cable/float32", "boom/float32")
                           for row in r.get(TENSION_GPU_PLAIN, "jax", k)]),
                     span([row["compile_s"] for k in ("cable/float32", "boom/float32")
                           for row in r.get(TENSION_GPU_COMPACTED, "jax", k)]))),
    Quote("That earlier call ran both trees at {} -> {} solves/s for cables and {} -> {} for booms at batch "
          "1e6 (previous revision -> true float32 products)", TENSION_GPU,
          lambda r: tuple(sci(_tension_rows(r, TENSION_GPU, f"{m}/float32", part)[1000000])
                          for m in ("cable", "boom") for part in ("before", "jax"))),
    Quote("the chunk loops took {} s against {} s for the previous revision (09c48c3, whose float64 Gram "
          "matrices were a reduce over the row axis; two host threads in both); the whole "
          "evaluation {} s against {} s with a warm compilation cache, {} s against {} s cold; planning the stances "
          "too (an empty stance cache, and numba's cache empty in that fresh checkout, so the search's loops were "
          "compiled too), {} s", MC_CPU,
          lambda r: (sig(r.get(MC_CPU, "runs", "warm", "timings_s", "evaluating")),
                     sig(r.get(MC_CPU, "runs", "before", "warm", "timings_s", "evaluating")),
                     sig(r.get(MC_CPU, "runs", "warm", "wall_s")), sig(r.get(MC_CPU, "runs", "before", "warm", "wall_s")),
                     sig(r.get(MC_CPU, "runs", "cold", "wall_s")), sig(r.get(MC_CPU, "runs", "before", "cold", "wall_s")),
                     sig(r.get(MC_CPU, "runs", "uncached", "wall_s")))),
    Quote("the physics rollouts' planner (one instance per trial, vmapped over 1000 trials) ran {} body-steps/s "
          "with the summed form in every loop (`sim-cfd6c60.json`), {} now (`sim.json`) and {} for the revision "
          "before both changes (`sim-c030a72.json`)", SIM_CPU,
          lambda r: tuple(sci(next(x["body_steps_per_s"] for x in r.get(rel, "rows")
                                   if x["kind"] == "planner" and x["batch"] == 1000))
                          for rel in (SIM_SUMMED, SIM_CPU, SIM_PREV))),
    Quote("at batch 262,144 the lane-iterations per instance, phases 1 + 2, are: cables {} for one vmapped loop "
          "(the evaluator's Fig. 7 passes, which do not compact), {} compacted, {} refilled on B/16 lanes (mean {}); "
          "booms {}, {} and {} (mean {}), in {} and {} sequential loop iterations refilled against {} and {} "
          "compacted", SCHEDULE_MODEL,
          lambda r: (*(f"{_schedule(r, m, s)['lane_iterations_per_instance']:.1f}" for m in ("cable",)
                       for s in ("plain", "compacted", "refill/16")),
                     f"{_schedule(r, 'cable', 'plain')['mean_iterations']:.1f}",
                     *(f"{_schedule(r, 'boom', s)['lane_iterations_per_instance']:.1f}"
                       for s in ("plain", "compacted", "refill/16")),
                     f"{_schedule(r, 'boom', 'plain')['mean_iterations']:.1f}",
                     *(str(_schedule(r, m, s)["loop_iterations"]) for s in ("refill/16", "compacted")
                       for m in ("cable", "boom")))),
    Quote("at batch 262,144, cables {} solves/s in one vmapped loop, {} compacted and {} refilled; booms {}, {} and "
          "{}; at batch 1e6, cables {} compacted against {} refilled, booms {} against {}", SCHEDULE_GPU_262K,
          lambda r: (*(sci(_timed_schedule(r, SCHEDULE_GPU_262K, m, s)["solves_per_s"]) for m in ("cable", "boom")
                       for s in ("plain", "compacted", "refill/16")),
                     *(sci(_timed_schedule(r, SCHEDULE_GPU_1E6, m, s)["solves_per_s"]) for m in ("cable", "boom")
                       for s in ("compacted", "refill/16")))),
    Quote("its device ran {} kernels per cable solve call ({} ms of kernel time, {} us each on average) and {} per "
          "boom call ({} ms, {} us)", PROFILE_GPU,
          lambda r: tuple(v for m in ("cable", "boom") for v in _profile(r, m))),
    Quote("In the same run the reference takes {} ms per cable solve and {} ms per boom solve", TENSION_CPU,
          lambda r: (sig(r.get(TENSION_CPU, "reference", "cable", "s_per_solve") * 1e3),
                     sig(r.get(TENSION_CPU, "reference", "boom", "s_per_solve") * 1e3, 3))),
    Quote("re-solve (DPP, Clarabel) {} ms (the paper: 1.4 ms with ECOS)", TENSION_CPU,
          lambda r: sig(r.get(TENSION_CPU, "paper_baseline", "s_per_solve") * 1e3)),
    Quote("the batched planner is {}x that on 2 CPU cores", TENSION_CPU,
          lambda r: f"{r.get(TENSION_CPU, 'headline', 'speedup_vs_paper_baseline'):.0f}"),
    Quote("on 2 cores, batches of 1e4 and more, against > 1e5/s: {}; against the previous revision "
          "(09c48c3, whose Gram matrices were a reduce over the row axis) in the same run, {}x, with the same plans to rounding ({} of {} compared "
          "statuses differ, each between OPTIMAL, NEAR_OPTIMAL and MAX_ITERATIONS; |log_p difference| at most {})",
          TENSION_CPU, tension_cpu_targets),
    Quote("its {} YNNPACK calls are the slowest kernels, {} us per launch in float64 and {} us in float32, against "
          "{} and {} us for the average launch",
          TENSION_PROFILE_CPU_BEFORE, tension_cpu_profile_before),
    Quote("{} YNNPACK calls among the {} heaviest kernels of the float64 boom loops", TENSION_PROFILE_CPU,
          tension_cpu_profile_now),
    Quote("float64 booms run {}x the previous revision at batches of 1e4 and more", TENSION_CPU,
          tension_cpu_boom64_gain),
    Quote("the float32 programs, the same in both trees (their plans agree exactly), measured {}x", TENSION_CPU,
          tension_cpu_float32_spread),
    Quote("smoke run by {} plan, Fig. 7's groups by {} to {} of thousands", IDENTICAL,
          identical_plan_counts),
    Quote("(`p_success`, e.g. {} against {})", IDENTICAL, identical_p_success),
    Quote("On an H100, float32, each program timed as the fastest of 3 passes after its compile "
          "(`bench_tension.py --repeats 3`, `tension-h100-repeats.json`): {}; `MAX_ITERATIONS` ends {} of cable "
          "and {} of boom plans. The first timed pass of a program is the slow one (booms at 1e6: {} s)",
          TENSION_GPU_REPEATS, tension_gpu_targets),
    Quote("compaction's budget, shrink factor and stages varied for booms (`bench_tension_schedule.py` "
          "`compacted@BUDGET,SHRINK,STAGES,MIN_LANES`, `tension-h100-compaction-budget.json`, the same call, "
          "fastest of 3 passes), at batch 262,144 and 1e6: {}", TENSION_GPU_BUDGET,
          lambda r: "; ".join(
              f"{'the default ' if row0['schedule'] == 'compacted' else ''}"
              f"{'@' + ','.join(str(row0['compaction'][k]) for k in ('COMPACT_BUDGET', 'COMPACT_SHRINK', 'COMPACT_STAGES', 'COMPACT_MIN_LANES'))} "
              f"{sci(row0['solves_per_s'])} and {sci(row1['solves_per_s'])} solves/s "
              f"(compile {span([row0['compile_s'], row1['compile_s']])} s"
              + (f", {row0['agreement']['status_differs']} statuses differ from the default at 262,144)"
                 if row0.get("agreement") else ")")
              for row0, row1 in _budget_pairs(r))),
    Quote("and {}x on the H100 (against the same re-solve on the GPU host's CPU)", TENSION_GPU,
          lambda r: f"{r.get(TENSION_GPU, 'headline', 'speedup_vs_paper_baseline'):,.0f}"),
    Quote("check compiles ~10 s longer per program) runs {}/s in float32 and {}/s in float64 at batch 1e6 against "
          "the facets path's {}/s", WRENCH_GPU,
          lambda r: (sci(_wrench_rows(r, "check", "float32")[-1]["checks_per_s"]),
                     sci(_wrench_rows(r, "check", "float64")[-1]["checks_per_s"]),
                     sci(_wrench_rows(r, "facets", "float32")[-1]["checks_per_s"]))),
    Quote("runs {}/s at batch 1e6, and its decisions differ from float64 on {} of 1e6 trials ({} re-checked): the "
          "> 5e7/s exact target is {}", WRENCH_GPU,
          lambda r: (sci(_wrench_rows(r, "exact", "float32")[-1]["checks_per_s"]),
                     _wrench_rows(r, "exact", "float32")[-1]["decisions_differ_from_float64_facets"],
                     f'{_wrench_rows(r, "exact", "float32")[-1]["recomputed_fraction"]:.2%}'.replace("%", " %"),
                     "met" if (_wrench_rows(r, "exact", "float32")[-1]["checks_per_s"] > 5e7
                               and _wrench_rows(r, "exact", "float32")[-1]["decisions_differ_from_float64_facets"] == 0)
                     else "not met")),
    Quote("The GPU Monte-Carlo kernels run {} trials/s ({} s of chunk loops, {} s of them in the tension "
          "planner), {} trials/s with the float64 re-check of near-boundary trials ({} s more, outside the chunk "
          "loops), short of the 5e6/s target. Compile dominates short GPU runs: "
          "cold, {} of {} s compile; warm, {} of {} s load programs from the persistent cache.", MC_GPU,
          lambda r: (sci(r.get(MC_GPU, "runs", "cold", "trials_per_s_kernels")),
                     sig(r.get(MC_GPU, "runs", "cold", "timings_s", "evaluating")),
                     sig(r.get(MC_GPU, "runs", "cold", "timings_s", "tensions")),
                     sci(r.get(MC_GPU, "runs", "cold", "n_trials") / _trial_seconds(r.get(MC_GPU, "runs", "cold", "timings_s"))),
                     sig(r.get(MC_GPU, "runs", "cold", "timings_s", "refine")),
                     sig(r.get(MC_GPU, "runs", "cold", "timings_s", "compile"), 3),
                     sig(r.get(MC_GPU, "runs", "cold", "wall_s"), 3),
                     sig(r.get(MC_GPU, "runs", "warm", "timings_s", "compile"), 3),
                     sig(r.get(MC_GPU, "runs", "warm", "wall_s"), 3))),
    Quote("`mc-h100.json` re-checked in chunks of 1024 trials, as every float64 re-check did before "
          "`evaluation.refine_chunk`; one H200 call at {} ran the default (16384 on an accelerator, `mc-h200.json`) "
          "and 1024 (`mc-h200-refine1024.json`) one after the other: the re-check took {} s against {} s cold and "
          "{} s against {} s warm, and the kernels ran {} trials/s, {} with the re-check (against {} at 1024)",
          MC_H200,
          lambda r: (r.get(MC_H200, "provenance", "commit")[:7],
                     *(sig(r.get(rel, "runs", run, "timings_s", "refine")) for run in ("cold", "warm")
                       for rel in (MC_H200, MC_H200_NARROW)),
                     sci(r.get(MC_H200, "runs", "cold", "trials_per_s_kernels")),
                     *(sci(r.get(rel, "runs", "cold", "n_trials") / _trial_seconds(r.get(rel, "runs", "cold", "timings_s")))
                       for rel in (MC_H200, MC_H200_NARROW)))),
    Quote("In an earlier call ({}, `mc-h100-fbaf1ea.json`), beside {}, the tree before the one-pass check and lane "
          "compaction, in the same run: cold, {} of {} s compile against {} of {} s, kernels {} against {} trials/s",
          MC_GPU_PREV,
          lambda r: (r.get(MC_GPU_PREV, "provenance", "commit")[:7], r.get(MC_GPU_PREV, "before_revision"),
                     sig(r.get(MC_GPU_PREV, "runs", "cold", "timings_s", "compile"), 3),
                     sig(r.get(MC_GPU_PREV, "runs", "cold", "wall_s"), 3),
                     sig(r.get(MC_GPU_PREV, "runs", "before", "cold", "timings_s", "compile"), 3),
                     sig(r.get(MC_GPU_PREV, "runs", "before", "cold", "wall_s"), 3),
                     sci(r.get(MC_GPU_PREV, "runs", "cold", "trials_per_s_kernels")),
                     sci(r.get(MC_GPU_PREV, "runs", "before", "cold", "trials_per_s_kernels")))),
    Quote("its float32 tension programs compile in {} s in `mc-h100.json` against {} s in `mc-h100-fbaf1ea.json`, but "
          "those are two calls, and the later host compiled the unchanged sampling programs in {} s against {} s, so "
          "the two totals (cold {} s against {} s)", MC_GPU,
          lambda r: (_program_range(r, MC_GPU, "tensions", "float32"), _program_range(r, MC_GPU_PREV, "tensions", "float32"),
                     _program_range(r, MC_GPU, "sampling"), _program_range(r, MC_GPU_PREV, "sampling"),
                     sig(r.get(MC_GPU, "runs", "cold", "wall_s"), 3), sig(r.get(MC_GPU_PREV, "runs", "cold", "wall_s"), 3))),
    Quote("with the re-check ({} trials re-checked) {} {} are identical too (`agreement-h100.json`)", AGREE_GPU,
          lambda r: (r.get(AGREE_GPU, "n_refined_float64"),
                     "all" if r.get(AGREE_GPU, "identical_fraction") == 1.0 else "not all",
                     f"{r.get(AGREE_GPU, 'n_trials'):,}")),
    Quote("the 20-degree pool gave the robust stance of {} of 10 hold tasks and {} of 10 pick-and-place tasks. "
          "Geometric failure stays at or below {} % in every cell, pick-and-place success is {} % (cables) and {} % "
          "(booms) against the optimal stance's {} % and {} %, and hold success stays at {}-{} %.", ROBUST, robust_ladder),
    Quote("gives {} m^3 for cables and {} m^3 for booms at pose confidence {}, against the naive stance's {} and {} "
          "(at least the naive stance's on {} and {} of 5 caves).", FIG6_LADDER,
          lambda r: (f"{r.get(FIG6_LADDER, 'summary', 'cable', 'robust_margin_m3'):.0f}",
                     f"{r.get(FIG6_LADDER, 'summary', 'boom', 'robust_margin_m3'):.0f}",
                     f"{r.get(FIG6_LADDER, 'pose_confidence'):g}",
                     f"{r.get(FIG6_LADDER, 'summary', 'cable', 'naive_m3'):.0f}",
                     f"{r.get(FIG6_LADDER, 'summary', 'boom', 'naive_m3'):.0f}",
                     r.get(FIG6_LADDER, "summary", "cable", "robust_at_least_naive"),
                     r.get(FIG6_LADDER, "summary", "boom", "robust_at_least_naive"))),
    Quote("optimisation enlarges the workspace {}x for cables and {}x for booms (paper's data: 4.9x and 1.7x), and "
          "booms beat cables most in the naive stance ({}x vs {}x;", FIG6,
          lambda r: tuple(f"{x:.3g}" for x in (
              _fig6_mean(r, "paper", "optimal_cable") / _fig6_mean(r, "paper", "naive_cable"),
              _fig6_mean(r, "paper", "optimal_boom") / _fig6_mean(r, "paper", "naive_boom"),
              _fig6_mean(r, "paper", "naive_boom") / _fig6_mean(r, "paper", "naive_cable"),
              _fig6_mean(r, "paper", "optimal_boom") / _fig6_mean(r, "paper", "optimal_cable")))),
    Quote("with cones checked it keeps {} % (cables) and {} % (booms) of its workspace", FIG6,
          lambda r: tuple(f"{100 * _fig6_mean(r, 'cones', f'optimal_{m}') / _fig6_mean(r, 'paper', f'optimal_{m}'):.0f}"
                          for m in ("cable", "boom"))),
    Quote("On the H100 float32 alone gives {} of {} outcomes identical to the float64 CPU reference (`{}`), and so "
          "did the previous revision's TF32 products on these trials ({} of {}, `{}`)", AGREE_GPU_ALONE,
          lambda r: (f"{round(r.get(AGREE_GPU_ALONE, 'identical_fraction') * r.get(AGREE_GPU_ALONE, 'n_trials')):,}",
                     f"{r.get(AGREE_GPU_ALONE, 'n_trials'):,}", os.path.basename(AGREE_GPU_ALONE),
                     f"{round(r.get(AGREE_GPU_ALONE_BEFORE, 'identical_fraction') * r.get(AGREE_GPU_ALONE_BEFORE, 'n_trials')):,}",
                     f"{r.get(AGREE_GPU_ALONE_BEFORE, 'n_trials'):,}", os.path.basename(AGREE_GPU_ALONE_BEFORE))),
    Quote("at batch 1e6 the float32 one-pass check's decisions differ from float64 on {} of 1e6 trials (all within "
          "{} N of the boundary), against {} with TF32 products (within {} N), and its margins agree with the float32 facets path's to {} "
          "float32 epsilons of scale against {}", WRENCH_GPU,
          lambda r: (lambda now, before: (str(now["decisions_differ_from_float64_facets"]),
                                          small(now["max_abs_float64_margin_where_differ"]),
                                          str(before["decisions_differ_from_float64_facets"]),
                                          small(before["max_abs_float64_margin_where_differ"]),
                                          sig(now["max_margin_diff_eps"]), sig(before["max_margin_diff_eps"])))(
              _wrench_rows(r, "check", "float32")[-1], _wrench_rows(r, "check", "float32", WRENCH_GPU_BEFORE)[-1])),
    Quote("({} of {} trials on the CPU, {} %; see \"Every random draw\"): on the CPU that makes all {} outcomes "
          "identical", AGREE,
          lambda r: (str(r.get(AGREE, "n_refined_float64")), f"{r.get(AGREE, 'n_trials'):,}",
                     sig(100 * r.get(AGREE, "n_refined_float64") / r.get(AGREE, "n_trials")),
                     f"{r.get(AGREE, 'n_trials'):,}" if r.get(AGREE, "identical_fraction") == 1 else "(not all)")),
    Quote("a synthetic {}-trial run (`rbmc.dash.synthetic`) builds in ~{} s into {} MB", DASH,
          lambda r: (sci(r.get(DASH, "n_trials")).replace("1.0e", "1e"), sig(r.get(DASH, "best_build_s"), 1),
                     sig(r.get(DASH, "rrd_mb")))),
    Quote("`results/bench/stance.json`, {} min in all). The fast formulation was also timed alone, on both cores "
          "(`--paper-sizes` empty, `results/bench/stance-fast-alone.json`, {} min)", STANCE_BOTH,
          lambda r: (sig(r.get(STANCE_BOTH, "total_time_s") / 60), sig(r.get(STANCE_ALONE, "total_time_s") / 60))),
    Quote("beats the fast optimum (30-site seed 1 pick-and-place: {} against {})", STANCE_BOTH,
          lambda r: tuple(f"{_stance_metric(r, STANCE_BOTH, 30, 1, 'pick_and_place', form):.2f}" for form in ("paper", "fast"))),
    Quote("Where both proved optimality ({} instances), fast and paper agree exactly (relative difference {})",
          STANCE_BOTH, lambda r: (str(sum(1 for x in r.get(STANCE_BOTH, "rows")
                                          if x["formulation"] == "paper" and x["status"] == "optimal")),
                                  f"{r.get(STANCE_BOTH, 'fast_vs_paper_max_rel_diff'):g}")),
    Quote("The search as measured then took {} s median on the five 30-site hold caves against {} s for", "results/bench/stance-search.json",
          lambda r: (sig(r.get("results/bench/stance-search.json", "summary", "current", "median_s"), 3),
                     sig(r.get("results/bench/stance-search.json", "summary", "baseline", "median_s"), 3))),
    Quote("30-site single-pose, < 3 s, and issue 21's < 2 s: met when the planner runs alone (median {} s, {}/5 "
          "proven, against {} s for the previous revision, the numpy passes, run in the same sitting on the same "
          "idle machine: `stance-fast-alone-before.json`)", STANCE_ALONE,
          lambda r: (sig(r.get(STANCE_ALONE, "summary", "hold/30/fast", "median_s"), 3),
                     str(r.get(STANCE_ALONE, "summary", "hold/30/fast", "statuses").get("optimal", 0)),
                     sig(r.get(STANCE_ALONE_BEFORE, "summary", "hold/30/fast", "median_s"), 3))),
    Quote("the fast search's incumbent after 30 s is at least the paper MILP's after 120 s on {} of the {} hold "
          "caves (smallest margin {} N)", STANCE_ALONE, stance_50_hold_vs_milp),
    Quote("50 sites, < 30 s: met. The hold: {} of 5 proven within the 30 s limit (median {} s, max {} s), "
          "against {} of 5 for the previous revision (median {} s); pick-and-place: {} of 5 (median {} s, max {} s), "
          "against {} of 5 (median {} s)", STANCE_ALONE, stance_50),
    Quote("The search visits the same nodes as before: on {} of the {} instances both revisions proved optimal, "
          "the same node count, stance and optimum", STANCE_ALONE, stance_same_search),
    Quote("20-site 4-pose pick-and-place, < 10 s: met ({} s).", STANCE_ALONE,
          lambda r: sig(r.get(STANCE_ALONE, "summary", "pick_and_place/20/fast", "median_s"))),
    Quote("(`experiments/probe_stance_relaxation.py`, `stance-relaxation.json`: the five 50-site hold caves, each "
          "searched to completion, one process alone on the 2 cores): every cave is proven optimal "
          "({}) at {} N, in {} s ({} nodes; {} s for the numpy passes, `stance-relaxation-before.json`, the same "
          "node count on {} of {} caves). Over each final pool, the cuts that make the proof, the root bound is "
          "{} for the best single cut and {} for the LP; the LP with one pair fixed stays at {} or more ({} of {} "
          "pairs eliminated); the MILP over the pool, started from the optimum, ends its {} s at a bound of {}",
          STANCE_RELAX, stance_relaxation),
    Quote("The LP now bounds only the root by default: with the LP at depth 2 too, the five 50-site hold "
          "searches visit the same nodes, with the same optimum, on {} of {} caves, and take {} s against {} s",
          STANCE_RELAX, stance_lp_depth2),
    Quote("Strict xfails left in tests/: {}.", "tests/ (xfail markers)",
          _strict_xfails),
]


# --- check / write ------------------------------------------------------------------------------

def render(readme: str, r: Results) -> str:
    """readme with every generated block rewritten from the JSONs."""
    def sub(m: re.Match) -> str:
        name = m.group("name")
        if name not in TABLES:
            raise SourceError(f"README.md: unknown generated block {name!r} (known: {', '.join(TABLES)})")
        body = TABLES[name](r)
        if HISTORICAL in body:
            body += (f"\n{HISTORICAL} made by an older rbmc and kept as historical in `results/ARCHIVAL.toml` "
                     "(its reason says why it was not re-run).\n")
        return m.group(1) + body + m.group(4)

    return BLOCK.sub(sub, readme)


def problems(readme: str, r: Results) -> list[str]:
    """Every disagreement between readme and the JSONs, one message each (empty when they agree)."""
    out = []
    names = [m.group("name") for m in BLOCK.finditer(readme)]
    out += [f"README.md: no generated block {n!r} (add <!-- generated: {n} --> ... <!-- /generated -->)"
            for n in TABLES if n not in names]
    out += [f"README.md: block {n!r} appears {names.count(n)} times" for n in set(names) if names.count(n) > 1]
    try:
        fresh = render(readme, r)
    except SourceError as e:
        return out + [str(e)]
    for m_old, m_new in zip(BLOCK.finditer(readme), BLOCK.finditer(fresh)):
        if m_old.group("body") != m_new.group("body"):
            diff = difflib.unified_diff(m_old.group("body").splitlines(), m_new.group("body").splitlines(),
                                        "README.md", "from the JSONs", lineterm="", n=0)
            out.append(f"README.md block {m_old.group('name')!r} differs from the JSONs "
                       f"(python experiments/readme_tables.py --write):\n" + "\n".join(diff))
    flat = " ".join(readme.split())  # a quoted phrase may wrap across lines
    for q in QUOTES:
        try:
            want = q.expected(r)
        except SourceError as e:
            out.append(str(e))
            continue
        if " ".join(want.split()) not in flat:
            out.append(f"README.md does not say {want!r} ({q.source}); the quoted number must match")
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    mode = ap.add_mutually_exclusive_group(required=True)
    mode.add_argument("--check", action="store_true", help="exit 1 when README.md disagrees with the JSONs")
    mode.add_argument("--write", action="store_true", help="rewrite README.md's generated blocks")
    ap.add_argument("--readme", default=os.path.join(ROOT, "README.md"))
    args = ap.parse_args(argv)
    with open(args.readme) as f:
        readme = f.read()
    r = Results()
    try:
        if args.write:
            new = render(readme, r)
            if new != readme:
                with open(args.readme, "w") as f:
                    f.write(new)
            print(f"{args.readme}: {len(BLOCK.findall(new))} generated blocks written")
        found = problems(readme if args.check else new, r)
    except SourceError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    for p in found:
        print(p, file=sys.stderr)
    return 1 if found else 0


if __name__ == "__main__":
    raise SystemExit(main())
