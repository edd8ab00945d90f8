"""Atomic file writes (temp file in the same folder + os.replace), the records format, and the
checksums that seal a finished cell."""

from __future__ import annotations

import hashlib
import json
import os
import tempfile
from typing import Any

import numpy as np

from rbmc.errors import InputError


#: Bump when the on-disk layout changes. 2: the run-directory marker (.rbmc-run), the lock file
#: (.rbmc-lock) and each cell's checksums.json (sha256 of its files, written last).
RESULTS_FORMAT = 2

#: The file that seals a finished cell: the sha256 of every other file of the cell, written last.
SEAL = "checksums.json"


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


def sha256_file(path: str) -> str:
    """Hex sha256 of the file's bytes (read in 1 MiB blocks)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def seal_cell(cell_dir: str, cell: str, digest: str, names: list[str]) -> dict:
    """Write ``cell_dir/checksums.json`` (atomically, last): the cell's name, its config hash and
    the sha256 of each of ``names`` (files of the cell). Returns what was written."""
    seal = {"format": RESULTS_FORMAT, "cell": cell, "hash": digest,
            "files": {n: sha256_file(os.path.join(cell_dir, n)) for n in sorted(names)}}
    write_json(os.path.join(cell_dir, SEAL), seal)
    return seal


def seal_problem(cell_dir: str, names: tuple[str, ...] | list[str] | None = None, *, cell: str | None = None,
                 digest: str | None = None) -> str | None:
    """Why the files ``names`` (None: every file the seal lists) of a sealed cell cannot be
    trusted, or None when they can: the seal (checksums.json) is missing, unreadable, of another
    format, cell or config hash (``cell`` and ``digest`` when given), does not list a file, or a
    file's sha256 differs (damaged, hand-edited, or another cell's)."""
    path = os.path.join(cell_dir, SEAL)
    try:
        seal = read_json(path)
    except FileNotFoundError:
        return f"{path}: missing (the cell did not finish)"
    except (OSError, ValueError, RecursionError) as e:
        return f"{path}: unreadable ({type(e).__name__})"
    if not isinstance(seal, dict) or not isinstance(seal.get("files"), dict):
        return f"{path}: not a checksums file"
    if seal.get("format") != RESULTS_FORMAT:
        return f"{path}: format {seal.get('format')!r}, this rbmc reads format {RESULTS_FORMAT}"
    if cell is not None and seal.get("cell") != cell:
        return f"{path}: seals cell {seal.get('cell')!r}, not {cell!r}"
    if digest is not None and seal.get("hash") != digest:
        return f"{path}: of another config (hash {seal.get('hash')!r})"
    for name in seal["files"] if names is None else names:
        want = seal["files"].get(name)
        file = os.path.join(cell_dir, name)
        if want is None:
            return f"{path}: lists no checksum for {name}"
        try:
            got = sha256_file(file)
        except OSError as e:
            return f"{file}: unreadable ({type(e).__name__})"
        if got != want:
            return (f"{file}: sha256 {got[:12]}... differs from {want[:12]}... in {SEAL} "
                    "(damaged, edited or another cell's)")
    return None


def verify_cell_files(cell_dir: str, names: tuple[str, ...] | list[str] | None = None) -> None:
    """Raise ValueError (one line naming the file) unless ``names`` (None: every file the seal
    lists) match the cell's seal."""
    problem = seal_problem(cell_dir, names)
    if problem is not None:
        raise InputError(f"{problem}; re-run the same `rbmc run` command to redo the cell")
