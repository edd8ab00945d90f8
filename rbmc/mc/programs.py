"""Compiled stage programs, kept for the life of the process and accounted for.

A stage (sampling, geometry, tensions) is compiled ahead of time once per *signature*: its name,
its static arguments (a morphology, a boom count, a dtype) and the shapes, dtypes and shardings of
its array arguments. Every value that varies between sweep cells is an array argument
(``rbmc.mc.kernels``), so a sweep over any continuous parameter compiles each stage once, and a
second process finds the programs in JAX's persistent compilation cache.

Each ``get`` says where its program came from, so that timings.json and the progress output can
tell compiling from loading:
    "compiled"  traced, lowered and compiled by XLA in this call;
    "loaded"    traced and lowered here, the executable read from the persistent cache;
    "reused"    compiled earlier in this process (no work).
The persistent cache's hits are counted through ``jax.monitoring`` (the events JAX records on
every cache read), not guessed from the duration.
"""

from __future__ import annotations

import collections
import dataclasses
import os
import threading
import time
from typing import Any, Callable

import jax

from rbmc.precision import matmul_scope

HITS = "/jax/compilation_cache/cache_hits"
REQUESTS = "/jax/compilation_cache/compile_requests_use_cache"


class _CacheEvents:
    """Process-wide counts of JAX's persistent-cache events (one listener, registered once)."""

    def __init__(self):
        self.counts = {HITS: 0, REQUESTS: 0}
        self._lock = threading.Lock()
        jax.monitoring.register_event_listener(self._on_event)

    def _on_event(self, event: str, **kwargs) -> None:
        if event in self.counts:
            with self._lock:
                self.counts[event] += 1

    def snapshot(self) -> tuple[int, int]:
        with self._lock:
            return self.counts[HITS], self.counts[REQUESTS]


_events: _CacheEvents | None = None


def cache_events() -> _CacheEvents:
    global _events
    if _events is None:
        _events = _CacheEvents()
    return _events


def persistent_cache_counts() -> dict[str, int]:
    """XLA compilations of this process so far that consulted the persistent cache: "requests",
    "hits" (read from disk) and "misses" (compiled by XLA, then written)."""
    hits, requests = cache_events().snapshot()
    return {"requests": requests, "hits": hits, "misses": requests - hits}


@dataclasses.dataclass
class ProgramEvent:
    """How one stage program was obtained: name, source ("compiled", "loaded" or "reused"),
    seconds spent (trace + lower + compile or cache read; 0 when reused)."""

    name: str
    source: str
    seconds: float


class ProgramCache:
    """Stage programs compiled ahead of time, by signature (see the module docstring).

    Holds at most ``max_programs`` programs: the least recently used one is dropped when a new one
    would exceed it (a long-lived process that evaluates many shapes, e.g. a notebook sweeping
    chunk sizes, does not keep every executable alive). A dropped program is compiled again (or
    loaded from the persistent cache) if its signature comes back."""

    def __init__(self, max_programs: int = 256):
        self._programs: collections.OrderedDict[Any, Any] = collections.OrderedDict()
        self._lock = threading.Lock()
        self.max_programs = int(max_programs)

    def __len__(self) -> int:
        return len(self._programs)

    def clear(self) -> None:
        with self._lock:
            self._programs.clear()

    @staticmethod
    def _key(name, fn, static, args):
        # x64 is part of the signature: the same avals trace to other programs with it on or off
        return (name, fn, static, bool(jax.config.jax_enable_x64), jax.tree_util.tree_structure(args),
                tuple(_aval(x) for x in jax.tree_util.tree_leaves(args)))

    def has(self, name: str, fn: Callable, static: tuple, args: tuple) -> bool:
        """Whether ``get`` would reuse a program compiled earlier in this process."""
        with self._lock:
            return self._key(name, fn, static, args) in self._programs

    def get(self, name: str, fn: Callable, static: tuple, args: tuple) -> tuple[Any, ProgramEvent]:
        """The compiled ``jax.jit(fn)`` for ``fn(*static, *args)``: ``static`` are hashable
        trace-time arguments, ``args`` pytrees of arrays. Returns (compiled, event)."""
        key = self._key(name, fn, static, args)
        with self._lock:
            program = self._programs.get(key)
            if program is not None:
                self._programs.move_to_end(key)
        if program is not None:
            return program, ProgramEvent(name, "reused", 0.0)
        events = cache_events()
        hits0, _ = events.snapshot()
        t = time.perf_counter()
        jitted = jax.jit(lambda *a: fn(*static, *a))
        with matmul_scope():  # true float32 products on every device (rbmc.precision)
            program = jitted.lower(*args).compile()
        seconds = time.perf_counter() - t
        hits1, _ = events.snapshot()
        with self._lock:
            self._programs[key] = program
            while len(self._programs) > self.max_programs:
                self._programs.popitem(last=False)
        return program, ProgramEvent(name, "loaded" if hits1 > hits0 else "compiled", seconds)


def _aval(x) -> tuple:
    sharding = getattr(x, "sharding", None)
    return (tuple(x.shape), str(x.dtype), None if sharding is None else repr(sharding))


#: The process's stage programs (rbmc.mc.evaluator uses this one).
PROGRAMS = ProgramCache()


def enable_compilation_cache() -> str | None:
    """Keep compiled XLA programs on disk (JAX's persistent cache) so that a second process skips
    compilation: every program is written, however quick its compile (a program that is not
    written would be compiled again by the next process). RBMC_JAX_CACHE overrides the folder
    (default ~/.cache/rbmc/jax); RBMC_JAX_CACHE=off disables it. Process-wide JAX state: called
    by the entry points (the CLI, Ray workers, the experiments' scripts), never by the library's
    functions. Returns the folder."""
    folder = os.environ.get("RBMC_JAX_CACHE", os.path.join(os.path.expanduser("~"), ".cache", "rbmc", "jax"))
    if folder.lower() in ("", "off", "0", "none"):
        return None
    if jax.config.jax_compilation_cache_dir is None:
        jax.config.update("jax_compilation_cache_dir", folder)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    cache_events()
    return jax.config.jax_compilation_cache_dir
