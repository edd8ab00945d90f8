"""Quiet import of MuJoCo and MJX.

``mujoco.mjx`` tries to import its optional warp backend and, when warp-lang is absent, prints
"Failed to import warp ..." to stdout; that would pollute CLI output (e.g. JSON on stdout), so the
import runs with stdout captured. Everything else in rbmc.sim imports mjx from here.
"""

from __future__ import annotations

import contextlib
import io

import mujoco as mujoco

with contextlib.redirect_stdout(io.StringIO()):
    from mujoco import mjx as mjx

__all__ = ["mujoco", "mjx"]
