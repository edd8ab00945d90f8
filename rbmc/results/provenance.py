"""Provenance of a result: which rbmc, which source commit, which machine and devices made it.

Every JSON written under ``results/`` carries ``{"provenance": provenance()}`` so that
``tests/test_results_fresh.py`` can tell a current result from one made by older code.
"""

from __future__ import annotations

import os
import platform
import subprocess
import sys
from datetime import datetime, timezone

import rbmc

#: Set these where the source tree is a copy without ``.git`` (a GPU host given a copy of the
#: working tree): RBMC_GIT_COMMIT=<sha of the copied tree>, RBMC_GIT_DIRTY=0|1.
COMMIT_ENV = "RBMC_GIT_COMMIT"
DIRTY_ENV = "RBMC_GIT_DIRTY"


def _git(root: str, *args: str) -> str | None:
    try:
        out = subprocess.run(["git", "-C", root, *args], capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() if out.returncode == 0 else None


def source_commit() -> tuple[str | None, bool | None]:
    """(commit, dirty) of the tree the imported rbmc comes from.

    commit is the value of ``RBMC_GIT_COMMIT`` where it is set (the runner's statement about a
    copied tree: a GPU host's copy can carry a ``.git`` of another commit than the files it holds),
    else the full sha of HEAD when ``rbmc/`` is a package inside a git checkout (not merely
    inside some enclosing repository, as a site-packages install could be), else None. dirty is
    ``RBMC_GIT_DIRTY`` with the first, True when tracked files outside ``results/`` have
    uncommitted changes with the second (a results file rewritten by an earlier script does not
    count), None when unknown.
    """
    if os.environ.get(COMMIT_ENV):
        return os.environ[COMMIT_ENV], {"0": False, "1": True}.get(os.environ.get(DIRTY_ENV, ""))
    pkg = os.path.dirname(os.path.abspath(rbmc.__file__))
    root = os.path.dirname(pkg)
    top = _git(root, "rev-parse", "--show-toplevel")
    if top and os.path.realpath(top) == os.path.realpath(root):
        commit = _git(root, "rev-parse", "HEAD")
        status = _git(root, "status", "--porcelain", "--untracked-files=no", "--", ".", ":(exclude)results")
        if commit:
            return commit, (bool(status) if status is not None else None)
    return None, None


def _devices() -> list[dict]:
    import jax

    return [{"platform": d.platform, "kind": d.device_kind, "id": d.id} for d in jax.devices()]


def provenance(devices: bool = True) -> dict:
    """What made a result: ``{"rbmc", "commit", "dirty", "python", "jax", "machine",
    "load_average", "devices", "time_utc"}``.

    machine is ``{"platform", "cpu_count"}``; load_average the 1/5/15-minute load when the result
    was written (None where the OS has none); devices the JAX devices (platform, kind, id), or
    None with ``devices=False`` (for scripts that never start JAX).
    """
    import jax

    commit, dirty = source_commit()
    try:
        load = [round(x, 2) for x in os.getloadavg()]
    except OSError:
        load = None
    return {
        "rbmc": rbmc.__version__,
        "commit": commit,
        "dirty": dirty,
        "python": sys.version.split()[0],
        "jax": jax.__version__,
        "machine": {"platform": platform.platform(), "cpu_count": os.cpu_count()},
        "load_average": load,
        "devices": _devices() if devices else None,
        "time_utc": datetime.now(timezone.utc).isoformat(timespec="seconds"),
    }
