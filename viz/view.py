"""``rasteirinho view FILE.rrd``: open a saved recording in the native viewer, or in the browser.

With a display the native viewer opens the file and this returns at once (the viewer is its own
process). Without one, or with ``web=True``, the bundled ``rerun --serve-web`` runs as an empty
gRPC proxy on 127.0.0.1 and this process streams the recording's chunks into it, prints the URL
and blocks until Ctrl-C or SIGTERM. (Handing the file to ``rerun --serve-web FILE`` works too, but
in 0.41 it keeps a core busy following the file for growth.)
"""

from __future__ import annotations

import argparse
import signal
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import rerun as rr
from rerun.chunk import RrdReader

from viz import rrd
from viz.blueprint import default_blueprint
from viz.scene import FOCUS_MARGIN
from viz.sinks import (
    LOOPBACK,
    has_display,
    rerun_executable,
    start_web_server,
    wait_listening,
    web_url,
)


def check_recording(path: Path) -> str | None:
    """None if ``path`` is a readable recording, else why not (one line)."""
    if not path.is_file():
        return f"{path}: no such file"
    try:
        if not RrdReader(str(path)).recordings():
            return f"{path}: holds no recording"
    except (OSError, ValueError, RuntimeError) as e:
        return f"{path}: not a Rerun recording ({e})"
    return None


def focus_of(recording: rrd.Recording) -> tuple[float, float, float, float] | None:
    """The bridge's initial 2D bounds (``Scene.focus``), from the goals and first poses logged."""
    pts = []
    for name, entity in recording.entities.items():
        if name.startswith("world/agents/") and name.endswith("/goal"):
            pts += entity.static.get("Points2D:positions", [])
    if "world/agents/poses" in recording:
        first = recording["world/agents/poses"].column("Points2D:positions")
        pts += first[0] if first else []
    if not pts:
        return None
    a = np.array(pts, dtype=np.float64).reshape(-1, 2)
    lo, hi = a.min(axis=0) - FOCUS_MARGIN, a.max(axis=0) + FOCUS_MARGIN
    return (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m viz.view", description=__doc__.split("\n", 1)[0])
    ap.add_argument("recording", type=Path, help="a .rrd file (rasteirinho run ... --save FILE.rrd)")
    ap.add_argument("--web", action="store_true", help="serve it to a browser even with a display")
    ap.add_argument("--port", type=int, default=0, help="the web viewer's port (default: a free one)")
    args = ap.parse_args(argv)
    return view(args.recording, web=args.web, web_port=args.port)


def view(path: str | Path, web: bool = False, web_port: int = 0) -> int:
    """Exit status: 0 opened (or served until Ctrl-C), 2 not a recording, 1 no viewer could start."""
    path = Path(path)
    problem = check_recording(path)
    if problem is not None:
        print(f"rasteirinho: {problem}", file=sys.stderr)
        return 2
    exe = rerun_executable()
    if exe is None:
        print("rasteirinho: the rerun executable is missing from the rerun-sdk install", file=sys.stderr)
        return 1
    if not web and has_display():
        subprocess.Popen([exe, str(path)], stdin=subprocess.DEVNULL, start_new_session=True)
        return 0
    if not web:
        print("rasteirinho: no display ($DISPLAY is unset): serving the web viewer instead", file=sys.stderr)
    return _serve(path, exe, web_port)


def _serve(path: Path, exe: str, web_port: int) -> int:
    server, web_port, grpc_port = start_web_server(exe, web_port)
    stop = threading.Event()
    previous = {s: signal.signal(s, lambda *_: stop.set()) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        if not (wait_listening(grpc_port, server, 15.0) and wait_listening(web_port, server, 5.0)):
            print(f"rasteirinho: the web viewer did not start ({exe} --serve-web)", file=sys.stderr)
            return 1
        reader = RrdReader(str(path))
        store = reader.recordings()[0]
        rec = rr.RecordingStream(store.application_id, recording_id=store.recording_id)
        rec.set_sinks(rr.GrpcSink(f"rerun+http://{LOOPBACK}:{grpc_port}/proxy"))
        rec.send_blueprint(default_blueprint(focus_of(rrd.read(path))), make_active=True, make_default=True)
        rr.send_chunks(reader.stream(store=store), recording=rec)
        rec.flush(timeout_sec=30.0)
        print(f"viewer-url {web_url(web_port, grpc_port)}", flush=True)
        print("serving the recording; Ctrl-C to stop", file=sys.stderr, flush=True)
        while not stop.is_set() and server.poll() is None:
            stop.wait(0.2)
        rec.disconnect()
        return 0
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
        if server.poll() is None:
            server.terminate()
            server.wait(5.0)


if __name__ == "__main__":
    sys.exit(main())
