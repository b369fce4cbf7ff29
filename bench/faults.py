"""Failure detection times over real processes on loopback (docs/security.md, "Process faults").

- agent killed: wall time from ``SIGKILL`` of one agent to the world's ``crashed`` event (the
  world stamps the moment its liveliness token went);
- world killed: wall time from ``SIGKILL`` of the world to every agent's exit (polled in /proc),
  and the agents' exit statuses.

    .venv/bin/python bench/faults.py [--trials 10]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from comms import session

ROOT = Path(__file__).resolve().parent.parent


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "experiments.cli", *args]


def _start(tmp: Path, run: str) -> tuple[subprocess.Popen[str], list[subprocess.Popen[bytes]], Path]:
    ep = session.endpoint(session.LOOPBACK, session.free_port())
    result = tmp / f"{run}.json"
    world = subprocess.Popen(
        _cli("world", "t3", "--run", run, "--listen", ep, "--speed", "2", "--duration", "10", "--progress",
             "--result", str(result)),
        cwd=ROOT, stdout=subprocess.PIPE, stdin=subprocess.DEVNULL, text=True,
    )  # fmt: skip
    agents = [
        subprocess.Popen(
            _cli("agent", "--run", run, "--id", a, "--connect", ep),
            cwd=ROOT,
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        for a in ("a", "b")
    ]
    assert world.stdout is not None
    for line in world.stdout:  # until 2 s of sim have run
        if line.startswith("t ") and float(line.split()[1]) >= 2.0:
            break
    return world, agents, result


def agent_kill(tmp: Path, i: int) -> float:
    world, agents, result = _start(tmp, f"bka{i}")
    t0 = time.time()
    agents[0].kill()
    world.communicate()  # the run goes on without it, to the end
    agents[1].wait(60)
    agents[0].wait()
    events = json.loads(result.read_text())["events"]
    (crash,) = [e for e in events if e["event"] == "crashed"]
    return crash["wall"] - t0


def world_kill(tmp: Path, i: int) -> tuple[float, list[int | None]]:
    world, agents, _ = _start(tmp, f"bkw{i}")
    t0 = time.monotonic()
    world.kill()
    world.communicate()
    gone: dict[int, float] = {}
    while len(gone) < len(agents) and time.monotonic() - t0 < 10:
        for k, p in enumerate(agents):
            if k not in gone and p.poll() is not None:
                gone[k] = time.monotonic() - t0
        time.sleep(0.002)
    for p in agents:
        if p.poll() is None:
            p.kill()
    return max(gone.values()) if len(gone) == len(agents) else float("inf"), [p.wait() for p in agents]


def _stats(xs: list[float]) -> str:
    ms = [x * 1e3 for x in xs]
    med = statistics.median(ms)
    return f"min {min(ms):.1f} ms, median {med:.1f} ms, max {max(ms):.1f} ms ({len(ms)} trials)"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--trials", type=int, default=10)
    args = ap.parse_args()
    os.chdir(ROOT)
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        crash = [agent_kill(tmp, i) for i in range(args.trials)]
        worlds = [world_kill(tmp, i) for i in range(args.trials)]
    print(f"agent SIGKILL -> world's crashed event: {_stats(crash)}")
    print(f"world SIGKILL -> last agent exited:     {_stats([w for w, _ in worlds])}")
    print(f"agent exit statuses after the world died: {sorted({s for _, st in worlds for s in st})}")


if __name__ == "__main__":
    main()
