"""Stance tables: plan several caves with several methods and print / serialise the results."""

from __future__ import annotations

import math

from rbmc.plan.stance.api import StancePlan, plan_stance


def plan_table(caves, robot, task, methods=("optimal", "naive"), **kwargs) -> list[dict]:
    """Plan every (cave, method); ``caves`` is a list of Cave or a dict name -> Cave.

    Returns one row per plan: {"cave": name, "method": ..., **StancePlan.to_dict()}; extra keyword
    arguments go to ``plan_stance`` (formulation, quality, solver, time_limit, cache_dir, ...)."""
    items = caves.items() if isinstance(caves, dict) else ((str(i), c) for i, c in enumerate(caves))
    rows = []
    for name, cave in items:
        for method in methods:
            plan = plan_stance(robot, cave, task, method, **kwargs)
            rows.append({"cave": name, **plan.to_dict()})
    return rows


def _fmt(x, spec):
    return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, spec)


def print_table(rows: list[dict], *, title: str = "Stance plans", file=None) -> None:
    """Print rows from ``plan_table`` (or single-plan dicts) as a table (rich if available)."""
    head = ["cave", "method", "assignment", "metric", "status", "gap", "time (s)", "source"]
    body = [[str(r.get("cave", "-")), r["method"] + ("" if r["formulation"] in ("-", "fast") else f"/{r['formulation']}"),
             " ".join(str(a) for a in r["assignment"]), _fmt(r["metric"], ".4f"), r["status"],
             _fmt(r["gap"], ".1e"), _fmt(r["solve_time_s"], ".2f"), r["incumbent_source"]] for r in rows]
    try:
        from rich.console import Console
        from rich.table import Table
    except ImportError:
        widths = [max(len(h), *(len(b[i]) for b in body)) for i, h in enumerate(head)]
        print(title, file=file)
        print("  ".join(h.ljust(w) for h, w in zip(head, widths)), file=file)
        for b in body:
            print("  ".join(c.ljust(w) for c, w in zip(b, widths)), file=file)
        return
    table = Table(title=title)
    for h in head:
        table.add_column(h, justify="right" if h in ("metric", "gap", "time (s)") else "left")
    for b in body:
        table.add_row(*b)
    Console(file=file, width=140).print(table)


__all__ = ["StancePlan", "plan_table", "print_table"]
