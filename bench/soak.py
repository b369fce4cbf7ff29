"""Soak: many agents for a long simulated time at --speed max, through the real launcher.

Reports every process's resident memory over time (VmRSS from /proc, sampled every few seconds),
its growth after warm-up, the world's wall time per tick (p50/p90/p99/max), late commands, and
whether any telemetry or truth message on the reliable keys was lost (this process listens to
every ``telemetry/*`` and ``truth`` sample; it joins as an observer, so the first tick waits
for it).

    .venv/bin/python bench/soak.py                                # 30 agents, 600 s sim (~10 min)
    .venv/bin/python bench/soak.py --agents 10 --duration 20 --check   # the CI version (a test)

Agents start on a circle in an empty room and drive to the opposite point slowly enough
(v_max 0.04 m/s) that nobody arrives before the end: every tick has every agent driving.
``--check`` exits 1 unless the run completed with no late command, no refusal, no lost message
and every process exited with status 0; ``--json FILE`` writes the figures.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import zenoh

from comms import messages, session
from comms.keys import Keys
from experiments import launcher
from experiments.validate import validated

WARM_UP = 0.2  # fraction of the run's wall time before memory is taken as the baseline


def scenario_toml(n: int, duration: float, v_max: float = 0.04) -> str:
    size = 30.0
    r = 12.0
    c = size / 2
    lines = [
        'name = "soak"',
        f'description = "{n} agents crossing an empty room for {duration:.0f} s (soak benchmark)"',
        "seed = 1",
        f"duration = {duration}",
        "",
        "[world]",
        'map = "empty"',
        f"size = [{size}, {size}]",
        "",
        "[agent_defaults]",
        f"controller = {{ v_max = {v_max} }}",
    ]
    for i in range(n):
        a = 2 * math.pi * i / n
        x, y = c + r * math.cos(a), c + r * math.sin(a)
        gx, gy = c - r * math.cos(a), c - r * math.sin(a)
        lines += [
            "",
            "[[agents]]",
            f'id = "a{i}"',
            f"start = [{x:.3f}, {y:.3f}, {a + math.pi:.4f}]",
            f"goal = [{gx:.3f}, {gy:.3f}]",
        ]
    return "\n".join(lines) + "\n"


def rss_kib(pid: int) -> int | None:
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1])
    except OSError:
        return None
    return None


class Listener:
    """Counts every telemetry (per agent and tick) and truth sample of the run."""

    def __init__(self, endpoint: str, run: str) -> None:
        self.keys = Keys(run)
        self.telemetry: dict[str, set[int]] = {}
        self.truth: set[int] = set()
        self.bad = 0
        self._lock = threading.Lock()
        self.z = session.open_client_session(endpoint, timeout=60.0)
        self._subs = [
            self.z.declare_subscriber(self.keys.all_telemetry, self._on_telemetry),
            self.z.declare_subscriber(self.keys.truth, self._on_truth),
        ]
        self.token = self.z.liveliness().declare_token(self.keys.alive("viewer", "soak"))

    def _on_telemetry(self, sample: zenoh.Sample) -> None:
        try:
            m = messages.decode(sample.payload.to_bytes(), messages.Telemetry)
        except messages.DecodeError:
            self.bad += 1
            return
        with self._lock:
            self.telemetry.setdefault(m.agent, set()).add(m.tick)

    def _on_truth(self, sample: zenoh.Sample) -> None:
        m = messages.decode(sample.payload.to_bytes(), messages.Truth)
        with self._lock:
            self.truth.add(m.tick)

    def close(self) -> None:
        self.z.close()


def soak(n: int, duration: float, sample_every: float, workdir: Path) -> dict[str, Any]:
    source = workdir / "soak.toml"
    source.write_text(scenario_toml(n, duration))
    scenario = validated(str(source), ())
    req = launcher.RunRequest(source=str(source), out=workdir / "out", extra_world_args=("--observers", "1"))
    launch = launcher.Launch(req, scenario)
    launch.start()
    listener = Listener(launch.endpoint, req.run_id)
    samples: list[tuple[float, dict[str, int]]] = []
    stop = threading.Event()
    t0 = time.monotonic()

    def sample() -> None:
        while not stop.is_set():
            row = {name: rss_kib(p.pid) for name, p in launch.procs.items() if p.poll() is None}
            samples.append((time.monotonic() - t0, {k: v for k, v in row.items() if v is not None}))
            stop.wait(sample_every)

    sampler = threading.Thread(target=sample, daemon=True)
    sampler.start()
    try:
        outcome = launch.watch()
    finally:
        stop.set()
        sampler.join()
        launch.kill_all()
        listener.close()
    result = outcome.result or {}
    ticks = int(result.get("ticks", 0))
    lost_telemetry = {
        a.id: ticks - len(listener.telemetry.get(a.id, set()) & set(range(ticks))) for a in scenario.agents
    }
    return {
        "agents": n,
        "duration": duration,
        "status": outcome.status,
        "message": outcome.message,
        "exit_codes": {name: p.returncode for name, p in launch.procs.items()},
        "completed": result.get("completed"),
        "ticks": ticks,
        "wall_time": result.get("wall_time"),
        "ticks_per_s": result.get("ticks_per_s"),
        "tick_ms": result.get("tick_ms"),
        "late_commands": result.get("late_commands"),
        "rejected": result.get("rejected"),
        "agent_rejected": {a: m["rejected"] for a, m in result.get("agents", {}).items() if m["rejected"]},
        "collisions": result.get("collisions"),
        "lost_telemetry": {a: k for a, k in lost_telemetry.items() if k},
        "lost_truth": ticks - len(listener.truth & set(range(1, ticks + 1))),
        "undecodable": listener.bad,
        "memory": memory_summary(samples),
    }


def memory_summary(samples: list[tuple[float, dict[str, int]]]) -> dict[str, Any]:
    """Per process: RSS after warm-up and at the end [MiB], growth [%]; world and worst agent."""
    if len(samples) < 3:
        return {}
    end_t = samples[-1][0]
    warm = [row for t, row in samples if t >= WARM_UP * end_t]
    first, last = warm[0], warm[-1]
    growth = {
        name: 100.0 * (last[name] - first[name]) / first[name]
        for name in first
        if name in last and first[name]
    }
    worst = max((n for n in growth if n != "world"), key=lambda n: growth[n], default=None)
    return {
        "samples": len(samples),
        "world_mib": [round(first.get("world", 0) / 1024, 1), round(last.get("world", 0) / 1024, 1)],
        "world_growth_pct": round(growth.get("world", 0.0), 2),
        "worst_agent": worst,
        "worst_agent_growth_pct": round(growth[worst], 2) if worst else None,
        "agent_mib_median_end": round(statistics.median(v for n, v in last.items() if n != "world") / 1024, 1)
        if len(last) > 1
        else None,
        "max_growth_pct": round(max(growth.values()), 2) if growth else None,
        "series": [(round(t, 1), {k: round(v / 1024, 1) for k, v in row.items()}) for t, row in samples],
    }


def failures(r: dict[str, Any]) -> list[str]:
    bad = []
    if r["status"] != 0 or not r["completed"]:
        bad.append(f"run status {r['status']} completed {r['completed']}: {r['message']}")
    if any(code != 0 for code in r["exit_codes"].values()):
        bad.append(f"exit codes {r['exit_codes']}")
    if r["late_commands"]:
        bad.append(f"{r['late_commands']} late commands")
    if r["rejected"] or r["agent_rejected"]:
        bad.append(f"refusals {r['rejected']} {r['agent_rejected']}")
    if r["lost_telemetry"] or r["lost_truth"] or r["undecodable"]:
        bad.append(f"lost telemetry {r['lost_telemetry']}, truth {r['lost_truth']}, bad {r['undecodable']}")
    return bad


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--agents", type=int, default=30)
    ap.add_argument("--duration", type=float, default=600.0, help="[s] simulated")
    ap.add_argument("--sample", type=float, default=5.0, help="[s] wall time between memory samples")
    ap.add_argument("--check", action="store_true", help="exit 1 on any late command, loss or failure")
    ap.add_argument("--json", type=Path, help="write the figures here")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        r = soak(args.agents, args.duration, args.sample, Path(d))
    if args.json:
        args.json.write_text(json.dumps(r, indent=1))
    mem = r["memory"]
    print(
        f"{r['agents']} agents, {r['ticks']} ticks in {r['wall_time'] or 0:.1f} s wall "
        f"({r['ticks_per_s'] or 0:.1f} ticks/s); tick ms {r['tick_ms']}; late commands {r['late_commands']}; "
        f"refusals {r['rejected']} {r['agent_rejected']}; lost telemetry {r['lost_telemetry']}, "
        f"truth {r['lost_truth']}; collisions {r['collisions']}"
    )
    if mem:
        print(
            f"memory after warm-up -> end: world {mem['world_mib'][0]} -> {mem['world_mib'][1]} MiB "
            f"({mem['world_growth_pct']:+.1f}%), worst agent {mem['worst_agent']} "
            f"{mem['worst_agent_growth_pct']:+.1f}%, agent median at end {mem['agent_mib_median_end']} MiB, "
            f"{mem['samples']} samples"
        )
    bad = failures(r)
    for line in bad:
        print(f"FAIL: {line}", file=sys.stderr)
    return 1 if args.check and bad else 0


if __name__ == "__main__":
    sys.exit(main())
