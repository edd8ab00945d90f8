"""``rbmc summary RUN_DIR``: print the failure-rate table of a run directory."""

from __future__ import annotations

import math
import os
import sys

from rbmc.errors import InputError



def add_parser(sub) -> None:
    help_ = "print the failure table of a finished (or partial) run directory"
    p = sub.add_parser("summary", help=help_, description=help_ + ".")
    p.add_argument("run_dir", help="run directory written by `rbmc run`, e.g. runs/default")
    p.add_argument("--format", choices=FORMATS, default="table",
                   help="table (terminal; plain text in a pipe), markdown or csv (default table)")
    p.set_defaults(func=run)


def run(args) -> int:
    """Print the table; exit 0 for a complete run, 1 for an unfinished one (the table of its
    finished cells and a line saying how to finish it), 2 for a missing or malformed summary."""
    top = read_top(args.run_dir)
    print_summary(top, args.format)
    return 0 if top["complete"] else 1


def read_top(run_dir: str) -> dict:
    """The top-level summary.json of ``run_dir``, checked to hold every field the table needs;
    ValueError (one line naming the file and the field) otherwise."""
    from rbmc.results import RESULTS_FORMAT, read_json

    path = os.path.join(run_dir, "summary.json")
    if not os.path.exists(path):
        raise InputError(f"run directory {run_dir!r}: no summary.json (not an rbmc run, or not started)")
    if not os.path.isfile(path):
        raise InputError(f"{path}: Is a directory or not a regular file (expected the run's summary.json file)")
    try:
        top = read_json(path)
    except (ValueError, RecursionError):  # UnicodeDecodeError is a ValueError
        raise InputError(f"{path}: not valid JSON (a partial or foreign file)") from None
    if not isinstance(top, dict) or top.get("format") != RESULTS_FORMAT:
        got = top.get("format") if isinstance(top, dict) else None
        raise InputError(f"{path}: results format {got!r}, this rbmc reads format {RESULTS_FORMAT}")
    _check(top, TOP, path, "")
    for i, cell in enumerate(top["cells"]):
        _check(cell, CELL, path, f"cells[{i}].")
        for key in ("point", "stances"):
            if not isinstance(cell.get(key, {}), dict):
                raise InputError(f"{path}: field cells[{i}].{key} is not an object")
        if cell["status"] == "done":
            _check(cell, DONE_CELL, path, f"cells[{i}].")
            for j, g in enumerate(cell["groups"]):
                _check(g, GROUP, path, f"cells[{i}].groups[{j}].")
                _check(g["margin"], MARGIN, path, f"cells[{i}].groups[{j}].margin.")
                for k in RATES:
                    _check(g[k], RATE, path, f"cells[{i}].groups[{j}].{k}.")
                    ci = g[k]["ci95"]
                    if g[k]["rate"] is not None and not (len(ci) == 2 and all(isinstance(x, _NUM) for x in ci)):
                        raise InputError(f"{path}: field cells[{i}].groups[{j}].{k}.ci95 is not two numbers")
    if len(top["cells"]) > top["n_cells"]:
        raise InputError(f"{path}: {len(top['cells'])} cells listed, more than n_cells = {top['n_cells']}")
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
        raise InputError(f"{path}: {where.rstrip('.') or 'the summary'} is not an object")
    for key, kind in spec.items():
        if key not in obj:
            raise InputError(f"{path}: field {where}{key} is missing")
        v = obj[key]
        if isinstance(v, bool) and kind is not bool or not isinstance(v, kind):
            raise InputError(f"{path}: field {where}{key} is {type(v).__name__}, not {_kind(kind)}")


def _kind(kind) -> str:
    kinds = kind if isinstance(kind, tuple) else (kind,)
    return " or ".join("null" if k is type(None) else k.__name__ for k in kinds)


FORMATS = ("table", "markdown", "csv")

#: Column headers of the full layout (wide terminals, pipes, markdown), then the abbreviated
#: headers of the narrow layout (< ~120 columns) with their legend.
FULL = ("planner", "morphology", "task", "trials", "success %", "geometric %", "stochastic %",
        "stoch. if feasible %", "predicted %", "margin")
