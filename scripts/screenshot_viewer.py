#!/usr/bin/env python3
"""A screenshot of Rerun's web viewer showing a cell recording, taken by headless Chromium.

    .venv/bin/python scripts/screenshot_viewer.py out/demo/thesis_order/cell.rrd \
        --out docs/figures/cell_view_rerun.png

Serves the recording with the venv's ``rerun --serve-web`` on free localhost ports, opens the
viewer's page in Debian's chromium (``apt-get install chromium``; headless, no GPU: the viewer
draws with WebGL on Chromium's software rasteriser, a fresh profile, no network beyond localhost)
driven over the DevTools protocol on a pipe (no websocket library needed), waits until the page
has its canvas and the viewer has had ``--settle`` seconds to load and draw the recording, and
writes the PNG. Exit status 0 with the picture, 1 (and why) without it.
"""

from __future__ import annotations

import argparse
import base64
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from pack_cell.cell_view import LiveViewer, rerun_binary, viewer_env

CHROMIUM_FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--enable-unsafe-swiftshader",  # WebGL on the software rasteriser
    "--remote-debugging-pipe",
)


def chromium() -> str:
    for name in ("/usr/lib/chromium/chromium", "chromium", "chromium-browser"):
        path = name if os.path.isabs(name) and os.path.exists(name) else shutil.which(name)
        if path:
            return path
    raise SystemExit("screenshot_viewer: no chromium (apt-get install -y chromium)")


class DevTools:
    """Chromium's DevTools protocol over --remote-debugging-pipe (fd 3: commands, fd 4: answers,
    NUL-separated JSON)."""

    def __init__(self, argv: list[str], log: Path) -> None:
        cmd_r, self._cmd_w = os.pipe()
        self._ans_r, ans_w = os.pipe()

        def fds() -> None:
            os.dup2(cmd_r, 3)
            os.dup2(ans_w, 4)

        self.proc = subprocess.Popen(
            argv, pass_fds=(3, 4), preexec_fn=fds, stdout=subprocess.DEVNULL, stderr=open(log, "w")
        )
        os.close(cmd_r)
        os.close(ans_w)
        self._buf, self._id = b"", 0

    def call(self, method: str, params: dict[str, Any] | None = None, session: str = "") -> dict:
        self._id += 1
        msg: dict[str, Any] = {"id": self._id, "method": method, "params": params or {}}
        if session:
            msg["sessionId"] = session
        os.write(self._cmd_w, json.dumps(msg).encode() + b"\0")
        while True:
            while b"\0" not in self._buf:
                chunk = os.read(self._ans_r, 1 << 20)
                if not chunk:
                    raise RuntimeError("chromium closed the DevTools pipe")
                self._buf += chunk
            line, self._buf = self._buf.split(b"\0", 1)
            answer = json.loads(line)
            if answer.get("id") == self._id:
                if "error" in answer:
                    raise RuntimeError(f"{method}: {answer['error']}")
                return answer["result"]

    def close(self) -> None:
        self.proc.terminate()
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()


def screenshot(rrd: Path, out: Path, width: int, height: int, timeout_s: float, settle_s: float) -> None:
    viewer = LiveViewer(web=True)
    viewer.argv = [
        rerun_binary(),
        "--serve-web",
        str(rrd),
        "--port",
        str(viewer.grpc_port),
        "--web-viewer-port",
        str(viewer.web_port),
    ]
    work = Path(tempfile.mkdtemp(prefix="screenshot_viewer_"))
    viewer.proc = subprocess.Popen(
        viewer.argv, env=viewer_env(), stdout=open(work / "rerun.log", "w"), stderr=subprocess.STDOUT
    )
    browser = None
    try:
        if not viewer.wait_ready(60.0):
            raise SystemExit(f"screenshot_viewer: rerun did not serve {rrd} ({work / 'rerun.log'})")
        argv = [chromium(), *CHROMIUM_FLAGS, f"--user-data-dir={work / 'profile'}"]
        argv += [f"--window-size={width},{height}", "about:blank"]
        browser = DevTools(argv, work / "chromium.log")
        target = browser.call("Target.createTarget", {"url": "about:blank"})["targetId"]
        session = browser.call("Target.attachToTarget", {"targetId": target, "flatten": True})["sessionId"]
        browser.call(
            "Emulation.setDeviceMetricsOverride",
            {"width": width, "height": height, "deviceScaleFactor": 1, "mobile": False},
            session,
        )
        browser.call("Page.navigate", {"url": viewer.web_url}, session)
        t0 = time.monotonic()
        canvas_at = None
        while time.monotonic() - t0 < timeout_s:
            time.sleep(1.0)
            probe = "!!document.querySelector('canvas') && document.title.includes('Rerun')"
            if browser.call("Runtime.evaluate", {"expression": probe}, session)["result"].get("value"):
                canvas_at = canvas_at or time.monotonic()
                if time.monotonic() - canvas_at >= settle_s:
                    break
        if canvas_at is None:
            raise SystemExit(f"screenshot_viewer: the viewer's page showed no canvas in {timeout_s:.0f} s")
        shot = browser.call("Page.captureScreenshot", {"format": "png"}, session)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_bytes(base64.b64decode(shot["data"]))
        print(f"screenshot_viewer: {out} ({time.monotonic() - t0:.0f} s, page {viewer.web_url})")
    finally:
        if browser is not None:
            browser.close()
        viewer.stop()
        shutil.rmtree(work / "profile", ignore_errors=True)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("rrd", type=Path, help="the recording (e.g. out/demo/thesis_order/cell.rrd)")
    ap.add_argument("--out", type=Path, default=Path("docs/figures/cell_view_rerun.png"))
    ap.add_argument("--width", type=int, default=1400)
    ap.add_argument("--height", type=int, default=820)
    ap.add_argument("--timeout", type=float, default=180.0, help="give up after this many seconds")
    ap.add_argument("--settle", type=float, default=25.0, help="seconds after the canvas appears")
    args = ap.parse_args(argv)
    if not args.rrd.is_file():
        print(f"screenshot_viewer: no recording at {args.rrd}", file=sys.stderr)
        return 1
    screenshot(args.rrd.resolve(), args.out, args.width, args.height, args.timeout, args.settle)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
