"""``rbmc summary RUN_DIR``: print the failure-rate table of a run directory."""

from __future__ import annotations

import math
import os
import sys


def add_parser(sub) -> None:
    p = sub.add_parser("summary", help="print the summary table of a run directory")
    p.add_argument("run_dir")
    p.set_defaults(func=run)


def run(args) -> int:
    """Print the table; exit 0 for a complete run, 1 for an unfinished one (the table of its
    finished cells and a line saying how to finish it), 2 for a missing or malformed summary."""
    top = read_top(args.run_dir)
    print_summary(top)
    return 0 if top["complete"] else 1


def read_top(run_dir: str) -> dict:
    """The top-level summary.json of ``run_dir``, checked to hold every field the table needs;
    ValueError (one line naming the file and the field) otherwise."""
    from rbmc.results import RESULTS_FORMAT, read_json

    path = os.path.join(run_dir, "summary.json")
    if not os.path.exists(path):
        raise ValueError(f"run directory {run_dir!r}: no summary.json (not an rbmc run, or not started)")
    if not os.path.isfile(path):
        raise ValueError(f"{path}: not a file")
    try:
        top = read_json(path)
    except (ValueError, RecursionError):  # UnicodeDecodeError is a ValueError
        raise ValueError(f"{path}: not valid JSON (a partial or foreign file)") from None
    if not isinstance(top, dict) or top.get("format") != RESULTS_FORMAT:
        got = top.get("format") if isinstance(top, dict) else None
        raise ValueError(f"{path}: results format {got!r}, this rbmc reads format {RESULTS_FORMAT}")
    _check(top, TOP, path, "")
    for i, cell in enumerate(top["cells"]):
        _check(cell, CELL, path, f"cells[{i}].")
        for key in ("point", "stances"):
            if not isinstance(cell.get(key, {}), dict):
                raise ValueError(f"{path}: field cells[{i}].{key} is not an object")
        if cell["status"] == "done":
            _check(cell, DONE_CELL, path, f"cells[{i}].")
            for j, g in enumerate(cell["groups"]):
                _check(g, GROUP, path, f"cells[{i}].groups[{j}].")
                _check(g["margin"], MARGIN, path, f"cells[{i}].groups[{j}].margin.")
                for k in RATES:
                    _check(g[k], RATE, path, f"cells[{i}].groups[{j}].{k}.")
                    ci = g[k]["ci95"]
                    if g[k]["rate"] is not None and not (len(ci) == 2 and all(isinstance(x, _NUM) for x in ci)):
                        raise ValueError(f"{path}: field cells[{i}].groups[{j}].{k}.ci95 is not two numbers")
    if len(top["cells"]) > top["n_cells"]:
        raise ValueError(f"{path}: {len(top['cells'])} cells listed, more than n_cells = {top['n_cells']}")
    return top


_NUM = (int, float)
TOP = {"n_cells": int, "cells": list, "complete": bool}
CELL = {"cell": str, "status": str}
DONE_CELL = {"groups": list}
RATES = ("success", "geometric_failure", "stochastic_failure")
GROUP = {"planner": str, "morphology": str, "family": str, "n_trials": int, "n_evaluated": int,
         **{k: dict for k in RATES}, "stochastic_given_geometric_ok": dict, "margin": dict}
RATE = {"rate": (*_NUM, type(None)), "ci95": list}
MARGIN = {"median": (*_NUM, type(None))}


def _check(obj, spec: dict, path: str, where: str) -> None:
    if not isinstance(obj, dict):
        raise ValueError(f"{path}: {where.rstrip('.') or 'the summary'} is not an object")
    for key, kind in spec.items():
        if key not in obj:
            raise ValueError(f"{path}: field {where}{key} is missing")
        v = obj[key]
        if isinstance(v, bool) and kind is not bool or not isinstance(v, kind):
            raise ValueError(f"{path}: field {where}{key} is {type(v).__name__}, not {_kind(kind)}")


def _kind(kind) -> str:
    kinds = kind if isinstance(kind, tuple) else (kind,)
    return " or ".join("null" if k is type(None) else k.__name__ for k in kinds)


def _pct(entry: dict | None) -> str:
    if not entry or entry.get("rate") is None:
        return "-"
    lo, hi = entry["ci95"]
    return f"{100 * entry['rate']:.1f} ({100 * lo:.1f}-{100 * hi:.1f})"


def print_summary(top: dict) -> None:
    from rich.console import Console
    from rich.table import Table

    console = Console(width=None if sys.stdout.isatty() else 140)
    for cell in top.get("cells", []):
        point = " ".join(f"{k}={v}" for k, v in cell.get("point", {}).items())
        title = f"{top.get('name', '')} {cell.get('cell', '')} {point}".strip()
        if cell.get("status") != "done":
            console.print(f"[bold]{title}[/bold]: {cell.get('status')} {cell.get('error', '')}")
            continue
        table = Table(title=title, title_justify="left")
        for col in ("planner", "morph.", "family", "trials", "success % (95% CI)", "geometric %", "stochastic %",
                    "stoch. | feasible", "predicted", "margin"):
            table.add_column(col, justify="right" if col not in ("planner", "morph.", "family") else "left",
                             no_wrap=True)
        for g in cell["groups"]:
            cond = g["stochastic_given_geometric_ok"]
            pred = cond.get("predicted_rate")
            ev = g["n_evaluated"]
            trials = f"{ev}" if ev == g["n_trials"] else f"{ev}/{g['n_trials']} evaluated"
            med = g["margin"]["median"]
            table.add_row(g["planner"], g["morphology"], g["family"].replace("pick_and_place", "pick&place"), trials, _pct(g["success"]),
                          _pct(g["geometric_failure"]), _pct(g["stochastic_failure"]),
                          "-" if cond.get("rate") is None else f"{100 * cond['rate']:.1f}",
                          "-" if pred is None or not math.isfinite(pred) else f"{100 * pred:.1f}", "-" if med is None else f"{med:.3g}")
        console.print(table)
        console.print("  stoch. | feasible: stochastic failures among the geometrically feasible trials, %; predicted:"
                      " 1 - their mean planned success probability, %; margin: median wrench-space margin, N/Nm")
        bad = {k: v for k, v in cell.get("stances", {}).items() if not k.endswith(":optimal")}
        if bad:
            console.print(f"  stance plans not proven optimal: {bad}")
    if not top.get("complete", True):
        n_done = sum(c.get("status") == "done" for c in top.get("cells", []))
        console.print(f"{n_done} of {top.get('n_cells', '?')} cells finished; re-run the same command to finish")