SHORT = ("plan.", "morph", "task", "trials", "success", "geom.", "stoch.", "st|f", "pred", "margin")
TASKS = {"single_pose": "hold", "pick_and_place": "pick&place"}
SHORT_VALUES = {"optimal": "opt.", "pick&place": "p&p"}
LEGEND = ("rates in % of the evaluated trials, 95 % Wilson interval below each; plan.: stance planner "
          "(opt. = optimal); task: hold = single-pose hold, p&p = pick-and-place (4 poses); geom.: "
          "geometric failures; stoch.: stochastic failures; st|f: stochastic failures among the "
          "geometrically feasible trials; pred: 1 - their mean planned success probability; margin: "
          "median wrench-space margin, N/Nm")
FOOTNOTE = ("stoch. if feasible: stochastic failures among the geometrically feasible trials; predicted: "
            "1 - their mean planned success probability; margin: median wrench-space margin, N/Nm; "
            "rates in % of the evaluated trials with 95 % Wilson intervals")


def _plain_box():
    from rich.box import Box

    return Box("    \n    \n -- \n    \n    \n    \n    \n    \n", ascii=True)  # SIMPLE_HEAD in ASCII


def _pct(x) -> str:
    return "-" if x is None or not math.isfinite(x) else f"{100 * x:.1f}"


def _rate(entry: dict | None) -> tuple[str, str]:
    """(rate, 95 % interval) of a summary rate entry, in %."""
    if not entry or entry.get("rate") is None:
        return "-", ""
    lo, hi = entry["ci95"]
    return _pct(entry["rate"]), f"{_pct(lo)}-{_pct(hi)}"


def _group_cells(g: dict) -> dict:
    """The display strings of one summary group."""
    cond = g["stochastic_given_geometric_ok"]
    ev, n = g["n_evaluated"], g["n_trials"]
    med = g["margin"]["median"]
    return {"planner": g["planner"], "morphology": g["morphology"], "task": TASKS.get(g["family"], g["family"]),
            "trials": f"{ev}" if ev == n else f"{ev}/{n}", "success": _rate(g["success"]),
            "geometric": _rate(g["geometric_failure"]), "stochastic": _rate(g["stochastic_failure"]),
            "cond": _pct(cond.get("rate")), "pred": _pct(cond.get("predicted_rate")),
            "margin": "-" if med is None else f"{med:.3g}"}


def _title(top: dict, cell: dict) -> str:
    point = " ".join(f"{k}={v}" for k, v in cell.get("point", {}).items())
    return f"{top.get('name', '')} {cell.get('cell', '')} {point}".strip()


def _full_table(title: str, rows: list[dict], box_style):
    from rich.table import Table

    table = Table(title=title, title_justify="left", box=box_style, padding=(0, 1, 0, 0), pad_edge=False, show_edge=False)
    for col in FULL:
        table.add_column(col, justify="left" if col in FULL[:3] else "right", no_wrap=True)
    for r in rows:
        table.add_row(r["planner"], r["morphology"], r["task"], r["trials"],
                      *(f"{v} ({ci})" if ci else v for v, ci in (r["success"], r["geometric"], r["stochastic"])),
                      r["cond"], r["pred"], r["margin"])
    return table


def _narrow_table(title: str, rows: list[dict]):
    """Abbreviated headers and values, each rate's interval on a second line: fits 80 columns."""
    from rich import box
    from rich.table import Table

    table = Table(title=title, title_justify="left", box=box.SIMPLE_HEAD, padding=0, pad_edge=False, show_edge=False)
    for col in SHORT:
        table.add_column(col, justify="left" if col in SHORT[:3] else "right", no_wrap=True)
    short = lambda v: SHORT_VALUES.get(v, v)  # noqa: E731
    for r in rows:
        trials = r["trials"].replace("/", "\nof ")
        table.add_row(short(r["planner"]), r["morphology"], short(r["task"]), trials,
                      *(f"{v}\n[dim]{ci}[/dim]" for v, ci in (r["success"], r["geometric"], r["stochastic"])),
                      r["cond"], r["pred"], r["margin"])
    return table


