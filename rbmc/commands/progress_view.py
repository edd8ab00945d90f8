"""The terminal view of ``rbmc run``'s progress events (``rbmc.mc.progress``).

On a terminal: one live rich line for the current stage (bar, count, trials/s and ETA while
evaluating) and one permanent line per finished stage, with its time. rich rather than tqdm
because the failure table is rich already, and rich's live display keeps the log lines that
``rbmc run`` prints to stderr above the bar instead of tearing it. Elsewhere (a pipe, a log file,
CI): ``rbmc.mc.progress.StageLog``, one plain line per stage change.
"""

from __future__ import annotations

import time

from rich.console import Console
from rich.progress import BarColumn, Progress, SpinnerColumn, TextColumn, TimeElapsedColumn
from rich.table import Column

UNITS = {"planning": "stances", "physics": "rollouts"}


class RichStages:
    """A ``Progress`` (rbmc.mc.progress) drawn with rich on stderr; use as a context manager."""

    def __init__(self, console: Console | None = None, clock=time.monotonic):
        self.clock = clock
        # the live line: stage, bar, count, then the note (trials/s and ETA while evaluating), cut to
        # the terminal's width if need be; the permanent lines of finished stages are printed whole
        note = TextColumn("{task.fields[count]}  {task.fields[note]}",
                          table_column=Column(no_wrap=True, overflow="ellipsis", ratio=1))
        self.view = Progress(SpinnerColumn(), TextColumn("[bold]{task.description:<10}"), BarColumn(bar_width=16),
                             TimeElapsedColumn(), note, console=console or Console(stderr=True), transient=True)
        self.task = None
        self._reset()

    def _reset(self) -> None:
        self.current, self.detail = None, ""
        self.done: dict[str, int] = {}
        self.totals: dict[str, int | None] = {}
        self.entered = self.busy_s = 0.0
        self.entered_count = 0
        self.started = self.clock()

    def __enter__(self):
        self.view.start()
        return self

    def __exit__(self, *exc) -> None:
        self.view.stop()

    def stage(self, name: str, total: int | None = None, detail: str = "") -> None:
        now = self.clock()
        if name == "planning" or self.current == "done":  # a run's or a batch's first stage
            self._reset()
        self._finish(now)
        self.current, self.detail, self.entered = name, detail, now
        self.totals[name] = total
        self.done[name] = self.done.get(name, 0) if name == "evaluating" else 0
        self.entered_count = self.done[name]
        if self.task is not None:
            self.view.remove_task(self.task)
            self.task = None
        if name == "done":
            trials = self.done.get("evaluating", 0)
            self.view.console.print(f"  [green]✓[/green] {'done':<10}  {trials} trials in {now - self.started:.1f} s",
                                    highlight=False)
            return
        self.task = self.view.add_task(name, total=total, completed=self.done[name], count=self._count(name),
                                       note=detail)

    def advance(self, n: int = 1) -> None:
        if self.current is None or self.current == "done":
            return
        self.done[self.current] += n
        note = self.detail
        if self.current == "evaluating":
            busy = self.busy_s + self.clock() - self.entered
            if busy > 0 and self.done["evaluating"]:
                rate = self.done["evaluating"] / busy
                left = ((self.totals["evaluating"] or 0) - self.done["evaluating"]) / rate
                note = f"{rate:,.0f} trials/s  ETA {_clock(left)}"
        self.view.update(self.task, completed=self.done[self.current], count=self._count(self.current), note=note)

    def _count(self, name: str) -> str:
        total = self.totals.get(name)
        return "" if total is None else f"{self.done[name]}/{total} {UNITS.get(name, 'trials')}"

    def _finish(self, now: float) -> None:
        """Print the permanent line of the stage being left."""
        name = self.current
        if name is None or name == "done":
            return
        took = now - self.entered
        if name == "evaluating":
            self.busy_s += took
        count = self._count(name)
        if count and name == "evaluating" and took > 0:
            count += f" ({(self.done[name] - self.entered_count) / took:,.0f} trials/s)"
        text = "  ".join(x for x in (f"{name:<10}", count, self.detail, f"{took:.1f} s") if x)
        self.view.console.print(f"  [green]✓[/green] {text}", highlight=False)


def _clock(seconds: float) -> str:
    seconds = max(0, int(round(seconds)))
    return f"{seconds // 3600}:{seconds // 60 % 60:02d}:{seconds % 60:02d}"
