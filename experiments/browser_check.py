"""Real-browser check of a dashboard: serve the .rrd to Rerun's web viewer on 127.0.0.1, open it
in headless Chromium (Debian's ``chromium``), wait for the viewer to load, take a screenshot, and
check that the page shows the dashboard (not an error page / blank canvas).

    python experiments/browser_check.py RUN_DIR_OR_RRD [--out shot.png] [--wait 40]
    python experiments/browser_check.py RUN_DIR --tabs --out-dir results/paper/dashboard [--wait 40]

``--tabs`` checks every tab: for each tab of the run's dashboard (Failures, Sweep, Caves,
Distributions, Rollouts) it builds the dashboard with that tab active (the blueprint's
``Tabs(active_tab=...)``; the viewer draws tabs on a canvas, so there is nothing to click by
name), serves and screenshots it, and judges the view area's pixels (the viewer's top bar and
time panel cropped off) and the tab's entity count read back from the .rrd with rerun's reader
(rbmc.dash.contents). It writes ``<tab>.png`` (downscaled) and ``check.json`` to --out-dir and
fails when a tab is missing, empty, or its screenshot equals another tab's.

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


async def _capture(ws_url: str, url: str, wait_s: float, out: str, clicks: list, settle_s: float = 0.0) -> dict:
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
        if settle_s > 0:  # then until the view area is full and stopped changing (the data finished loading)
            t_end = time.monotonic() + settle_s
            prev = None
            while time.monotonic() < t_end:
                shot = await call("Page.captureScreenshot", format="png")
                with open(out, "wb") as f:
                    f.write(base64.b64decode(shot["data"]))
                area = view_area(_pixels(out))
                if prev is not None and judge_area(area)["ok"] and _difference(prev, area) < 0.002:
                    break
                prev = area
                await asyncio.sleep(5)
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


def _pixels(png: str) -> np.ndarray:
    import matplotlib.image as mpimg

    return (mpimg.imread(png)[..., :3] * 255).astype(np.uint8)


def pixel_stats(img: np.ndarray) -> dict:
    """distinct colours (4 bits per channel), fraction of pixels unlike the most common
    (background) colour, and the grey-level standard deviation of an (H, W, 3) uint8 image."""
    q = (img // 16).reshape(-1, 3).astype(np.int64)
    code = q[:, 0] * 256 + q[:, 1] * 16 + q[:, 2]
    _, counts = np.unique(code, return_counts=True)
    return {"distinct_colours_4bit": int(counts.size), "non_background_fraction": float(1.0 - counts.max() / code.size),
            "grey_std": float(img.mean(axis=2).std())}


def judge(png: str) -> dict:
    """Pixel statistics of the screenshot and the pass/fail verdict."""
    img = _pixels(png)
    st = pixel_stats(img)
    return {**st, "ok": bool(st["distinct_colours_4bit"] >= 40 and st["non_background_fraction"] >= 0.05),
            "shape": list(img.shape)}


# The view area of a 1600 x 1000 screenshot: below the viewer's top bar and tab strip, above the
# time panel (pixels; the panels' sizes in rerun 0.46's default theme, measured on screenshots).
VIEW_TOP, VIEW_BOTTOM = 60, 0.80


def view_area(img: np.ndarray) -> np.ndarray:
    return img[VIEW_TOP:int(VIEW_BOTTOM * img.shape[0])]


def judge_area(area: np.ndarray) -> dict:
    st = pixel_stats(area)
    return {**st, "ok": bool(st["distinct_colours_4bit"] >= 30 and st["non_background_fraction"] >= 0.04
                             and st["grey_std"] >= 8.0)}


def judge_view(png: str) -> dict:
    """Pixel statistics of the view area only (a tab with empty views fails here although the
    viewer's chrome has many colours) and the verdict."""
    return judge_area(view_area(_pixels(png)))


def _difference(x: np.ndarray, y: np.ndarray) -> float:
    if x.shape != y.shape:
        return 1.0
    return float(np.mean(np.abs(x.mean(axis=2) - y.mean(axis=2)) > 16))


def image_difference(a: str, b: str) -> float:
    """Fraction of pixels whose grey level differs by more than 16 between two screenshots."""
    return _difference(_pixels(a), _pixels(b))


def save_small(src: str, dst: str, width: int = 1200) -> None:
    """Downscale a screenshot to ``width`` pixels wide (PNG)."""
    from PIL import Image

    with Image.open(src) as im:
        im = im.convert("RGB")
        h = round(im.height * width / im.width)
        im.resize((width, h), Image.LANCZOS).save(dst, optimize=True)


def check(rrd: str, out: str, wait_s: float = 40.0, clicks: list | None = None, settle_s: float = 0.0) -> dict:
    """Serve ``rrd``, load it in headless Chromium, wait ``wait_s`` s (then, with ``settle_s``, up
    to that many more seconds until the view area is full and two screenshots 5 s apart agree),
    screenshot to ``out`` and judge it."""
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
        page = asyncio.run(_capture(targets[0]["webSocketDebuggerUrl"], url, wait_s, out, clicks or [], settle_s))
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


def _git_commit() -> str | None:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10,
                             cwd=os.path.dirname(os.path.abspath(__file__)))
        return out.stdout.strip() or None
    except (OSError, subprocess.TimeoutExpired):
        return None


