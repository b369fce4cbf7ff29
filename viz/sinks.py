"""Where a recording goes: a file, the web viewer, the native viewer, set up before the first log.

- ``--save FILE.rrd``: a ``FileSink`` on ``.FILE.rrd.<pid>.partial`` beside the target, set up
  before anything is logged; on close it is flushed, finalized (footer written), fsynced and
  renamed onto ``FILE.rrd``, so ``FILE.rrd`` is always a complete recording or absent. A bridge
  killed by SIGKILL leaves only the ``.partial`` file behind (SIGTERM and SIGINT still finalize it).
- ``--web``: the Rerun CLI bundled in the wheel (``rerun --serve-web``) serves the web viewer and a
  gRPC proxy, both bound to 127.0.0.1 (the SDK's own ``serve_web_viewer`` always binds 0.0.0.0 in
  0.41); the recording streams to it over a ``GrpcSink``, and the proxy buffers it for browsers
  that connect late. Its URL is printed on stdout as ``viewer-url <URL>``.
- ``--viewer``: spawns the native viewer (``rr.spawn``) and streams to it; with no display
  ($DISPLAY and $WAYLAND_DISPLAY unset on Linux) it explains on stderr and goes on without it.
"""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import time
import urllib.parse
from dataclasses import dataclass
from pathlib import Path

import rerun as rr
import rerun_bindings

from comms.osutil import die_with_parent, fsync_path
from comms.session import LOOPBACK, free_port

FLUSH_TIMEOUT = 5.0  # [s] longest wait for a sink to take the last data at close


@dataclass(frozen=True)
class SinkOptions:
    save: Path | None = None
    web: bool = False
    viewer: bool = False
    web_port: int = 0  # 0: a free port
    grpc_port: int = 0  # 0: a free port


