"""Look at a web viewer with headless Chromium: page state and a screenshot, over the DevTools pipe.

Chromium's one-shot ``--screenshot`` does not work for the Rerun web viewer: with
``--virtual-time-budget`` the budget runs out in virtual time while the Wasm bundle is still being
fetched and compiled in real time, so the shot shows the loading screen. Instead this drives the
browser over ``--remote-debugging-pipe`` (NUL-separated JSON on fds 3 and 4; no websocket library
needed): open the page, poll a few DOM markers until the viewer runs, wait for data, capture the screen.

Used by tests/test_viz.py and to refresh docs/screenshot.png::

    python -m viz.chromium URL OUT.png [--timeout 40] [--settle 5]
"""

from __future__ import annotations

import argparse
import base64
import contextlib
import json
import os
import select
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

CHROMIUM = "/usr/bin/chromium"
FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--no-first-run",
    "--disable-background-networking",
    "--enable-unsafe-swiftshader",  # software WebGL, for the viewer's renderer
    "--remote-debugging-pipe",
)
# What the Rerun web viewer's page shows once its Wasm app runs: the canvas made visible, the
# loading / error text hidden (see the page served by `rerun --serve-web`).
PROBE = """JSON.stringify({
  title: document.title,
  canvas: !!document.getElementById("the_canvas_id"),
  canvas_visible: !!document.querySelector("#the_canvas_id.visible"),
  center_text: (document.getElementById("center_text") || {}).innerText || "",
  center_hidden: !!document.querySelector("#center_text.hidden"),
})"""


@dataclass(frozen=True)
class PageState:
    title: str
    canvas: bool  # the viewer's canvas element exists
    canvas_visible: bool  # the Wasm app started and showed it
    center_text: str  # loading or error text, when shown
    center_hidden: bool

    @property
    def viewer_running(self) -> bool:
        return self.title == "Rerun Viewer" and self.canvas_visible and self.center_hidden


def find_chromium() -> str | None:
    if Path(CHROMIUM).is_file():
        return CHROMIUM
    return shutil.which("chromium") or shutil.which("chromium-browser")


class _Pipe:
    def __init__(self, exe: str, size: tuple[int, int]) -> None:
        to_chrome_r, self._w = os.pipe()
        self._r, from_chrome_w = os.pipe()

        def fds() -> None:  # in the child: Chromium reads commands on fd 3, answers on fd 4
            os.dup2(to_chrome_r, 3)
            os.dup2(from_chrome_w, 4)

        self._profile = tempfile.mkdtemp(prefix="viz-chromium-")
        args = [exe, *FLAGS, f"--user-data-dir={self._profile}", f"--window-size={size[0]},{size[1]}"]
        self.proc = subprocess.Popen(
            [*args, "about:blank"],
            pass_fds=(3, 4),  # keep the fds dup2'ed into place open across exec
            preexec_fn=fds,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        os.close(to_chrome_r)
        os.close(from_chrome_w)
        self._buf = b""
        self._id = 0

    def call(
        self,
        method: str,
        params: dict[str, Any] | None = None,
        session: str | None = None,
        timeout: float = 60.0,
    ) -> Any:
        """Send one DevTools command and wait (at most ``timeout`` [s]) for its answer."""
        deadline = time.monotonic() + timeout
        self._id += 1
        msg: dict[str, Any] = {"id": self._id, "method": method, "params": params or {}}
        if session:
            msg["sessionId"] = session
        os.write(self._w, json.dumps(msg).encode() + b"\0")
        while True:
            while b"\0" in self._buf:
                raw, self._buf = self._buf.split(b"\0", 1)
                reply = json.loads(raw)
                if reply.get("id") == self._id:
                    if "error" in reply:
                        raise RuntimeError(f"{method}: {reply['error']}")
                    return reply.get("result", {})
            ready, _, _ = select.select([self._r], [], [], max(0.0, deadline - time.monotonic()))
            if not ready:
                raise TimeoutError(f"chromium did not answer {method} within {timeout:.0f} s")
            chunk = os.read(self._r, 1 << 20)
            if not chunk:
                raise RuntimeError(f"chromium exited during {method}")
            self._buf += chunk

    def close(self) -> None:
        with contextlib.suppress(RuntimeError, OSError):
            self.call("Browser.close")
        try:
            self.proc.wait(10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        for fd in (self._r, self._w):
            with contextlib.suppress(OSError):
                os.close(fd)
        shutil.rmtree(self._profile, ignore_errors=True)


def snapshot(
    url: str,
    out: Path | None,
    timeout: float = 40.0,
    settle: float = 5.0,
    size: tuple[int, int] = (1400, 900),
    exe: str | None = None,
) -> PageState:
    """Open ``url``; once the viewer runs (at most ``timeout`` wall seconds), let data stream in for
    ``settle`` seconds; return the page state, and save a PNG of the screen to ``out``."""
    exe = exe or find_chromium()
    if exe is None:
        raise FileNotFoundError("no chromium executable (apt-get install -y chromium)")
    pipe = _Pipe(exe, size)
    try:
        target = pipe.call("Target.createTarget", {"url": "about:blank"})["targetId"]
        s = pipe.call("Target.attachToTarget", {"targetId": target, "flatten": True})["sessionId"]
        metrics = {"width": size[0], "height": size[1], "deviceScaleFactor": 1, "mobile": False}
        pipe.call("Emulation.setDeviceMetricsOverride", metrics, session=s)
        pipe.call("Page.enable", session=s)
        pipe.call("Page.navigate", {"url": url}, session=s)
        deadline = time.monotonic() + timeout
        state = _probe(pipe, s, deadline)
        while not state.viewer_running and time.monotonic() < deadline:
            time.sleep(0.5)
            state = _probe(pipe, s, deadline)
        if state.viewer_running:
            time.sleep(settle)
            state = _probe(pipe, s)
        if out is not None:
            shot = pipe.call("Page.captureScreenshot", {"format": "png"}, session=s)
            out.parent.mkdir(parents=True, exist_ok=True)
            out.write_bytes(base64.b64decode(shot["data"]))
        return state
    finally:
        pipe.close()


def _probe(pipe: _Pipe, session: str, deadline: float | None = None) -> PageState:
    """The page's state; while the page is too busy to answer before ``deadline``, "not yet"."""
    left = 30.0 if deadline is None else max(1.0, deadline - time.monotonic())
    try:
        reply = pipe.call("Runtime.evaluate", {"expression": PROBE, "returnByValue": True}, session, left)
    except TimeoutError:
        return PageState("", False, False, "(the page did not answer)", False)
    return PageState(**json.loads(reply["result"]["value"]))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m viz.chromium", description=__doc__.split("\n", 1)[0])
    ap.add_argument("url")
    ap.add_argument("out", type=Path)
    ap.add_argument("--timeout", type=float, default=40.0, help="wall seconds to wait for the viewer")
    ap.add_argument("--settle", type=float, default=5.0, help="wall seconds to let data stream in")
    args = ap.parse_args(argv)
    state = snapshot(args.url, args.out, args.timeout, args.settle)
    print(state)
    return 0 if state.viewer_running else 1


if __name__ == "__main__":
    sys.exit(main())
