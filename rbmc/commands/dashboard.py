"""``rbmc dashboard RUN_OR_SWEEP_DIR [--out FILE.rrd] [--serve]``: build the Rerun dashboard of a run."""

from __future__ import annotations

import os

from rbmc.errors import InputError


def add_parser(sub) -> None:
    help_ = "build the Rerun dashboard (.rrd) of a run directory (needs rbmc[dash])"
    p = sub.add_parser("dashboard", help=help_, description=help_ + ".")
    p.add_argument("run_dir", help="run directory written by `rbmc run` (a sweep's, or one cell's)")
    p.add_argument("--out", metavar="FILE", help="output .rrd file (default: RUN_DIR/dashboard.rrd)")
    p.add_argument("--serve", action="store_true", help="also serve it to the web viewer on 127.0.0.1 until Ctrl-C")
    p.add_argument("--web-port", type=int, metavar="PORT", help="web viewer HTTP port with --serve (default: a free port)")
    p.add_argument("--grpc-port", type=int, metavar="PORT", help="recording gRPC port with --serve (default: a free port)")
    p.add_argument("--max-caves", type=int, default=4, metavar="N", help="caves shown in 3D per cell, for the first 4 cells (default 4)")
    p.set_defaults(func=run)


def run(args) -> int:
    from rbmc.dash import build_dashboard

    if args.out is not None and not args.out.endswith(".rrd"):
        raise InputError(f"--out: must name a .rrd file, got {args.out!r}")
    path = build_dashboard(args.run_dir, args.out, max_caves=args.max_caves)
    size = os.path.getsize(path)
    print(f"dashboard: {path} ({size / 1e6:.2f} MB)  (open with: rerun {path})")
    if args.serve:
        from rbmc.dash import serve_dashboard

        return serve_dashboard(path, web_port=args.web_port, grpc_port=args.grpc_port)
    return 0