def has_display() -> bool:
    if sys.platform in ("darwin", "win32"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def rerun_executable() -> str | None:
    """The ``rerun`` binary shipped in the rerun-sdk wheel (``rerun_cli``), else one on PATH."""
    try:
        import rerun_cli  # an optional part of the wheel
    except ImportError:
        return shutil.which("rerun")
    exe = Path(rerun_cli.__file__).parent / "rerun"
    return str(exe) if exe.is_file() else shutil.which("rerun")


def start_web_server(
    exe: str, web_port: int = 0, grpc_port: int = 0
) -> tuple[subprocess.Popen[bytes], int, int]:
    """The wheel's ``rerun --serve-web`` bound to loopback (``rr.serve_web_viewer`` binds 0.0.0.0);
    0 picks a free port. Returns the server and its (web, gRPC) ports."""
    web_port, grpc_port = web_port or free_port(), grpc_port or free_port()
    cmd = [exe, "--serve-web", "--bind", LOOPBACK, "--port", str(grpc_port)]
    cmd += ["--web-viewer-port", str(web_port)]
    env = {**os.environ, "RUST_LOG": "warn"}
    server = subprocess.Popen(
        cmd, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, env=env, preexec_fn=die_with_parent()
    )
    return server, web_port, grpc_port


def web_url(web_port: int, grpc_port: int) -> str:
    proxy = f"rerun+http://{LOOPBACK}:{grpc_port}/proxy"
    return f"http://{LOOPBACK}:{web_port}/?url={urllib.parse.quote(proxy, safe='')}"


def wait_listening(port: int, proc: subprocess.Popen[bytes], timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and proc.poll() is None:
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            s.settimeout(0.2)
            if s.connect_ex((LOOPBACK, port)) == 0:
                return True
        time.sleep(0.05)
    return False


class Sinks:
    """The sinks of one ``RecordingStream``; ``close()`` leaves a complete file behind."""

    def __init__(self, rec: rr.RecordingStream) -> None:
        self.rec = rec
        self.url: str | None = None  # the web viewer's address, with --web
        self.notes: list[str] = []  # what did not work, for stderr
        self._file: Path | None = None
        self._partial: Path | None = None
        self._server: subprocess.Popen[bytes] | None = None
        self._count = 0

    @property
    def active(self) -> bool:
        return self._count > 0

    def open(self, opts: SinkOptions) -> None:
        sinks: list[rr.FileSink | rr.GrpcSink] = []
        if opts.save is not None:
            self._file = opts.save.resolve()
            self._file.parent.mkdir(parents=True, exist_ok=True)
            self._partial = self._file.with_name(f".{self._file.name}.{os.getpid()}.partial")
            sinks.append(rr.FileSink(str(self._partial)))
        if opts.web:
            grpc = self._serve_web(opts)
            if grpc is not None:
                sinks.append(rr.GrpcSink(grpc))
        if opts.viewer:
            grpc = self._spawn_viewer()
            if grpc is not None:
                sinks.append(rr.GrpcSink(grpc))
        self._count = len(sinks)
        if sinks:
            self.rec.set_sinks(*sinks)

    def _serve_web(self, opts: SinkOptions) -> str | None:
        exe = rerun_executable()
        if exe is None:
            self.notes.append(
                "--web: the rerun executable is missing from the rerun-sdk install; not serving"
            )
            return None
        self._server, web_port, grpc_port = start_web_server(exe, opts.web_port, opts.grpc_port)
        if not (
            wait_listening(grpc_port, self._server, 15.0) and wait_listening(web_port, self._server, 5.0)
        ):
            self.notes.append(f"--web: the web viewer server did not start ({exe} --serve-web); not serving")
            self._stop_server()
            return None
        self.url = web_url(web_port, grpc_port)
        return f"rerun+http://{LOOPBACK}:{grpc_port}/proxy"

    def _spawn_viewer(self) -> str | None:
        if not has_display():
            self.notes.append(
                "--viewer: no display ($DISPLAY and $WAYLAND_DISPLAY are unset), so no native viewer; "
                "use --web to watch in a browser, or --save FILE.rrd and `rasteirinho view FILE.rrd` later"
            )
            return None
        port = free_port()
        try:
            rr.spawn(port=port, connect=False, executable_path=rerun_executable(), recording=self.rec)
        except (RuntimeError, OSError) as e:
            self.notes.append(f"--viewer: could not start the native viewer ({e}); going on without it")
            return None
        return f"rerun+http://{LOOPBACK}:{port}/proxy"

    def finish_file(self, keep: bool = True) -> Path | None:
        """Flush everything, finalize the file and move it into place (``keep``) or delete it (an
        empty recording must not replace a good one); returns the file kept."""
        if not self.active:
            return None
        try:
            self.rec.flush(timeout_sec=FLUSH_TIMEOUT)
        except RuntimeError as e:  # a live viewer went away: the file sink is flushed regardless
            self.notes.append(f"flush: {e}")
        if self._partial is None or self._file is None:
            return None
        # what `RecordingStream.__exit__` does: write the footer and close file sinks only
        rerun_bindings.finalize_deferred_sinks(recording=self.rec.to_native())
        partial, self._partial = self._partial, None
        if not keep:
            partial.unlink(missing_ok=True)
            return None
        fsync_path(partial)  # on disk before the rename, or a machine crash could leave FILE.rrd empty
        os.replace(partial, self._file)
        fsync_path(self._file.parent)  # and the rename itself
        return self._file

    def discard_file(self) -> None:
        self.finish_file(keep=False)

    def close(self) -> None:
        """Finish the file (if not yet), then close the live sinks and stop the web server."""
        self.finish_file()
        if self.active:
            self.rec.disconnect()
            self._count = 0
        self._stop_server()

    def _stop_server(self) -> None:
        if self._server is not None and self._server.poll() is None:
            self._server.terminate()
            try:
                self._server.wait(3.0)
            except subprocess.TimeoutExpired:
                self._server.kill()
                self._server.wait()
        self._server = None
