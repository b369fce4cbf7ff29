"""The viewer-bridge process: subscribes to a run's truth and telemetry and logs them to Rerun.

``python -m viz.bridge --run RUN --connect ENDPOINT [--viewer] [--web] [--save FILE.rrd]``, started
by ``rasteirinho run`` (experiments.launcher) with ``--observers 1`` given to the world, which then
waits for this bridge's liveliness token ``rst/<run>/alive/viewer/<id>`` before its first tick.

The bridge is off the lockstep's critical path: Zenoh callbacks only copy payloads into a bounded
drop-oldest queue (``viz.frames``); one logging thread takes everything queued every ``interval``
and logs it column-wise (``viz.paint``). The world publishes truth and telemetry with Zenoh's
default DROP congestion control, so a slow bridge loses frames (counted: queue drops and missing
ticks) but never holds the world back. The bridge exits when the world says the run is ``done``
or its liveliness token goes away, after the last frames have settled; the recording is then
flushed and, with ``--save``, moved into place complete (``viz.sinks``).

Exit status: 0 the run ended with ``done``; 1 the world went away without it (or never came, or
the logging thread failed); 2 bad arguments or an unwritable ``--save`` path; 130 interrupted
(SIGINT/SIGTERM; the recording is still finalized).
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
import time
import traceback
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import rerun as rr
import zenoh

from comms import messages, session
from comms.keys import Keys
from viz import discover
from viz.frames import Frame, FrameQueue
from viz.paint import Painter
from viz.scene import Scene
from viz.sinks import SinkOptions, Sinks

APP_ID = "rasteirinho"
SETTLE = 0.3  # [s] after the end, wait until no frame came for this long ...
SETTLE_MAX = 2.0  # [s] ... but no longer than this
# A pass costs about one Rerun call per entity whatever it holds, and a viewer pays per chunk
# received (the web viewer in a software-rendered browser keeps up with ~50 chunks/s only), so
# passes are as rare as the use allows:
LIVE_INTERVAL = 0.25  # [s] between passes with a live viewer (4 updates a second)
FILE_INTERVAL = 1.0  # [s] between passes when only saving: nobody watches, the recording is the same
BUSY_PASS = 60  # frames: a pass larger than this means the run goes faster than it can be watched
BUSY_INTERVAL = 0.5  # [s] between passes then, at least
TRUTH_WAIT = 2.0  # [s] to wait for a first truth (the agents' order) before using telemetry alone


@dataclass(frozen=True)
class BridgeOptions:
    run: str
    connect: str  # the world's Zenoh endpoint
    sinks: SinkOptions = field(default_factory=SinkOptions)
    zenoh_config: str | None = None
    queue: int = 8192  # frames held at most before the oldest are dropped
    interval: float | None = None  # [s] wall time between logging passes; None: LIVE_INTERVAL
    # with a live viewer, FILE_INTERVAL when only saving
    force_scale: float = 0.5  # [m] drawn per force unit
    join_timeout: float = 60.0  # [s] wall time to wait for the world to appear
    linger: float = 0.0  # [s] keep serving live viewers this long after the run ended


class Bridge:
    def __init__(self, opts: BridgeOptions) -> None:
        self.opts = opts
        self.keys = Keys(opts.run)
        self.queue = FrameQueue(opts.queue)
        self.done = threading.Event()  # RunState "done" heard
        self.world_seen = threading.Event()
        self.world_gone = threading.Event()
        self.stop = threading.Event()  # SIGINT/SIGTERM
        self._closing = threading.Event()  # tells the logging thread to drain and return
        self.painter: Painter | None = None
        self.rejected: dict[str, int] = {}
        self.unpainted = 0  # frames dropped while the scene was not known yet
        self.failed: str | None = None  # the logging thread's traceback, if it died
        self._asked_world = False  # for the full scene
        self._first = 0.0  # when the first frame came [time.monotonic()]

    # -- Zenoh callbacks: copy and return

    def _on_truth(self, sample: zenoh.Sample) -> None:
        self.queue.put(Frame("truth", sample.payload.to_bytes()))

    def _on_telemetry(self, sample: zenoh.Sample) -> None:
        self.queue.put(Frame("telemetry", sample.payload.to_bytes()))

    def _on_state(self, sample: zenoh.Sample) -> None:
        try:
            st = messages.decode(sample.payload.to_bytes(), messages.RunState)
        except messages.DecodeError as e:
            self.rejected[e.reason] = self.rejected.get(e.reason, 0) + 1
            return
        if st.phase == "done":
            self.done.set()

    def _on_world(self, sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.PUT:
            self.world_seen.set()
        else:
            self.world_gone.set()

    # -- the process

    def run(self) -> int:
        opts, keys = self.opts, self.keys
        rec = rr.RecordingStream(APP_ID, recording_id=opts.run)
        sinks = Sinks(rec)
        try:
            sinks.open(opts.sinks)  # before anything is logged; the blueprint follows with the scene
        except (OSError, RuntimeError) as e:  # an unwritable --save path, say
            print(f"viz: cannot set up the recording: {e}", file=sys.stderr, flush=True)
            sinks.close()
            return 2
        if sinks.url:
            print(f"viewer-url {sinks.url}", flush=True)
        for note in sinks.notes:
            print(f"viz: {note}", file=sys.stderr, flush=True)
        sinks.notes.clear()
        z = self._open()
        if z is None:
            sinks.discard_file()
            sinks.close()
            return 130 if self.stop.is_set() else 1
        logger = threading.Thread(
            target=self._log_loop, args=(rec, z, sinks.active), name="viz-log", daemon=True
        )
        try:
            subs = [
                z.liveliness().declare_subscriber(keys.alive("world", "main"), self._on_world, history=True),
                z.declare_subscriber(keys.state, self._on_state),
                z.declare_subscriber(keys.truth, self._on_truth),
                z.declare_subscriber(keys.all_telemetry, self._on_telemetry),
            ]
            token = z.liveliness().declare_token(keys.alive("viewer", f"bridge-{os.getpid()}"))  # after subs
            logger.start()
            status = self._wait_end()
            self._settle()
            self._closing.set()
            self.queue.wake()
            logger.join()
            self._report(sinks)
            if self.failed is not None and status == 0:
                status = 1
            kept = sinks.finish_file(keep=self.painter is not None)
            if opts.sinks.save is not None and kept is None:
                print(f"viz: nothing recorded; {opts.sinks.save} left as it was", file=sys.stderr, flush=True)
            self._linger()
            token.undeclare()
            for s in subs:
                s.undeclare()
        finally:
            self._closing.set()
            sinks.close()
            z.close()
        for note in sinks.notes:
            print(f"viz: {note}", file=sys.stderr, flush=True)
        return status

    def _open(self) -> zenoh.Session | None:
        """The client session, opened in a helper thread: Zenoh retries a missing endpoint forever,
        and neither a stop nor ``join_timeout`` should wait on that."""
        box: list[zenoh.Session] = []
        errors: list[Exception] = []

        def target() -> None:
            try:
                box.append(session.open_client_session(self.opts.connect, self.opts.zenoh_config))
            except Exception as e:  # zenoh.ZError and config errors: reported below
                errors.append(e)

        opener = threading.Thread(target=target, name="viz-open", daemon=True)
        opener.start()
        deadline = time.monotonic() + self.opts.join_timeout
        while opener.is_alive() and not self.stop.is_set() and time.monotonic() < deadline:
            opener.join(0.05)
        if box:
            return box[0]
        why = errors[0] if errors else f"nothing there within {self.opts.join_timeout:.0f} s"
        if not self.stop.is_set():
            print(
                f"viz: cannot connect to the world at {self.opts.connect}: {why}", file=sys.stderr, flush=True
            )
        return None

    def _wait_end(self) -> int:
        deadline = time.monotonic() + self.opts.join_timeout
        while True:
            if self.done.is_set():
                return 0
            if self.stop.is_set():
                return 130
            if self.world_gone.is_set():
                print("viz: the world went away before the run was done", file=sys.stderr, flush=True)
                return 1
            if not self.world_seen.is_set() and time.monotonic() > deadline:
                print(
                    f"viz: no world for run {self.opts.run!r} within {self.opts.join_timeout:.0f} s",
                    file=sys.stderr,
                    flush=True,
                )
                return 1
            self.done.wait(0.05)

    def _settle(self) -> None:
        """Let the last ticks' frames (telemetry races the world's ``done``) arrive."""
        deadline = time.monotonic() + SETTLE_MAX
        while time.monotonic() < deadline and not self.stop.is_set():
            if time.monotonic() - self.queue.last_put > SETTLE:
                return
            time.sleep(0.05)

    def _linger(self) -> None:
        """With --web, keep the viewer's server up after the run (``inf``: until SIGINT/SIGTERM)."""
        if not (self.opts.linger > 0 and self.opts.sinks.web):
            return
        print(f"viz: the run is over; serving the web viewer for {self.opts.linger} s more", file=sys.stderr)
        deadline = time.monotonic() + self.opts.linger
        while not self.stop.is_set() and time.monotonic() < deadline:
            self.stop.wait(min(1.0, deadline - time.monotonic()))

    def _report(self, sinks: Sinks) -> None:
        q, p = self.queue, self.painter
        missing = p.missing_ticks if p else 0
        dropped = q.dropped + self.unpainted
        text = (
            f"bridge: {q.received} frames received, {dropped} dropped (queue full), {missing} ticks missing"
        )
        rejected = {**self.rejected, **(p.rejected if p else {}), **(p.telemetry.rejected if p else {})}
        if rejected:
            text += f", rejected {rejected}"
        text += f"; bridge CPU {time.process_time():.1f} s"
        if p is None and q.received and sinks.active:
            text += "; nothing painted: no scene (the world answered no configuration query)"
        if p is not None and p.unknown:
            text += f", unknown agents {sorted(p.unknown)}"
        if p is not None:
            p.note(text, level="WARN" if dropped or missing else "INFO")
        print(f"viz: {text}", file=sys.stderr, flush=True)

    # -- the logging thread

    def _discover(
        self, z: zenoh.Session, pending: list[Frame], configs: dict[str, messages.Config], closing: bool
    ) -> Scene | None:
        """The scene once it can be had: the world's full scene, asked for once it is up; else the
        agents' configurations, asked for as soon as frames name them (the world may be gone a
        moment after a short run), ordered as the first truth orders them."""
        if self.world_seen.is_set() and not self._asked_world:
            self._asked_world = True
            scene = discover.full_scene(z, self.keys)
            if scene is not None:
                return scene
        if not pending:
            return None
        named, from_truth = discover.ids_in(pending)
        configs.update(discover.fetch_configs(z, self.keys, named, configs))
        self._first = self._first or time.monotonic()
        patient = time.monotonic() - self._first < TRUTH_WAIT and not closing
        if not configs or (patient and not from_truth):
            return None
        return discover.scene_of(configs, named)

    def _log_loop(self, rec: rr.RecordingStream, z: zenoh.Session, active: bool) -> None:
        try:
            self._log_passes(rec, z, active)
        except Exception:  # a bug here must not go unseen: report it, keep the world running
            self.failed = traceback.format_exc()
            print(f"viz: the logging thread failed:\n{self.failed}", file=sys.stderr, flush=True)

    def _log_passes(self, rec: rr.RecordingStream, z: zenoh.Session, active: bool) -> None:
        pending: list[Frame] = []
        last = 0.0
        configs: dict[str, messages.Config] = {}  # agents' configurations, asked for at once
        live = self.opts.sinks.web or self.opts.sinks.viewer
        interval = self.opts.interval or (LIVE_INTERVAL if live else FILE_INTERVAL)
        while True:
            closing = self._closing.is_set()
            frames = self.queue.take(timeout=interval)
            if not active:  # nowhere to log to: keep the world going, log nothing
                if closing and not frames:
                    return
                continue
            pending += frames
            if len(pending) > self.opts.queue:  # no scene yet: keep the newest, count the rest
                self.unpainted += len(pending) - self.opts.queue
                del pending[: len(pending) - self.opts.queue]
            if self.painter is None:
                scene = self._discover(z, pending, configs, closing)
                if scene is not None:
                    self.painter = Painter(rec, scene, self.opts.force_scale)
            if self.painter is not None and pending:
                self.painter.paint((f.topic, f.payload) for f in pending)
                pending = []
            if closing and not len(self.queue):
                return
            # gather a pass's worth of frames (one call per entity per pass); under a backlog
            # (a fast run), longer passes: the cost of a pass hardly depends on what it holds
            pause = interval if len(frames) <= BUSY_PASS else max(interval, BUSY_INTERVAL)
            wait = pause - (time.monotonic() - last)
            if wait > 0 and not closing:
                self._closing.wait(wait)
            last = time.monotonic()


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m viz.bridge", description=__doc__.split("\n", 1)[0])
    ap.add_argument("--run", required=True, help="run id (the Zenoh key prefix rst/<run>/)")
    ap.add_argument("--connect", required=True, help="the world's Zenoh endpoint, e.g. tcp/127.0.0.1:7447")
    ap.add_argument("--viewer", action="store_true", help="spawn the native Rerun viewer")
    ap.add_argument("--web", action="store_true", help="serve the web viewer on 127.0.0.1 (URL on stdout)")
    ap.add_argument("--save", type=Path, metavar="FILE.rrd", help="write the recording to this file")
    ap.add_argument("--zenoh-config", help="a Zenoh JSON5 config file to start from")
    ap.add_argument("--queue", type=int, default=8192, help="frames buffered before the oldest are dropped")
    ap.add_argument(
        "--interval",
        type=float,
        default=None,
        help="wall seconds between logging passes (default 0.25, 1 if saving only)",
    )
    ap.add_argument("--force-scale", type=float, default=0.5, help="metres drawn per force unit")
    ap.add_argument(
        "--linger", type=float, default=0.0, help="with --web, keep serving this long after the end [s]"
    )
    ap.add_argument("--join-timeout", type=float, default=60.0, help="wall seconds to wait for the world")
    ap.add_argument("--web-port", type=int, default=0, help="web viewer port (default: a free one)")
    ap.add_argument(
        "--grpc-port", type=int, default=0, help="web viewer's gRPC proxy port (default: a free one)"
    )
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    args = parser().parse_args(argv)
    try:
        Keys(args.run)
    except ValueError as e:
        print(f"viz: {e}", file=sys.stderr)
        return 2
    if args.queue < 1 or (args.interval is not None and args.interval <= 0):
        print("viz: --queue must be >= 1 and --interval > 0", file=sys.stderr)
        return 2
    sinks = SinkOptions(
        save=args.save, web=args.web, viewer=args.viewer, web_port=args.web_port, grpc_port=args.grpc_port
    )
    opts = BridgeOptions(
        run=args.run,
        connect=args.connect,
        sinks=sinks,
        zenoh_config=args.zenoh_config,
        queue=args.queue,
        interval=args.interval,
        force_scale=args.force_scale,
        linger=args.linger,
        join_timeout=args.join_timeout,
    )
    bridge = Bridge(opts)

    def handler(signum: int, frame: object) -> None:
        bridge.stop.set()

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
    return bridge.run()


if __name__ == "__main__":
    sys.exit(main())
