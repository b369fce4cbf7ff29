"""What a user sees of a run: a rich progress bar while it runs, a metrics table after."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn
from rich.table import Table

from comms.schema import RunResult
from experiments import launcher
from world.scenario import Scenario

console = Console(stderr=True)


def run_with_progress(
    req: launcher.RunRequest, scenario: Scenario, quiet: bool = False
) -> launcher.RunOutcome:
    if quiet:
        return launcher.run(req, scenario)
    columns = (
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        TextColumn("{task.completed:.1f}/{task.total:.0f} s sim"),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
    )
    with Progress(*columns, console=console, transient=False) as bar:
        task = bar.add_task(f"{scenario.name} [{req.run_id}]", total=scenario.duration)
        outcome = launcher.run(req, scenario, on_progress=lambda t: bar.update(task, completed=t))
        if outcome.result is not None:
            bar.update(task, completed=outcome.result["sim_time"])
    return outcome


def _fmt(v: object) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.3f}"
    return str(v)


def print_result(result: dict[str, Any], elapsed: float, out: Path) -> None:
    r = RunResult.from_dict(result)
    out_console = Console(width=None if sys.stdout.isatty() else 160)
    table = Table(
        title=f"{r.scenario} seed {r.seed}: {r.ticks} ticks, "
        f"{r.sim_time:.1f} s sim in {r.wall_time or 0.0:.2f} s wall"
    )
    table.add_column("agent")
    for _, head in launcher.COLUMNS:
        table.add_column(head, justify="right")
    table.add_column("net sent/recv/drop", justify="right")
    for aid, m in r.agents.items():
        net = m["net"]
        table.add_row(
            aid,
            *(_fmt(m[c]) for c, _ in launcher.COLUMNS),
            f"{net['sent']}/{net['received']}/{net['dropped']}",
        )
    out_console.print(table)
    out_console.print(
        f"collisions {r.collisions}, late commands {r.late_commands}, "
        f"completed {_fmt(r.completed)}; trajectory sha256 {r.trajectory_sha256[:16]}…; "
        f"results in {out / 'result.json'}"
    )
    if r.timing:  # a run over processes: where the world's tick went
        lockstep = r.mode != "realtime"
        ms = {k: v / 1e3 for k, v in r.timing.items()}  # [us] -> [ms] per tick
        wait = "waiting for the agents' commands" if lockstep else "the rest of the period"
        bound = "; a lockstep tick waits at least one round trip to the farthest agent" if lockstep else ""
        out_console.print(
            f"world per tick: sensing {ms.get('sense', 0.0):.2f} ms, {wait} {ms.get('wait', 0.0):.2f} ms, "
            f"physics {ms.get('physics', 0.0):.2f} ms{bound}"
        )
