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
    from rbmc.results import RESULTS_FORMAT, read_json

    path = os.path.join(args.run_dir, "summary.json")
    if not os.path.exists(path):
        raise ValueError(f"run directory {args.run_dir!r}: no summary.json (not an rbmc run, or not started)")
    try:
        top = read_json(path)
    except ValueError:
        raise ValueError(f"{path}: not valid JSON (a partial or foreign file)") from None
    if not isinstance(top, dict) or top.get("format") != RESULTS_FORMAT:
        got = top.get("format") if isinstance(top, dict) else None
        raise ValueError(f"{path}: results format {got!r}, this rbmc reads format {RESULTS_FORMAT}")
    print_summary(top)
    return 0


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
