"""Throughput of t3 at --speed max with no viewer vs with --save FILE.rrd, side by side.

Runs the real command (world, agents and, with --save, the viewer bridge as processes), alternating
the two settings so that machine load drifts hit both alike, and reads ``ticks_per_s`` from each
run's result.json. The target: saving costs under 20% of throughput.

    .venv/bin/python bench/viz.py [--repeat 3] [--scenario t3] [--duration S]
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path


def run(scenario: str, out: Path, save: Path | None, duration: float | None) -> dict:
    cmd = [
        sys.executable,
        "-m",
        "experiments.cli",
        "run",
        scenario,
        "--quiet",
        "--speed",
        "max",
        "--out",
        str(out),
    ]
    if duration is not None:
        cmd += ["--duration", str(duration)]
    if save is not None:
        cmd += ["--save", str(save)]
    p = subprocess.run(cmd, capture_output=True, text=True, stdin=subprocess.DEVNULL, timeout=600)
    if p.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} failed ({p.returncode}): {p.stderr.strip()[-500:]}")
    result = json.loads((out / "result.json").read_text())
    viz_log = out / "viz.log"
    result["_viz"] = viz_log.read_text().strip().splitlines()[-1] if viz_log.exists() else ""
    result["_rrd_bytes"] = save.stat().st_size if save is not None else 0
    return result


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--scenario", default="t3")
    ap.add_argument(
        "--duration", type=float, default=None, help="simulated seconds (default: the scenario's)"
    )
    args = ap.parse_args()
    rates: dict[str, list[float]] = {"no viewer": [], "--save": []}
    notes: list[str] = []
    with tempfile.TemporaryDirectory(prefix="bench-viz-") as tmp:
        for i in range(args.repeat):
            base = run(args.scenario, Path(tmp, f"plain{i}"), None, args.duration)
            saved = run(args.scenario, Path(tmp, f"save{i}"), Path(tmp, f"save{i}", "x.rrd"), args.duration)
            if base["trajectory_sha256"] != saved["trajectory_sha256"]:
                notes.append(f"run {i}: trajectories differ with --save (viewing changed the simulation)")
            rates["no viewer"].append(base["ticks_per_s"])
            rates["--save"].append(saved["ticks_per_s"])
            notes.append(f"run {i}: {saved['_viz']} ({saved['_rrd_bytes'] / 1e6:.1f} MB recording)")
        ticks = base["ticks"]
    plain, save = statistics.median(rates["no viewer"]), statistics.median(rates["--save"])
    print(f"{args.scenario}, {ticks} ticks, --speed max, median of {args.repeat} runs each (ticks/s)")
    print(f"{'':12}{'no viewer':>12}{'--save':>12}")
    for i in range(args.repeat):
        print(f"{'run ' + str(i):12}{rates['no viewer'][i]:12.1f}{rates['--save'][i]:12.1f}")
    print(f"{'median':12}{plain:12.1f}{save:12.1f}")
    print(f"saving costs {100.0 * (1.0 - save / plain):.1f}% of throughput (target < 20%)")
    for n in notes:
        print(n)
    return 0


if __name__ == "__main__":
    sys.exit(main())
