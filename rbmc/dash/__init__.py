"""Robustness dashboards in Rerun, built from a run directory's results (never during evaluation).

``build_dashboard(run_dir, out=None) -> path`` writes ``run_dir/dashboard.rrd`` (open it with
``rerun FILE.rrd``); ``serve_dashboard(path)`` serves it to the web viewer on localhost. Only this
package imports rerun, and only when one of these functions runs: ``import rbmc.dash`` is cheap
and the evaluator never needs the viewer. The entity layout is documented in rbmc.dash.build, the
optional physics rollout file in rbmc.dash.rollouts, the Robust tab (runs with both the optimal and the
robust planner: the two side by side) in rbmc.dash.robust_view.
"""

from __future__ import annotations


def build_dashboard(run_dir, out: str | None = None, **options) -> str:
    """Build the Rerun recording (with blueprint) of a run or sweep directory, or of a list of them
    (named variants side by side; ``out`` required); return the .rrd path.

    options: names (variant names), active_tab ("Failures"; rbmc.dash.build.ALL_TABS), replay (True: replayed rollouts for
    physics runs without rollouts.npz), max_caves (4: caves shown per cell, first 4 cells), max_frames (240: time samples per
    rollout), max_samples (2000: trials in the scatter sample), bins (40: histogram bins).
    """
    from rbmc.dash.build import build

    return build(run_dir, out, **options)


def serve_dashboard(path: str, **options):
    """Serve a .rrd to the web viewer on 127.0.0.1 (see rbmc.dash.serve.serve)."""
    from rbmc.dash.serve import serve

    return serve(path, **options)
