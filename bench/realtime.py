"""Lockstep throughput: ticks/s and real-time factor of real runs at --speed max, and the
per-tick cost split (world sensors, waiting on agents + messaging, physics), plus the agent
pipeline measured in-process so the wait can be split into agent compute and messaging.

    .venv/bin/python bench/realtime.py            # t3 (N=2) and a 10-agent scenario
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from rich.console import Console
from rich.table import Table

HERE = Path(__file__).parent


def run(source: str, duration: float) -> tuple[dict, float]:
    with tempfile.TemporaryDirectory() as d:
        cmd = [sys.executable, "-m", "experiments.cli", "run", source, "--quiet", "--out", d]
        cmd += ["--duration", str(duration), "--set", "world.map=" + ("lab" if source == "t3" else "empty")]
        t0 = time.monotonic()
        subprocess.run(cmd, check=True, stdin=subprocess.DEVNULL)
        elapsed = time.monotonic() - t0
        return json.loads((Path(d) / "result.json").read_text()), elapsed


def pipeline_us(source: str, ticks: int = 300) -> float:
    """Mean µs of one agent's pipeline.tick, stepped in-process against the world's Sim."""
    from agents import pipeline
    from agents.config import from_config
    from world.scenario import agent_config, load_scenario
    from world.sim import CommandIn, Sim

    s = load_scenario(source)
    sim = Sim(s)
    a = s.agents[0].id
    cfg = from_config(agent_config(s, a), sim.geometry.known())
    state = pipeline.initial_state(cfg)
    total = 0.0
    for _ in range(ticks):
        sense = sim.sense(a, {p: -1 for p in cfg.peers})
        t0 = time.perf_counter()
        state, out = pipeline.tick(state, sense, [], cfg)
        total += time.perf_counter() - t0
        sim.step({a: CommandIn(out.v, out.w, out.est, out.done)})
    return total / ticks * 1e6


def main() -> None:
    table = Table(title="lockstep throughput at --speed max (this machine)")
    for col in (
        "scenario",
        "agents",
        "ticks",
        "ticks/s",
        "real-time x",
        "sense us",
        "wait us",
        "physics us",
        "pipeline us/agent",
        "launch s",
    ):
        table.add_column(col, justify="right")
    for source, duration in (("t3", 60.0), (str(HERE / "ten_agents.toml"), 30.0)):
        result, elapsed = run(source, duration)
        tm = result["timing"]
        n = len(result["agents"])
        tps = result["ticks"] / result["wall_time"]
        dt = result["sim_time"] / result["ticks"]
        table.add_row(
            result["scenario"],
            str(n),
            str(result["ticks"]),
            f"{tps:.0f}",
            f"{tps * dt:.1f}",
            f"{tm['sense']:.0f}",
            f"{tm['wait']:.0f}",
            f"{tm['physics']:.0f}",
            f"{pipeline_us(source):.0f}",
            f"{elapsed - result['wall_time']:.2f}",
        )
    Console(width=160).print(table)


if __name__ == "__main__":
    main()
