"""The optional physics rollout file of a cell, ``cells/<cell>/rollouts.npz``, and the choice of
representative rollouts (best, median, worst) that the dashboard animates.

Format (numpy ``.npz``; R rollouts, T time samples, n booms). The physics stage writes it (use
``write_rollouts``); the dashboard only reads it:

    time                 (T,)        float   s from the rollout start, increasing
    position             (R, T, 3)   float   body position, world frame, m
    quat                 (R, T, 4)   float   body orientation, WXYZ, body -> world
    sites                (R, n, 3)   float   the grasp site of each boom, world frame, m
    attachments          (n, 3)      float   boom attachment points, body frame, m
    detach_time          (R, n)      float   s when the boom's grasp failed; +inf if it held
    planner, morphology, family, cave, task, trial
                         (R,)        int     codes as in records.parquet (labels: rbmc.labels)
    outcome              (R,)        int     rbmc.vocab.PhysicsOutcome (held 0, recovered 1,
                                             unsettled 2, lost 3)
    peak_position_error  (R,)        float   m; ranks the rollouts of a group (best = smallest)

Any number of rollouts may be stored; the dashboard shows at most three per (planner,
morphology, family) group and at most ``max_frames`` time samples of each.
"""

from __future__ import annotations

import os

import numpy as np

from rbmc.errors import InputError

FILENAME = "rollouts.npz"
INT_FIELDS = ("planner", "morphology", "family", "cave", "task", "trial", "outcome")
FLOAT_FIELDS = ("time", "position", "quat", "sites", "attachments", "detach_time", "peak_position_error")


def write_rollouts(path: str, **fields) -> None:
    """Validate ``fields`` (see the module docstring) and write them to ``path`` (.npz)."""
    data = validate({k: np.asarray(v) for k, v in fields.items()}, source="write_rollouts")
    np.savez_compressed(path, **data)


def load_rollouts(cell_dir: str) -> dict[str, np.ndarray] | None:
    """The validated rollouts of a cell, or None when the cell has no rollouts.npz."""
    path = os.path.join(cell_dir, FILENAME)
    if not os.path.exists(path):
        return None
    with np.load(path) as f:
        return validate({k: f[k] for k in f.files}, source=path)


def validate(d: dict[str, np.ndarray], source: str = "rollouts") -> dict[str, np.ndarray]:
    missing = [k for k in INT_FIELDS + FLOAT_FIELDS if k not in d]
    if missing:
        raise InputError(f"{source}: missing fields {missing}")
    time = np.asarray(d["time"], float)
    if time.ndim != 1 or time.size < 1 or np.any(np.diff(time) <= 0) or not np.all(np.isfinite(time)):
        raise InputError(f"{source}: time must be a finite increasing (T,) array, got shape {time.shape}")
    T = time.size
    pos = np.asarray(d["position"], float)
    if pos.ndim != 3 or pos.shape[1:] != (T, 3):
        raise InputError(f"{source}: position must be (R, {T}, 3), got {pos.shape}")
    R = pos.shape[0]
    att = np.asarray(d["attachments"], float)
    if att.ndim != 2 or att.shape[1] != 3:
        raise InputError(f"{source}: attachments must be (n_booms, 3), got {att.shape}")
    n = att.shape[0]
    shapes = {"quat": (R, T, 4), "sites": (R, n, 3), "detach_time": (R, n), "peak_position_error": (R,)}
    out = {"time": time, "position": pos, "attachments": att}
    for k, shape in shapes.items():
        v = np.asarray(d[k], float)
        if v.shape != shape:
            raise InputError(f"{source}: {k} must have shape {shape}, got {v.shape}")
        out[k] = v
    q = out["quat"]
    norm = np.linalg.norm(q, axis=-1, keepdims=True)
    if np.any(~np.isfinite(norm)) or np.any(norm < 1e-9):
        raise InputError(f"{source}: quat must hold finite non-zero quaternions")
    out["quat"] = q / norm
    for k in INT_FIELDS:
        v = np.asarray(d[k])
        if v.shape != (R,) or not np.issubdtype(v.dtype, np.integer):
            raise InputError(f"{source}: {k} must be an integer (R,) = ({R},) array, got {v.dtype} {v.shape}")
        out[k] = v.astype(np.int64)
    if np.any((out["outcome"] < 0) | (out["outcome"] > 3)):
        raise InputError(f"{source}: outcome codes must lie in [0, 3]")
    return out


def representatives(r: dict[str, np.ndarray]) -> list[tuple[tuple[int, int, int], str, int]]:
    """((planner, morphology, family) codes, rank name, rollout index) for the best, median and
    worst rollout of every group by peak_position_error (fewer when a group has fewer rollouts)."""
    out = []
    keys = np.stack([r["planner"], r["morphology"], r["family"]], 1)
    for key in sorted({tuple(int(x) for x in k) for k in keys}):
        idx = np.flatnonzero(np.all(keys == np.array(key), axis=1))
        err = np.where(np.isfinite(r["peak_position_error"][idx]), r["peak_position_error"][idx], np.inf)
        order = idx[np.lexsort((idx, err))]  # stable: ties broken by index
        picks = {"best": order[0], "median": order[(order.size - 1) // 2], "worst": order[-1]}
        seen = set()
        for name in ("best", "median", "worst"):
            i = int(picks[name])
            if i not in seen:
                seen.add(i)
                out.append((key, name, i))
    return out


def frames(time: np.ndarray, max_frames: int) -> np.ndarray:
    """Indices of at most max_frames time samples, first and last included."""
    if time.size <= max_frames:
        return np.arange(time.size)
    return np.unique(np.round(np.linspace(0, time.size - 1, max_frames)).astype(int))
