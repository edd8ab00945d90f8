"""Claiming a run directory: the marker that says a folder is an rbmc run directory (and of which
config), the advisory lock that keeps a second run out, and ``--overwrite``.

    .rbmc-run   marker, written (atomically) when rbmc creates the run directory: the results
                format and the hash of the resolved config (execution-only keys left out)
    .rbmc-lock  the lock file: ``fcntl.flock`` held by the running ``rbmc run`` (it holds the
                holder's pid and host, for the refusal message). The kernel releases the lock
                when the holder exits in any way (SIGKILL included), so a stale lock file
                never blocks a later run; the file itself stays.

A folder that is neither missing, empty, nor marked is refused before a single byte of it is
touched (``--overwrite`` does not change that). A marked folder of another config (or results
format) is refused unless ``overwrite``; with it, everything but the lock file and the
stance-cache/ is removed first (the cache is keyed by a content hash of every planning input and
its entries are checksummed and validated on load, so it cannot carry another config's answer).
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import socket
from typing import Iterator

from rbmc.errors import InputError
from rbmc.results.io import RESULTS_FORMAT, read_json, write_json

MARKER = ".rbmc-run"
LOCK = ".rbmc-lock"
#: Kept by ``--overwrite``: content-keyed, checksummed, validated on load (see module docstring).
KEPT_ON_OVERWRITE = ("stance-cache",)
#: Built from the results; removed whenever a cell is (re)evaluated, so it never shows other results.
DERIVED = ("dashboard.rrd",)
#: Testing hook: when set to the path of a FIFO, ``claim`` creates ``<path>.held`` once it holds
#: the lock and then blocks reading the FIFO, so a test can hold the lock as long as it wants.
HOLD_ENV = "RBMC_TEST_HOLD_LOCK"


class RunDirLocked(RuntimeError):
    """Another process holds the run directory's lock (``rbmc run`` exits 1: not bad input, the
    same command succeeds once the other run has finished)."""


def _foreign(out: str, entries: list[str]) -> str | None:
    """Why an existing folder without a marker is refused (None: empty, or only rbmc's lock)."""
    rest = [e for e in entries if e not in (LOCK,)]
    if not rest:
        return None
    top = os.path.join(out, "summary.json")
    fmt = None
    if os.path.isfile(top):
        try:
            data = read_json(top)
            fmt = data.get("format") if isinstance(data, dict) else None
        except (OSError, ValueError, RecursionError):
            pass
    if fmt is not None and fmt != RESULTS_FORMAT:
        return (f"output {out!r}: holds results of format {fmt!r} (this rbmc writes format {RESULTS_FORMAT}); "
                "choose another output folder")
    return (f"output {out!r}: not empty and not an rbmc run directory (no {MARKER}); rbmc writes only into a new "
            "or empty folder or its own run directory, so choose another output folder")


def _read_marker(out: str) -> dict | None:
    try:
        data = read_json(os.path.join(out, MARKER))
    except (OSError, ValueError, RecursionError):
        return None
    return data if isinstance(data, dict) else None


def _lock(out: str) -> int:
    """Open and flock the lock file (non-blocking); return its fd. Raises RunDirLocked."""
    import fcntl

    path = os.path.join(out, LOCK)
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        try:
            holder = json.loads(os.pread(fd, 4096, 0) or b"{}")
        except ValueError:
            holder = {}
        os.close(fd)
        who = f"pid {holder.get('pid', '?')} on {holder.get('host', '?')}"
        raise RunDirLocked(f"output {out!r}: in use by another rbmc run ({who}); wait for it to finish or choose "
                           "another output folder") from None
    except BaseException:
        os.close(fd)
        raise
    return fd


def _sign(fd: int) -> None:
    """Write the holder's pid and host into the lock file (for another run's refusal message)."""
    os.ftruncate(fd, 0)
    os.pwrite(fd, json.dumps({"pid": os.getpid(), "host": socket.gethostname()}).encode(), 0)


def _clear(out: str, config_hash: str) -> None:
    """Remove everything in ``out`` but the lock file and KEPT_ON_OVERWRITE. The new marker goes
    first, flagged "clearing": a run killed half-way through clears again when it is resumed."""
    write_json(os.path.join(out, MARKER), {"format": RESULTS_FORMAT, "config_hash": config_hash, "clearing": True})
    for name in sorted(os.listdir(out)):
        if name in (LOCK, MARKER, *KEPT_ON_OVERWRITE):
            continue
        path = os.path.join(out, name)
        if os.path.isdir(path) and not os.path.islink(path):
            shutil.rmtree(path)
        else:
            os.unlink(path)


def remove_derived(out: str) -> None:
    """Remove files built from the results (the dashboard): called before any cell is (re)done."""
    for name in DERIVED:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(os.path.join(out, name))


def _remove_temporaries(out: str) -> None:
    """Temporary files of writes that a killed run never finished (never read; removed under the lock)."""
    for folder, _, files in os.walk(out):
        for name in files:
            if name.startswith(".tmp-") or (name.startswith(".stance-") and name.endswith(".tmp")):
                with contextlib.suppress(FileNotFoundError):
                    os.unlink(os.path.join(folder, name))


@contextlib.contextmanager
def claim(out: str, config_hash: str, *, overwrite: bool = False) -> Iterator[bool]:
    """Hold ``out`` as the run directory of the config with ``config_hash`` for the ``with`` block.

    Yields whether the folder was (re)started empty. Raises ValueError (one line, nothing touched)
    for a non-directory, a foreign folder, or a run of another config or format without
    ``overwrite``; RunDirLocked when another process holds it.
    """
    if os.path.exists(out) and not os.path.isdir(out):
        raise InputError(f"output {out!r}: exists and is not a directory")
    if os.path.isdir(out):
        entries = os.listdir(out)
        if MARKER not in entries:
            why = _foreign(out, entries)
            if why:
                raise InputError(why)
    os.makedirs(out, exist_ok=True)
    fd = _lock(out)
    try:
        marker = _read_marker(out)
        entries = os.listdir(out)
        if marker is None and MARKER not in entries:
            why = _foreign(out, entries)  # again, under the lock: another run may have begun meanwhile
            if why:
                raise InputError(why)
        fresh = marker is None and MARKER not in entries
        if not fresh:
            if marker is None:
                problem = f"its {MARKER} is damaged"
            elif marker.get("format") != RESULTS_FORMAT:
                problem = f"it holds results of format {marker.get('format')!r} (this rbmc writes {RESULTS_FORMAT})"
            elif marker.get("clearing") and marker.get("config_hash") == config_hash:
                problem, overwrite = None, True  # an --overwrite killed while clearing: finish it
            elif marker.get("config_hash") != config_hash:
                problem = (f"it holds the run of another config (config hash {marker.get('config_hash')!r}, "
                           f"this config {config_hash!r})")
            else:
                problem = None
            if problem and not overwrite:
                raise InputError(f"output {out!r}: {problem}; pass --overwrite to replace that run, or choose "
                                 "another output folder")
            if overwrite:
                _clear(out, config_hash)
                fresh = True
        _sign(fd)  # only once claimed: a refused run leaves every byte as it was
        _remove_temporaries(out)
        if fresh:
            write_json(os.path.join(out, MARKER), {"format": RESULTS_FORMAT, "config_hash": config_hash})
        _test_hold()
        yield fresh
    finally:
        os.close(fd)  # releases the flock


def _test_hold() -> None:
    fifo = os.environ.get(HOLD_ENV)
    if not fifo:
        return
    write_json(fifo + ".held", {"pid": os.getpid()})
    with open(fifo) as f:  # blocks until the test opens the FIFO for writing, then until it closes it
        f.read()
