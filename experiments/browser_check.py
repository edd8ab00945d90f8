"""Real-browser check of a dashboard: serve the .rrd to Rerun's web viewer on 127.0.0.1, open it
in headless Chromium (Debian's ``chromium``), wait for the viewer to load, take a screenshot, and
check that the page shows the dashboard (not an error page / blank canvas).

    python experiments/browser_check.py RUN_DIR_OR_RRD [--out shot.png] [--wait 40] [--tab 0]

Chromium's own ``--screenshot`` fires before the viewer's WebAssembly has compiled (virtual time
does not cover it), so this drives Chromium over the DevTools protocol (``websockets``): navigate,
wait real seconds, capture. The screenshot is judged by its pixels: a loaded dashboard has many
distinct colours (plots, text, 3D view); the "Loading Application Bundle" and error pages are
near-uniform. Exit code 0 when the check passes. Flags: --headless --no-sandbox --disable-gpu
--disable-quic --no-first-run --disable-background-networking --disable-component-update
--disable-sync --user-data-dir=<tmp> --use-angle=swiftshader --enable-unsafe-swiftshader.
"""

from __future__ import annotations

import argparse
import asyncio
import base64
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
import urllib.request

import numpy as np

CHROMIUM_FLAGS = ["--headless=new", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync",
                  "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--window-size=1600,1000",
                  "--hide-scrollbars", "--mute-audio"]


def chromium() -> str:
    for name in ("chromium", "chromium-browser", "google-chrome"):
        exe = shutil.which(name)
        if exe:
            return exe
    raise RuntimeError("no chromium on PATH (Debian: apt-get install -y chromium)")


async def _capture(ws_url: str, url: str, wait_s: float, out: str, clicks: list) -> dict:
    import websockets

    async with websockets.connect(ws_url, max_size=2**28, ping_interval=None) as ws:
        counter = 0

        async def call(method, **params):
            nonlocal counter
            counter += 1
            my = counter
            await ws.send(json.dumps({"id": my, "method": method, "params": params}))
            while True:
                msg = json.loads(await ws.recv())
                if msg.get("id") == my:
                    if "error" in msg:
                        raise RuntimeError(f"{method}: {msg['error']}")
                    return msg.get("result", {})

        await call("Page.enable")
        await call("Runtime.enable")
        await call("Emulation.setDeviceMetricsOverride", width=1600, height=1000, deviceScaleFactor=1, mobile=False)
        await call("Page.navigate", url=url)
        await asyncio.sleep(wait_s)
        for x, y in clicks:  # e.g. switch blueprint tabs before the shot
            await call("Input.dispatchMouseEvent", type="mouseMoved", x=x, y=y)
            await asyncio.sleep(1)
            for kind in ("mousePressed", "mouseReleased"):
                await call("Input.dispatchMouseEvent", type=kind, x=x, y=y, button="left", clickCount=1)
                await asyncio.sleep(0.3)
            await asyncio.sleep(wait_s / 4)
        title = (await call("Runtime.evaluate", expression="document.title")).get("result", {}).get("value")
        text = (await call("Runtime.evaluate", expression="document.body ? document.body.innerText.slice(0, 400) : ''"))
        shot = await call("Page.captureScreenshot", format="png")
        with open(out, "wb") as f:
            f.write(base64.b64decode(shot["data"]))
        return {"title": title, "text": text.get("result", {}).get("value", "")}


def judge(png: str) -> dict:
    """Pixel statistics of the screenshot and the pass/fail verdict."""
    import matplotlib.image as mpimg

    img = (mpimg.imread(png)[..., :3] * 255).astype(np.uint8)
    q = (img // 16).reshape(-1, 3).astype(np.int64)
    colours = np.unique(q[:, 0] * 256 + q[:, 1] * 16 + q[:, 2]).size
    # fraction of pixels differing from the most common (background) colour
    vals, counts = np.unique(q[:, 0] * 256 + q[:, 1] * 16 + q[:, 2], return_counts=True)
    non_bg = 1.0 - counts.max() / q.shape[0]
    return {"distinct_colours_4bit": int(colours), "non_background_fraction": float(non_bg),
            "ok": bool(colours >= 40 and non_bg >= 0.05), "shape": list(img.shape)}


def check(rrd: str, out: str, wait_s: float = 40.0, clicks: list | None = None) -> dict:
    from rbmc.dash.serve import free_port, start

    server, url = start(rrd)
    user_dir = tempfile.mkdtemp(prefix="rbmc-chromium-")
    port = free_port()
    browser = subprocess.Popen([chromium(), *CHROMIUM_FLAGS, f"--user-data-dir={user_dir}",
                                f"--remote-debugging-port={port}", "--remote-debugging-address=127.0.0.1",
                                "about:blank"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        t_end = time.monotonic() + 30
        targets = None
        while time.monotonic() < t_end:
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=2) as r:
                    targets = [t for t in json.load(r) if t.get("type") == "page"]
                if targets:
                    break
            except OSError:
                pass
            time.sleep(0.3)
        if not targets:
            raise RuntimeError("chromium's DevTools endpoint did not come up")
        t0 = time.perf_counter()
        page = asyncio.run(_capture(targets[0]["webSocketDebuggerUrl"], url, wait_s, out, clicks or []))
        verdict = judge(out)
        return {"url": url, "screenshot": os.path.abspath(out), "seconds": time.perf_counter() - t0, **page,
                **verdict}
    finally:
        browser.terminate()
        server.terminate()
        for p in (browser, server):
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()
        shutil.rmtree(user_dir, ignore_errors=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("target", help="a .rrd, or a run directory (its dashboard is built if missing)")
    ap.add_argument("--out", default="browser_check.png")
    ap.add_argument("--wait", type=float, default=40.0, help="seconds to let the viewer load")
    ap.add_argument("--click", action="append", default=[], metavar="X,Y", help="click at X,Y before the shot")
    args = ap.parse_args(argv)
    rrd = args.target
    if os.path.isdir(rrd):
        path = os.path.join(rrd, "dashboard.rrd")
        if not os.path.exists(path):
            from rbmc.dash import build_dashboard

            path = build_dashboard(rrd)
        rrd = path
    clicks = [tuple(float(v) for v in c.split(",")) for c in args.click]
    result = check(rrd, args.out, args.wait, clicks)
    print(json.dumps(result, indent=1))
    return 0 if result["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