def stance_notes(counts: dict) -> list[tuple[bool, str]]:
    """The cell's stance-status counts ("planner:status" -> n) in words: (notable, sentence) pairs.
    Proven-optimal stances need no note; naive/heuristic "feasible" stances are expected (those
    planners make no optimality claim); anything else is notable."""
    notes = []
    for key, n in sorted(counts.items()):
        planner, _, status = key.partition(":")
        s = "" if n == 1 else "s"
        if status == "optimal":
            continue
        if status == "feasible":
            notes.append((False, f"{n} {planner} stance{s} feasible, with no optimality claim (expected: the "
                                 f"{planner} planner never proves optimality)"))
        elif status in ("time_limit", "gap_limit"):
            why = "planning time limit" if status == "time_limit" else "gap limit"
            notes.append((True, f"{n} {planner} stance{s} hit the {why}: evaluated with the best stance found, "
                                f"not proven optimal (gaps in the cell's stances.json)"))
        elif status == "infeasible":
            notes.append((True, f"{n} {planner} task{s} with no stance that can apply the task wrench: "
                                f"their trials are not evaluated (trials column: evaluated of total)"))
        elif status == "error":
            notes.append((True, f"{n} {planner} stance solve{s} failed: their trials are not evaluated; a re-run "
                                f"retries them (errors in the cell's stances.json)"))
        else:
            notes.append((True, f"{n} {planner} stance{s} with status {status!r}"))
    return notes


def print_summary(top: dict, fmt: str = "table", *, console=None, file=None) -> None:
    """Print the failure table of every cell of a top-level summary.

    fmt "table": rich, sized to ``console`` (default: stdout; a terminal gets the full layout when it
    is wide enough, else an abbreviated one with a legend; a pipe gets the full layout in plain text,
    as wide as it needs). "markdown": a pipe table per cell. "csv": one row per group, rates as
    fractions exactly as in summary.json. ``file`` (default stdout) for markdown and csv."""
    if fmt not in FORMATS:
        raise InputError(f"--format: {fmt!r}, expected one of {', '.join(FORMATS)}")
    file = file or sys.stdout
    if fmt == "csv":
        return _print_csv(top, file)
    if fmt == "markdown":
        _print_markdown(top, file)
        if unfinished_line(top):
            print(unfinished_line(top), file=file)
        return None
    from rich import box
    from rich.console import Console

    PLAIN_BOX = _plain_box()
    plain = console is None and not sys.stdout.isatty()
    if console is None:  # a pipe: plain text, lines as long as the table needs
        console = Console(width=100_000, no_color=True, highlight=False) if plain else Console()
    for cell in top.get("cells", []):
        title = _title(top, cell)
        if cell.get("status") != "done":
            console.print(f"{title}: {cell.get('status')} {cell.get('error', '')}", highlight=False, markup=False)
            continue
        rows = [_group_cells(g) for g in cell["groups"]]
        table = _full_table(title, rows, PLAIN_BOX if plain else box.SIMPLE_HEAD)
        if plain or _natural_width(console, table) <= console.width:
            console.print(table)
            console.print(f"  {FOOTNOTE}", highlight=False, soft_wrap=plain)
        else:
            narrow = _narrow_table(title, rows)
            if _natural_width(console, narrow) <= console.width:
                console.print(narrow)
            else:  # very narrow: one block of labelled values per group
                console.print(title, highlight=False, markup=False)
                for r in rows:
                    console.print(_block(r), highlight=False, markup=False)
            console.print(f"  {LEGEND}", highlight=False)
        for notable, text in stance_notes(cell.get("stances", {})):
            console.print(f"  {'note' if notable else 'stances'}: {text}", highlight=False, markup=False,
                          soft_wrap=plain)
    if unfinished_line(top):
        console.print(unfinished_line(top), highlight=False, markup=False)


