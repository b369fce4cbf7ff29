"""Real processes for fault and intruder tests: a world and agents started by hand on a free
loopback port (``rasteirinho world`` / ``rasteirinho agent``), a ground-truth listener, and /proc
helpers. Every process started here is stopped by pid when the test ends."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import zenoh
from support import cli

from comms import messages, session
from comms.keys import Keys

ROOT = Path(__file__).resolve().parent.parent


def popen(args: Sequence[str], log: Path | None = None, **kw: Any) -> subprocess.Popen[bytes]:
    sink = open(log, "wb") if log is not None else contextlib.nullcontext(subprocess.DEVNULL)  # noqa: SIM115
    with sink as out:  # closed here once the child has its own copy
        return subprocess.Popen(
            list(args), cwd=ROOT, stdin=subprocess.DEVNULL, stdout=kw.pop("stdout", out), stderr=out, **kw
        )


class ManualRun:
    """One world and its agents, started by hand; ``t`` follows the world's progress lines."""

    def __init__(
        self,
        tmp: Path,
        scenario: str = "t3",
        agents: Sequence[str] = ("a", "b"),
        run: str = "rfault",
        world_args: Sequence[str] = (),
        agent_args: Sequence[str] = (),
    ) -> None:
        self.tmp, self.run, self.ids = tmp, run, list(agents)
        tmp.mkdir(parents=True, exist_ok=True)
        self.endpoint = session.endpoint(session.LOOPBACK, session.free_port(udp=True))  # realtime: UDP too
        self.result_path = tmp / "result.json"
        self.agent_args = list(agent_args)
        self.t = 0.0
        self._progress = threading.Condition()
        self.world = popen(
            cli(
                "world", scenario, "--run", run, "--listen", self.endpoint, "--progress",
                "--result", str(self.result_path), *world_args,
            ),
            log=None,
            stdout=subprocess.PIPE,
        )  # fmt: skip
        threading.Thread(target=self._read, daemon=True).start()
        self.agents = {a: self.spawn_agent(a) for a in self.ids}
        self.others: list[subprocess.Popen[bytes]] = []

    def spawn_agent(self, aid: str, tag: str = "") -> subprocess.Popen[bytes]:
        args = cli("agent", "--run", self.run, "--id", aid, "--connect", self.endpoint, *self.agent_args)
        return popen(args, log=self.tmp / f"agent-{aid}{tag}.log")

    def _read(self) -> None:
        assert self.world.stdout is not None
        for line in self.world.stdout:
            parts = line.split()
            if len(parts) == 2 and parts[0] == b"t":
                with self._progress:
                    self.t = float(parts[1])
                    self._progress.notify_all()
        with self._progress:
            self.t = float("inf")
            self._progress.notify_all()

    def wait_sim(self, t: float, timeout: float = 60.0) -> None:
        with self._progress:
            if not self._progress.wait_for(lambda: self.t >= t, timeout):
                raise TimeoutError(f"the world did not reach t = {t} s")
            if self.t == float("inf"):
                raise RuntimeError("the world ended first")

    def finish(self, timeout: float = 120.0) -> dict[str, Any]:
        self.world.wait(timeout)
        return json.loads(self.result_path.read_text())

    def close(self) -> None:
        for p in [self.world, *self.agents.values(), *self.others]:
            if p.poll() is None:
                with contextlib.suppress(ProcessLookupError):
                    os.kill(p.pid, signal.SIGCONT)
                    p.kill()
            with contextlib.suppress(subprocess.TimeoutExpired):
                p.wait(5)


class TruthLog:
    """Listens to a run's ``truth`` from its own Zenoh client: true poses per tick."""

    def __init__(self, run: str, endpoint: str) -> None:
        self.poses: dict[int, dict[str, tuple[float, ...]]] = {}
        self._z = session.open_client_session(endpoint, timeout=30.0)
        self._sub = self._z.declare_subscriber(Keys(run).truth, self._on)

    def _on(self, sample: zenoh.Sample) -> None:
        m = messages.decode(sample.payload.to_bytes(), messages.Truth)
        self.poses[m.tick] = m.poses

    def close(self) -> None:
        self._z.close()


def descendants(pid: int) -> set[int]:
    """Every live descendant of ``pid`` (from /proc)."""
    kids: dict[int, list[int]] = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as f:
                    ppid = int(f.read().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            kids.setdefault(ppid, []).append(int(entry))
    out, todo = set(), [pid]
    while todo:
        for c in kids.get(todo.pop(), []):
            out.add(c)
            todo.append(c)
    return out


def alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def cmdline(pid: int) -> list[str]:
    """A process's command line, word by word (an agent forked from the run's template carries
    its command line as one title string: experiments.forkserver)."""
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            return [w for a in f.read().split(b"\0") if a for w in a.decode().split()]
    except OSError:
        return []


def wait_gone(pids: Sequence[int], timeout: float) -> list[int]:
    """Poll until every pid has exited; returns those still alive after ``timeout`` [s]."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and any(alive(p) for p in pids):
        time.sleep(0.02)
    return [p for p in pids if alive(p)]


def kill_all(pids: Sequence[int]) -> None:
    for p in pids:
        with contextlib.suppress(ProcessLookupError):
            os.kill(p, signal.SIGKILL)
