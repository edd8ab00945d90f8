"""``rbmc dashboard RUN_DIR [RUN_DIR ...] [--out FILE.rrd] [--names A,B] [--serve]``: build the Rerun
dashboard of a run, or of several runs side by side (named variants, e.g. the Fig. 7 variants)."""

from __future__ import annotations

import os
import sys

INSTALL_HINT = 'rbmc dashboard: needs the dash extra (rerun-sdk), which is not installed: pip install "rbmc[dash]"'

from rbmc.errors import InputError


def add_parser(sub) -> None:
    p = sub.add_parser("dashboard", help="build the Rerun robustness dashboard (.rrd) of a run, or of several side by side",
                       description="Build the Rerun robustness dashboard of a run or sweep directory; with several "
                                   "directories, each is a named variant and their failure breakdowns sit side by side.")
    p.add_argument("run_dir", nargs="+", help="run directory written by `rbmc run` (a sweep's, or one cell's); "
                                             "several: variants shown side by side (then --out is required)")
    p.add_argument("--out", help="output .rrd (default: RUN_DIR/dashboard.rrd; required with several run directories)")
    p.add_argument("--names", help="comma-separated variant names, one per run directory (default: directory names)")
    p.add_argument("--tab", default="Failures", help="tab the viewer opens on: Failures, Sweep, Caves, Distributions, "
                                                     "Rollouts, or Robust (runs with both the optimal and the robust "
                                                     "planner; default Failures)")
    p.add_argument("--serve", action="store_true", help="serve it to the web viewer on 127.0.0.1 until Ctrl-C")
    p.add_argument("--web-port", type=int, help="web viewer HTTP port with --serve (default: a free port)")
    p.add_argument("--grpc-port", type=int, help="recording gRPC port with --serve (default: a free port)")
    p.add_argument("--max-caves", type=int, default=4, help="3D caves shown per cell (first 4 cells; default 4)")
    p.set_defaults(func=run)


def rerun_available() -> bool:
    """True when rerun-sdk imports (the dash extra is installed)."""
    try:
        import rerun  # noqa: F401
    except ImportError:  # ModuleNotFoundError, or sys.modules["rerun"] = None
        return False
    return True


def run(args) -> int:
    if args.out is not None and not args.out.endswith(".rrd"):
        raise InputError(f"--out: must name a .rrd file, got {args.out!r}")
    if not rerun_available():
        print(INSTALL_HINT, file=sys.stderr)
        return 1
    from rbmc.dash import build_dashboard
    from rbmc.mc.programs import enable_compilation_cache

    enable_compilation_cache()  # process-wide JAX state, set here: replayed rollouts compile MJX programs

    dirs = args.run_dir[0] if len(args.run_dir) == 1 else list(args.run_dir)
    names = None if args.names is None else [n.strip() for n in args.names.split(",")]
    if names is not None and len(names) != len(args.run_dir):
        raise InputError(f"--names: {len(names)} names for {len(args.run_dir)} run directories")
    if len(args.run_dir) > 1 and args.out is None:
        raise InputError("--out: required with several run directories (e.g. --out fig7.rrd)")
    path = build_dashboard(dirs, args.out, names=names, active_tab=args.tab, max_caves=args.max_caves)
    size = os.path.getsize(path)
    print(f"dashboard: {path} ({size / 1e6:.2f} MB)  (open with: rerun {path})")
    if args.serve:
        from rbmc.dash import serve_dashboard

        return serve_dashboard(path, web_port=args.web_port, grpc_port=args.grpc_port)
    return 0