def unfinished_line(top: dict) -> str | None:
    """"2 of 4 cells finished; re-run the same command to finish" for an unfinished run, else None."""
    if top.get("complete", True):
        return None
    n_done = sum(c.get("status") == "done" for c in top.get("cells", []))
    return f"{n_done} of {top.get('n_cells', '?')} cells finished; re-run the same command to finish"


def _block(r: dict) -> str:
    rates = "  ".join(f"{name} {v}" + (f" ({ci})" if ci else "") for name, (v, ci) in
                      (("success", r["success"]), ("geom.", r["geometric"]), ("stoch.", r["stochastic"])))
    return (f"{r['planner']} {r['morphology']} {r['task']}, {r['trials']} trials\n  {rates}\n"
            f"  st|f {r['cond']}  pred {r['pred']}  margin {r['margin']}")


def _natural_width(console, renderable) -> int:
    """The width a renderable takes when nothing constrains it."""
    from rich.measure import Measurement

    return Measurement.get(console, console.options.update_width(1_000_000), renderable).maximum


def _print_markdown(top: dict, file) -> None:
    for cell in top.get("cells", []):
        title = _title(top, cell)
        if cell.get("status") != "done":
            print(f"**{title}**: {cell.get('status')} {cell.get('error', '')}\n", file=file)
            continue
        print(f"**{title}**\n", file=file)
        print("| " + " | ".join(FULL) + " |", file=file)
        print("|" + "|".join("---" if c in FULL[:3] else "---:" for c in FULL) + "|", file=file)
        for g in cell["groups"]:
            r = _group_cells(g)
            rates = [f"{v} ({ci})" if ci else v for v, ci in (r["success"], r["geometric"], r["stochastic"])]
            vals = [r["planner"], r["morphology"], r["task"], r["trials"], *rates, r["cond"], r["pred"], r["margin"]]
            print("| " + " | ".join(v.replace("|", "\\|") for v in vals) + " |", file=file)
        print(f"\n{FOOTNOTE}", file=file)
        for notable, text in stance_notes(cell.get("stances", {})):
            print(f"- {'note' if notable else 'stances'}: {text}", file=file)
        print(file=file)


CSV_RATES = (("success", "success"), ("geometric", "geometric_failure"), ("stochastic", "stochastic_failure"),
             ("stochastic_given_feasible", "stochastic_given_geometric_ok"))


def csv_columns(top: dict) -> list[str]:
    axes = sorted({k for c in top.get("cells", []) for k in c.get("point", {})})
    cols = ["cell", *axes, "status", "planner", "morphology", "family", "n_trials", "n_evaluated"]
    for name, _ in CSV_RATES:
        cols += [f"{name}_count", f"{name}_rate", f"{name}_ci95_lo", f"{name}_ci95_hi"]
    return cols + ["predicted_stochastic_given_feasible", "margin_median"]


def _print_csv(top: dict, file) -> None:
    """One row per (cell, group); a cell that did not finish gets one row with its status. Numbers
    are written as Python's repr, so they read back exactly as summary.json holds them."""
    import csv

    cols = csv_columns(top)
    writer = csv.DictWriter(file, fieldnames=cols, lineterminator="\n")
    writer.writeheader()
    for cell in top.get("cells", []):
        base = {"cell": cell.get("cell", ""), "status": cell.get("status", ""), **cell.get("point", {})}
        if cell.get("status") != "done":
            writer.writerow(base)
            continue
        for g in cell["groups"]:
            row = {**base, "planner": g["planner"], "morphology": g["morphology"], "family": g["family"],
                   "n_trials": g["n_trials"], "n_evaluated": g["n_evaluated"],
                   "predicted_stochastic_given_feasible": _num(g["stochastic_given_geometric_ok"].get("predicted_rate")),
                   "margin_median": _num(g["margin"]["median"])}
            for name, key in CSV_RATES:
                e = g[key]
                row.update({f"{name}_count": e["count"], f"{name}_rate": _num(e["rate"]),
                            f"{name}_ci95_lo": _num(e["ci95"][0]), f"{name}_ci95_hi": _num(e["ci95"][1])})
            writer.writerow(row)


def _num(x) -> str:
    return "" if x is None else repr(float(x))
