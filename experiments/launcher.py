"""Start one run as real OS processes (one world, one per agent), watch it, stop it cleanly.

Children get their own process group and a parent-death signal, so Ctrl-C, SIGTERM or the
launcher dying leaves no process behind; the world writes ``result.json`` atomically itself, so a
killed launcher never takes a finished result with it.
"""

from __future__ import annotations

import contextlib
import ctypes
import json
import os
import secrets
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from comms import session
from world.scenario import Scenario

PR_SET_PDEATHSIG = 1
GRACE = 2.0  # [s] between SIGTERM and SIGKILL when stopping children


def _die_with_parent() -> None:  # runs in the child between fork and exec
    with contextlib.suppress(OSError):
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)


@dataclass(frozen=True)
class RunRequest:
    source: str  # built-in name or .toml path
    overrides: tuple[str, ...] = ()
    out: Path = Path("out")
    speed: float | None = None  # None = as fast as possible
    run_id: str = field(default_factory=lambda: "r" + secrets.token_hex(4))
    host: str = session.LOOPBACK
    extra_world_args: tuple[str, ...] = ()
    viz_args: tuple[str, ...] = ()  # when given, a viewer bridge runs with these flags (viz.bridge)


@dataclass
class RunOutcome:
    status: int  # 0 completed, 1 failure, 130 interrupted
    result: dict[str, Any] | None
    message: str = ""
    processes: list[subprocess.Popen[bytes]] = field(default_factory=list)


def cli_command(*args: str) -> list[str]:
    return [sys.executable, "-m", "experiments.cli", *args]


class Launch:
    """One run in flight: spawns, watches and stops its processes."""

    def __init__(self, req: RunRequest, scenario: Scenario) -> None:
        self.req, self.scenario = req, scenario
        self.port = session.free_port(req.host)
        self.endpoint = session.endpoint(req.host, self.port)
        self.out = req.out
        self.procs: dict[str, subprocess.Popen[bytes]] = {}
        self._stopping = threading.Event()

    def _spawn(self, name: str, args: list[str], stdout: int | None = None) -> subprocess.Popen[bytes]:
        log = open(self.out / f"{name}.log", "wb")  # noqa: SIM115 - closed by the child's exit
        p = subprocess.Popen(
            args,
            stdout=stdout if stdout is not None else log,
            stderr=log,
            stdin=subprocess.DEVNULL,
            start_new_session=True,
            preexec_fn=_die_with_parent,
        )
        log.close()
        self.procs[name] = p
        return p

    def start(self) -> subprocess.Popen[bytes]:
        self.out.mkdir(parents=True, exist_ok=True)
        r = self.req
        world_args = [
            "world",
            r.source,
            "--run",
            r.run_id,
            "--listen",
            self.endpoint,
            "--progress",
            "--no-validate",
        ]
        world_args += ["--result", str(self.out / "result.json")]
        for o in r.overrides:
            world_args += ["--set", o]
        if r.speed is not None:
            world_args += ["--speed", str(r.speed)]
        world_args += list(r.extra_world_args)
        if r.viz_args:
            world_args += ["--observers", "1"]
            bridge = [sys.executable, "-m", "viz.bridge", "--run", r.run_id, "--connect", self.endpoint]
            self._spawn("viz", [*bridge, *r.viz_args])
        world = self._spawn("world", cli_command(*world_args), stdout=subprocess.PIPE)
        for a in self.scenario.agents:
            self._spawn(
                f"agent-{a.id}",
                cli_command("agent", "--run", r.run_id, "--id", a.id, "--connect", self.endpoint),
            )
        return world

    def watch(self, on_progress: Callable[[float], None] | None = None) -> RunOutcome:
        world = self.procs["world"]
        assert world.stdout is not None
        for line in world.stdout:  # "t <sim time>" lines until the world exits
            parts = line.split()
            if on_progress and len(parts) == 2 and parts[0] == b"t":
                on_progress(float(parts[1]))
        status = world.wait()
        self._reap(timeout=5.0)
        result_path = self.out / "result.json"
        result = json.loads(result_path.read_text()) if result_path.exists() else None
        if self._stopping.is_set():
            return RunOutcome(130, result, "interrupted", list(self.procs.values()))
        if status != 0 or result is None:
            tail = _tail(self.out / "world.log")
            return RunOutcome(
                1, result, f"world exited with status {status}: {tail}", list(self.procs.values())
            )
        bad = {
            n: p.returncode for n, p in self.procs.items() if n != "world" and p.returncode not in (0, None)
        }
        msg = f"agents exited with {bad}" if bad else ""
        return RunOutcome(0, result, msg, list(self.procs.values()))

    def _reap(self, timeout: float) -> None:
        deadline = time.monotonic() + timeout
        for p in self.procs.values():
            with contextlib.suppress(subprocess.TimeoutExpired):
                p.wait(max(0.0, deadline - time.monotonic()))
        self.kill_all()

    def stop(self) -> None:
        """Ask every child to stop (SIGTERM), then kill what is left after a grace period."""
        self._stopping.set()
        for p in self.procs.values():
            _signal(p, signal.SIGTERM)
        deadline = time.monotonic() + GRACE
        for p in self.procs.values():
            with contextlib.suppress(subprocess.TimeoutExpired):
                p.wait(max(0.0, deadline - time.monotonic()))
        self.kill_all()

    def kill_all(self) -> None:
        for p in self.procs.values():
            if p.poll() is None:
                _signal(p, signal.SIGKILL)
                p.wait()


def _signal(p: subprocess.Popen[bytes], sig: int) -> None:
    with contextlib.suppress(ProcessLookupError):
        os.killpg(p.pid, sig)


def _tail(path: Path, lines: int = 3) -> str:
    try:
        text = path.read_text(errors="replace").strip().splitlines()
    except OSError:
        return ""
    return " | ".join(text[-lines:])


def run(
    req: RunRequest, scenario: Scenario, on_progress: Callable[[float], None] | None = None
) -> RunOutcome:
    """Launch, watch and clean up one run; SIGINT/SIGTERM stop it with no process left."""
    launch = Launch(req, scenario)
    previous: dict[int, Any] = {}

    def handler(signum: int, frame: object) -> None:
        threading.Thread(target=launch.stop, daemon=True).start()

    in_main = threading.current_thread() is threading.main_thread()
    if in_main:
        for sig in (signal.SIGINT, signal.SIGTERM):
            previous[sig] = signal.signal(sig, handler)
    try:
        launch.start()
        return launch.watch(on_progress)
    finally:
        launch.kill_all()
        if in_main:
            for sig, h in previous.items():
                signal.signal(sig, h)


def summarize(result: dict[str, Any]) -> list[tuple[str, Sequence[object]]]:
    """Rows of the metrics table: (agent id, values in ``COLUMNS`` order)."""
    rows = []
    for aid, m in result["agents"].items():
        rows.append((aid, [m[c] for c, _ in COLUMNS]))
    return rows


COLUMNS = (
    ("arrived", "arrived"),
    ("time_to_goal", "time to goal [s]"),
    ("path_length", "path [m]"),
    ("min_clearance", "min clearance [m]"),
    ("min_agent_distance", "min agent dist [m]"),
    ("collisions", "collisions"),
    ("iae", "IAE [m s]"),
    ("avg_speed", "avg speed [m/s]"),
    ("loc_rmse", "loc RMSE [m]"),
)