def check_tabs(run_dir: str, out_dir: str, wait_s: float = 40.0, names=None, settle_s: float = 240.0) -> dict:
    """Screenshot and judge every tab of the dashboard of ``run_dir`` (a directory or a list of
    them: variants); write ``<tab>.png`` and ``check.json`` to ``out_dir``; return the report."""
    import rbmc
    from rbmc.dash import build_dashboard
    from rbmc.dash.build import TABS
    from rbmc.dash.contents import blueprint_tabs, tab_entity_counts

    os.makedirs(out_dir, exist_ok=True)
    work = tempfile.mkdtemp(prefix="rbmc-tabs-")
    report = {"rbmc_version": rbmc.__version__, "git_commit": _git_commit(), "run": run_dir, "wait_s": wait_s,
              "settle_s": settle_s,
              "tabs": {}}
    try:
        for tab in TABS:
            rrd = build_dashboard(run_dir, os.path.join(work, f"{tab}.rrd"), names=names, active_tab=tab)
            counts = tab_entity_counts(rrd)
            shot = os.path.join(work, f"{tab}.png")
            page = check(rrd, shot, wait_s, settle_s=settle_s)
            view = judge_view(shot)
            entry = {"entities": counts[tab], "page_ok": page["ok"], "title": page["title"], "view": view,
                     "seconds": round(page["seconds"], 1),
                     "in_blueprint": tab in blueprint_tabs(rrd)}
            entry["page"] = {k: page[k] for k in ("distinct_colours_4bit", "non_background_fraction")}
            # the loading / error pages are near-uniform; a sparse tab (3D lines) may cover < 5 % of the
            # page, so the whole page needs only the colours, the view area carries the content test
            entry["ok"] = bool(page["distinct_colours_4bit"] >= 40 and view["ok"] and counts[tab] > 0
                               and entry["in_blueprint"])
            report["tabs"][tab] = entry
            save_small(shot, os.path.join(out_dir, f"{tab.lower()}.png"))
        shots = {t: os.path.join(work, f"{t}.png") for t in TABS}
        diffs = {f"{a}-{b}": image_difference(shots[a], shots[b]) for i, a in enumerate(TABS) for b in TABS[i + 1:]}
        report["min_pairwise_difference"] = min(diffs.values())
        report["pairwise_difference"] = diffs
        report["ok"] = bool(all(e["ok"] for e in report["tabs"].values()) and min(diffs.values()) >= 0.02)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    with open(os.path.join(out_dir, "check.json"), "w") as f:
        json.dump(report, f, indent=1)
        f.write("\n")
    return report


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("target", nargs="+", help="a .rrd, or a run directory (its dashboard is built if missing); "
                                              "with --tabs: run directories (several: variants)")
    ap.add_argument("--out", default="browser_check.png")
    ap.add_argument("--wait", type=float, default=40.0, help="seconds to let the viewer load")
    ap.add_argument("--click", action="append", default=[], metavar="X,Y", help="click at X,Y before the shot")
    ap.add_argument("--tabs", action="store_true", help="check every tab; screenshots and check.json to --out-dir")
    ap.add_argument("--out-dir", default="results/paper/dashboard", help="with --tabs (default results/paper/dashboard)")
    ap.add_argument("--settle", type=float, default=240.0,
                    help="with --tabs: after --wait, up to this many seconds until the view stops changing")
    args = ap.parse_args(argv)
    if args.tabs:
        target = args.target[0] if len(args.target) == 1 else args.target
        result = check_tabs(target, args.out_dir, args.wait, settle_s=args.settle)
        print(json.dumps(result, indent=1))
        return 0 if result["ok"] else 1
    rrd = args.target[0]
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
