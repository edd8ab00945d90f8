"""Progress events of a cell evaluation: the evaluator says which stage it is in and how far it got;
whoever called it decides how (and whether) to show that. The library never prints by itself.

Stages of one cell, in order (``compiling`` .. ``physics`` once per (task family, morphology) batch):

    planning    total = stances to plan (cave x family x task x planner); advance 1 per stance
    compiling   total = None; detail names the batch and its programs (sample, geometry, tensions)
    evaluating  total = every trial record of the cell; advance n per chunk of trials. The stage is
                entered again after each batch's compile: its count carries on, so the advances of
                all its entries add up to ``total``
    refining    total = trials re-checked in float64 in this batch (0: nothing to re-check)
    physics     total = trials simulated in this batch
    done        total = None; the cell's records are complete

A renderer keeps the evaluating count across re-entries (every other stage counts from 0 at each
entry) and starts afresh at ``planning`` and at the first stage after ``done`` (see ``StageLog``).

A run of many cells (``rbmc.mc.run.run``) enters ``planning`` once, its total the stances of
every cell, planned in a process pool; as soon as some cells are planned it evaluates them as one
batch, ``compiling`` .. ``done`` as above, the ``evaluating`` total being the trials of the
batch's cells, while the pool plans the rest (the stances finished then are not shown). ``compiling`` is entered only when a stage program must be compiled or loaded
(programs are kept for the life of the process); the ``evaluating`` detail that follows says how
each program was obtained ("compiled 7.5 s", "loaded 0.3 s", "reused").
"""

from __future__ import annotations

import time
from typing import Callable, Protocol, runtime_checkable

STAGES = ("planning", "compiling", "evaluating", "refining", "physics", "done")


@runtime_checkable
class Progress(Protocol):
    """Receiver of progress events. ``stage(name, total, detail)`` starts (or re-enters) a stage of
    ``total`` units (None: not counted); ``advance(n)`` adds n finished units to the current stage."""

    def stage(self, name: str, total: int | None = None, detail: str = "") -> None: ...

    def advance(self, n: int = 1) -> None: ...


class NullProgress:
    """Ignores every event."""

    def stage(self, name: str, total: int | None = None, detail: str = "") -> None:
        pass

    def advance(self, n: int = 1) -> None:
        pass


class _Advance:
    """Adapts a plain ``callback(n)`` (the evaluator's former progress argument) to ``Progress``:
    only the evaluating stage's advances reach it."""

    def __init__(self, callback: Callable[[int], None]):
        self.callback, self.current = callback, None

    def stage(self, name: str, total: int | None = None, detail: str = "") -> None:
        self.current = name

    def advance(self, n: int = 1) -> None:
        if self.current == "evaluating":
            self.callback(n)


def as_progress(progress) -> Progress:
    """None / False -> NullProgress; a Progress -> itself; a callable -> called with each chunk's trials."""
    if not progress:
        return NullProgress()
    if isinstance(progress, Progress):
        return progress
    if callable(progress):
        return _Advance(progress)
    raise TypeError(f"progress: expected a Progress, a callable or None, got {type(progress).__name__}")


class StageLog:
    """One line per stage change through ``log`` (no carriage returns: fit for log files and pipes),
    e.g. ``cell-0000 evaluating 40000/80000 trials, 1.2e3 trials/s, ETA 33 s``. Advances are
    counted silently; the line of a stage says the counts reached when it is entered."""

    def __init__(self, log: Callable[[str], None], prefix: str = "", clock: Callable[[], float] = time.monotonic):
        self.log, self.prefix, self.clock = log, prefix, clock
        self._reset()

    def _reset(self) -> None:
        self.current: str | None = None
        self.done: dict[str, int] = {}
        self.totals: dict[str, int | None] = {}
        self.busy_s = 0.0  # time spent evaluating (the trials/s denominator)
        self.since = self.started = self.clock()

    def stage(self, name: str, total: int | None = None, detail: str = "") -> None:
        if name == "planning" or self.current == "done":  # a run's or a batch's first stage: counts start afresh
            self._reset()
        now = self.clock()
        if self.current == "evaluating":
            self.busy_s += now - self.since
        self.current, self.since = name, now
        self.totals[name] = total
        self.done[name] = self.done.get(name, 0) if name == "evaluating" else 0
        self.log(" ".join(x for x in (self.prefix, name, self._counts(name), detail) if x))

    def advance(self, n: int = 1) -> None:
        if self.current is not None:
            self.done[self.current] += n

    def _counts(self, name: str) -> str:
        total = self.totals.get(name)
        if name == "done":
            trials = self.done.get("evaluating", 0)
            return f"{trials} trials in {self.clock() - self.started:.1f} s" if trials else ""
        if total is None:
            return ""
        unit = {"planning": "stances", "physics": "rollouts"}.get(name, "trials")
        text = f"{self.done[name]}/{total} {unit}"
        if name == "evaluating" and self.done[name] and self.busy_s > 0:
            rate = self.done[name] / self.busy_s
            text += f", {rate:.3g} trials/s, ETA {(total - self.done[name]) / rate:.0f} s (evaluating only)"
        return text
