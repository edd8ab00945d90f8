"""Stance tables: print rows of StancePlan.to_dict() (``rbmc plan``)."""

from __future__ import annotations

import math


def _fmt(x, spec):
    return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, spec)


def print_table(rows: list[dict], *, title: str = "Stance plans", file=None) -> None:
    """Print rows (StancePlan.to_dict() plus a "cave" name) as a table (rich if available)."""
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


__all__ = ["print_table"]
