"""The planner's time budget: one ``Deadline`` per ``plan_stance`` call, consulted by every phase.

``time_limit`` bounds the planning wall time (site qualities, pruning, the local search, the
branch-and-bound or the MILP solve): each phase asks ``expired(phase)`` at its natural steps (a
local-search step, a branch-and-bound expansion level, a batch of leaves) and stops there, so the
overshoot is at most one such step (well under a second up to 500 sites). What it does not bound:
the final scoring of the returned stance by ``rbmc.wrench.stance_metric`` (``score_time_s`` in
the plan's details; a JAX compile the first time per shape) and, for the MILP planners, the cvxpy
build of the problem, which cannot be interrupted (the solver gets the time left after it).

The clock is injectable (``clock``: a callable returning seconds), so tests drive the budget
deterministically instead of timing anything.
"""

from __future__ import annotations

import collections
import time
from typing import Callable


class TimeUp(Exception):
    """Raised inside a phase to unwind to the place that records a time-limited result."""


class Deadline:
    """A wall-clock budget of ``seconds`` measured by ``clock`` from construction.

    ``checks``: how many times each phase consulted it; ``stopped_in``: the first phase that found
    it expired (None while not expired)."""

    def __init__(self, seconds: float, clock: Callable[[], float] | None = None):
        self.seconds = float(seconds)
        self.clock = clock or time.perf_counter
        self.start = self.clock()
        self.checks: collections.Counter = collections.Counter()
        self.stopped_in: str | None = None

    def elapsed(self) -> float:
        return self.clock() - self.start

    def remaining(self, phase: str) -> float:
        """Seconds left (>= 0), counted as a consultation of ``phase``."""
        self.checks[phase] += 1
        left = self.seconds - self.elapsed()
        if left <= 0 and self.stopped_in is None:
            self.stopped_in = phase
        return max(left, 0.0)

    def expired(self, phase: str) -> bool:
        return self.remaining(phase) <= 0.0

    def check(self, phase: str) -> None:
        """Raise TimeUp if expired."""
        if self.expired(phase):
            raise TimeUp(phase)

    def report(self) -> dict:
        """JSON-ready record for the plan's details."""
        return {"limit_s": self.seconds, "checks": dict(self.checks), "stopped_in": self.stopped_in}


def unlimited() -> Deadline:
    """A deadline that never expires (for direct calls of a phase without a budget)."""
    return Deadline(float("inf"))
