"""rbmc: batched Monte-Carlo evaluation of stance and tension plans for ReachBot-style robots.

``import rbmc`` is light (the command line imports it to answer ``--help`` at once); the names
below are imported on first use, e.g. ``rbmc.Cave`` or ``from rbmc import Robot`` pulls in
rbmc.models (numpy, scipy and JAX). No solver, GUI or Rerun import happens until a planner, the
dashboard or a command asks for it.
"""

__version__ = "0.3.0"

_LAZY = {name: "rbmc.models" for name in ("Cave", "Morphology", "Robot", "Task", "TaskFamily", "hold_task",
                                          "pick_and_place_task", "sample_cave")}
__all__ = ["__version__", *_LAZY]


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'rbmc' has no attribute {name!r}")


def __dir__():
    return sorted([*globals(), *_LAZY])
