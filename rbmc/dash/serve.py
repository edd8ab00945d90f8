"""Serving a dashboard .rrd to Rerun's web viewer on localhost (the ``rerun`` CLI of the wheel).

``rerun --serve-web FILE.rrd --bind 127.0.0.1`` hosts the web viewer over HTTP (``web_port``) and
the recording over gRPC (``grpc_port``); both listen on 127.0.0.1 only. Open ``viewer_url(...)``.
"""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import time

from rbmc.errors import InputError

HOST = "127.0.0.1"


def rerun_executable() -> list[str]:
    """The command that runs the rerun CLI shipped with rerun-sdk."""
    try:
        import rerun_cli

        exe = os.path.join(os.path.dirname(rerun_cli.__file__), "rerun")
        if os.path.exists(exe):
            return [exe]
    except ImportError:
        pass
    exe = shutil.which("rerun")
    if exe:
        return [exe]
    return [sys.executable, "-m", "rerun_cli"]


def free_port() -> int:
    with socket.socket() as s:
        s.bind((HOST, 0))
        return s.getsockname()[1]


def viewer_url(web_port: int, grpc_port: int) -> str:
    """The web viewer page that loads the served recording."""
    return f"http://{HOST}:{web_port}/?url=rerun%2Bhttp%3A%2F%2F{HOST}%3A{grpc_port}%2Fproxy"


def wait_for_port(port: int, timeout: float = 30.0) -> bool:
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        with socket.socket() as s:
            s.settimeout(0.5)
            if s.connect_ex((HOST, port)) == 0:
                return True
        time.sleep(0.2)
    return False


def start(path: str, web_port: int | None = None, grpc_port: int | None = None, *, log=None) -> tuple[subprocess.Popen, str]:
    """Start serving ``path``; return (process, viewer URL). The caller terminates the process."""
    path = os.path.abspath(path)
    if not os.path.isfile(path) or not path.endswith(".rrd"):
        raise InputError(f"path: {path!r} is not an existing .rrd file")
    for name, p in (("web_port", web_port), ("grpc_port", grpc_port)):
        if p is not None and not (isinstance(p, int) and 1 <= p <= 65535):
            raise InputError(f"{name}: must be an integer port in [1, 65535], got {p!r}")
    web_port = web_port or free_port()
    grpc_port = grpc_port or free_port()
    cmd = rerun_executable() + [path, "--serve-web", "--bind", HOST, "--web-viewer-port", str(web_port),
                                "--port", str(grpc_port)]
    env = dict(os.environ, RERUN_ANALYTICS="0")
    proc = subprocess.Popen(cmd, stdout=log or subprocess.DEVNULL, stderr=subprocess.STDOUT if log else subprocess.DEVNULL,
                            env=env)
    if not (wait_for_port(web_port) and wait_for_port(grpc_port)):
        proc.terminate()
        proc.wait(10)
        raise RuntimeError(f"rerun --serve-web did not open ports {web_port}/{grpc_port}: {' '.join(cmd)}")
    return proc, viewer_url(web_port, grpc_port)


def serve(path: str, web_port: int | None = None, grpc_port: int | None = None) -> int:
    """Serve until interrupted (Ctrl-C); return the server's exit code."""
    proc, url = start(path, web_port, grpc_port)
    print(f"serving {path}\nopen {url}  (localhost only; Ctrl-C stops)", flush=True)
    try:
        return proc.wait()
    except KeyboardInterrupt:
        proc.terminate()
        proc.wait(10)
        return 0
