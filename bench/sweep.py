"""Benchmark of `rasteirinho sweep`: wall time of a loss-levels × seeds sweep, and the per-run split.

Per run (from runs.csv): startup = launch to the first tick seen by the launcher (process spawn,
imports, Zenoh sessions, agents joining and fetching their config); simulation = the world's
``wall_time`` (its lockstep loop); teardown = the rest of the launcher's elapsed time (agents
leaving, result written, processes reaped).

Run: .venv/bin/python bench/sweep.py [SCENARIO] [--key comms.pose.loss] [--levels 0,0.25,0.5,0.75,1]
     [--seeds 10] [--jobs 2] [--duration S]
(default scenario t3; for t8 use --key comms.obstacle.loss)
"""

from __future__ import annotations

import argparse
import csv
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def _stats(xs: list[float]) -> str:
    if not xs:
        return "-"
    return f"mean {statistics.fmean(xs):6.2f}  median {statistics.median(xs):6.2f}  max {max(xs):6.2f}"


def main(scenario: str, key: str, levels: str, seeds: int, jobs: int, duration: float | None) -> int:
    with tempfile.TemporaryDirectory(prefix="bench-sweep-") as tmp:
        out = Path(tmp) / "sweep"
        cmd = [sys.executable, "-m", "experiments.cli", "sweep", scenario, "--set", f"{key}={levels}"]
        if duration is not None:
            cmd += ["--set", f"duration={duration}"]
        cmd += ["--seeds", str(seeds), "--jobs", str(jobs), "--out", str(out), "--quiet"]
        start = time.monotonic()
        p = subprocess.run(cmd, stdin=subprocess.DEVNULL, capture_output=True, text=True)
        total = time.monotonic() - start  # [s]
        if p.returncode not in (0, 1):
            print(p.stderr, file=sys.stderr)
            return p.returncode
        with open(out / "runs.csv", newline="") as f:
            rows = list(csv.DictReader(f))
    ok = [r for r in rows if r["status"] == "0" and r["startup_time"]]
    startup = [float(r["startup_time"]) for r in ok]
    sim = [float(r["wall_time"]) for r in ok]
    run = [float(r["run_wall_time"]) for r in ok]
    teardown = [w - s - m for w, s, m in zip(run, startup, sim, strict=True)]
    sim_time = [float(r["sim_time"]) for r in ok]
    n_levels = len(levels.split(","))
    print(f"sweep {scenario}: {key} x {n_levels} levels x {seeds} seeds = {len(rows)} runs, --jobs {jobs}")
    print(f"total wall time      {total:7.1f} s  ({len(rows) - len(ok)} run(s) failed)")
    print(f"per run  startup     {_stats(startup)} s")
    print(f"         simulation  {_stats(sim)} s  (sim time {_stats(sim_time)} s)")
    print(f"         teardown    {_stats(teardown)} s")
    print(f"         launcher    {_stats(run)} s")
    if run:
        print(f"parallel efficiency  {sum(run) / total / jobs:7.2f}  (sum of run times / wall / jobs)")
        print(f"sim speed            {sum(sim_time) / sum(sim):7.1f} x real time per run")
    return 0


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenario", nargs="?", default="t3")
    ap.add_argument("--key", default="comms.pose.loss", help="the swept loss key")
    ap.add_argument("--levels", default="0,0.25,0.5,0.75,1", help="comma-separated loss levels")
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--duration", type=float, help="override the simulated time limit [s]")
    a = ap.parse_args()
    sys.exit(main(a.scenario, a.key, a.levels, a.seeds, a.jobs, a.duration))
