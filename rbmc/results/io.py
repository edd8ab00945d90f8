"""Atomic file writes (temp file in the same folder + os.replace) and the records format."""

from __future__ import annotations

import json
import os
import tempfile
from typing import Any

import numpy as np

RESULTS_FORMAT = 1  # bump when the on-disk layout changes


def _atomic(path: str, write) -> None:
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".tmp-", dir=folder)
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def write_bytes(path: str, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (the folder is created if needed)."""
    _atomic(path, lambda f: f.write(data))


def _jsonable(x: Any):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, (np.floating, float)):
        v = float(x)
        return v if np.isfinite(v) else None  # JSON has no Inf/NaN; None means "undefined"
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x


def write_json(path: str, data: Any) -> None:
    text = json.dumps(_jsonable(data), indent=1, sort_keys=False, allow_nan=False) + "\n"
    _atomic(path, lambda f: f.write(text.encode()))


def read_json(path: str) -> Any:
    with open(path) as f:
        return json.load(f)


def write_parquet(path: str, columns: dict[str, np.ndarray], metadata: dict[str, str] | None = None) -> None:
    """Write per-trial columns (1-D arrays, or 2-D arrays stored as fixed-size lists)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    arrays, names = [], []
    for name, col in columns.items():
        col = np.asarray(col)
        if col.ndim == 2:
            flat = pa.array(col.reshape(-1))
            arrays.append(pa.FixedSizeListArray.from_arrays(flat, col.shape[1]))
        else:
            arrays.append(pa.array(col))
        names.append(name)
    table = pa.Table.from_arrays(arrays, names=names)
    if metadata:
        table = table.replace_schema_metadata({**(table.schema.metadata or {}), **metadata})
    _atomic(path, lambda f: pq.write_table(table, f, compression="zstd"))


def read_parquet(path: str) -> dict[str, np.ndarray]:
    import pyarrow.parquet as pq

    table = pq.read_table(path)
    out = {}
    for name in table.column_names:
        col = table.column(name).combine_chunks()
        if hasattr(col.type, "list_size"):
            out[name] = col.flatten().to_numpy(zero_copy_only=False).reshape(len(col), col.type.list_size)
        else:
            out[name] = col.to_numpy(zero_copy_only=False)
    return out
