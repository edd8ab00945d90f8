"""On-disk cache of stance plans keyed by a content hash of everything that determines them.

An entry ``stance-<key>.json`` is ``{"key": key, "sha256": sha256 of the plan's canonical JSON,
"plan": StancePlan.to_dict()}``. ``load`` returns the plan only when the file parses, names its own
key and matches its checksum; anything else (random bytes, ``{}``, a truncated or hand-edited file)
raises ``BadEntry`` so the caller re-plans and overwrites it. The caller also validates the plan
as an input (``rbmc.plan.stance.api``): a well-formed entry is still only trusted if it is a
possible plan for the problem.
"""

from __future__ import annotations

import hashlib
import json
import os
import tempfile

import numpy as np

#: Bump when a change to the planners can change a plan for the same inputs, or the entry format
#: changes. 5: the exact search extends 256 items per expansion (eedcfe9), which breaks some ties
#: between equal-metric stances the other way (the seed-0 Fig. 6 optimum; unit-quality Fig. 7), so
#: a stance-4 entry may hold the other optimum of a tie (4: entries carry their key and a sha256
#: of the plan; 3: batched level-by-level search with three cut subsets, ties may resolve differently).
CODE_VERSION = "stance-5"


class BadEntry(ValueError):
    """A cache entry that exists but cannot be trusted; the message says why."""


def _canon(obj):
    if isinstance(obj, np.ndarray):
        return {"shape": list(obj.shape), "data": np.round(np.asarray(obj, float), 12).ravel().tolist()}
    if isinstance(obj, (list, tuple)):
        return [_canon(o) for o in obj]
    if isinstance(obj, dict):
        return {str(k): _canon(v) for k, v in sorted(obj.items())}
    if isinstance(obj, (np.floating, float)):
        return round(float(obj), 12)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if hasattr(obj, "value") and not isinstance(obj, (str, bytes)):  # enums
        return obj.value
    return obj


def content_key(**parts) -> str:
    """sha256 of a canonical JSON rendering of ``parts`` (arrays rounded to 12 digits)."""
    blob = json.dumps(_canon({"code": CODE_VERSION, **parts}), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()


def _checksum(plan: dict) -> str:
    return hashlib.sha256(json.dumps(plan, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def entry_path(cache_dir, key: str) -> str:
    return os.path.join(os.fspath(cache_dir), f"stance-{key}.json")


def load(cache_dir, key: str) -> dict | None:
    """The cached plan dict of ``key``; None when there is no entry. Raises BadEntry (message:
    the path and why) for an entry that does not parse, is not of this format, names another key
    or fails its checksum."""
    path = entry_path(cache_dir, key)
    try:
        with open(path, "rb") as f:
            raw = f.read()
    except FileNotFoundError:
        return None
    except OSError as e:
        raise BadEntry(f"{path}: unreadable ({type(e).__name__})") from None
    try:
        entry = json.loads(raw.decode("utf-8"))
    except (ValueError, RecursionError):  # UnicodeDecodeError and JSONDecodeError are ValueErrors
        raise BadEntry(f"{path}: not JSON") from None
    if not isinstance(entry, dict) or not isinstance(entry.get("plan"), dict) or "sha256" not in entry:
        raise BadEntry(f"{path}: not a stance-cache entry of {CODE_VERSION}")
    if entry.get("key") != key:
        raise BadEntry(f"{path}: holds the entry of another key")
    if entry["sha256"] != _checksum(entry["plan"]):
        raise BadEntry(f"{path}: checksum mismatch (damaged or edited)")
    return entry["plan"]


def store(cache_dir, key: str, record: dict) -> None:
    """Write the entry of ``key`` (the plan dict ``record`` with its checksum). Atomic: a temp
    file in the same folder, then os.replace (which also replaces a bad entry)."""
    cache_dir = os.fspath(cache_dir)
    os.makedirs(cache_dir, exist_ok=True)
    record = json.loads(json.dumps(record))  # as load will see it (str keys, lists), so the checksum matches
    entry = {"key": key, "sha256": _checksum(record), "plan": record}
    fd, tmp = tempfile.mkstemp(dir=cache_dir, prefix=".stance-", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as f:
            json.dump(entry, f)
        os.replace(tmp, entry_path(cache_dir, key))
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def discard(cache_dir, key: str) -> None:
    """Remove the entry of ``key`` if there is one."""
    try:
        os.unlink(entry_path(cache_dir, key))
    except FileNotFoundError:
        pass
