"""On-disk cache of stance plans keyed by a content hash of everything that determines them."""

from __future__ import annotations

import hashlib
import json
import os
import tempfile

import numpy as np

#: Bump when a change to the planners can change a plan for the same inputs.
CODE_VERSION = "stance-3"  # 3: batched level-by-level search with three cut subsets (ties may resolve differently)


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


def load(cache_dir, key: str) -> dict | None:
    path = os.path.join(os.fspath(cache_dir), f"stance-{key}.json")
    try:
        with open(path) as f:
            return json.load(f)
    except (FileNotFoundError, json.JSONDecodeError):
        return None


def store(cache_dir, key: str, record: dict) -> None:
    """Atomic write: a temp file in the same folder, then os.replace."""
    cache_dir = os.fspath(cache_dir)
    os.makedirs(cache_dir, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=cache_dir, prefix=".stance-", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as f:
            json.dump(record, f)
        os.replace(tmp, os.path.join(cache_dir, f"stance-{key}.json"))
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
