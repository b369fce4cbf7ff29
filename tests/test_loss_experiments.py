"""The lossy network as an experiment (PAPER.md T8 and its conclusions), over real processes."""

from __future__ import annotations

import csv
import math
import subprocess
import sys
from pathlib import Path

from scipy.stats import norm
from support import rasteirinho


def test_observed_loss_matches_the_configured_loss(tmp_path: Path) -> None:
    p = 0.3
    r = rasteirinho(
        "run", "t3", "--quiet", "--set", f"comms.pose.loss={p}", "--set", "duration=150", out=tmp_path
    )
    assert r.status == 0, r.stderr
    for me, peer in (("a", "b"), ("b", "a")):
        link = r.result["agents"][me]["net"]["links"][peer]["pose"]
        n, delivered = link["received"], link["delivered"]
        assert n > 300
        half = norm.ppf(0.995) * math.sqrt(p * (1 - p) / n)  # binomial 99% interval
        assert abs((1 - delivered / n) - p) <= half, (link, half)


def test_total_loss_crashes_nothing_and_the_map_is_still_avoided(tmp_path: Path) -> None:
    r = rasteirinho(
        "run",
        "t4",
        "--quiet",
        "--set",
        "comms.pose.loss=1.0",
        "--set",
        "comms.obstacle.loss=1.0",
        out=tmp_path,
    )
    assert r.status == 0, r.stderr
    assert r.result["completed"]
    for m in r.result["agents"].values():
        assert m["net"]["dropped"] == m["net"]["received"] > 0  # everything heard, nothing delivered
        assert m["min_clearance"] > 0.0  # never touched a wall or the work cell


def _sweep(tmp: Path, scenario: str, key: str, values: str, seeds: int) -> dict[str, float]:
    out = tmp / scenario
    cmd = [sys.executable, "-m", "experiments.cli", "sweep", scenario, "--set", f"{key}={values}"]
    cmd += ["--seeds", str(seeds), "--seed-base", "1", "--jobs", "2", "--out", str(out), "--quiet"]
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=400, stdin=subprocess.DEVNULL)
    assert p.returncode == 0, p.stderr
    rates: dict[str, list[float]] = {}
    with open(out / "runs.csv") as f:
        for row in csv.DictReader(f):
            rates.setdefault(row[key], []).append(float(row["b.collisions"] != "0"))
    return {k: sum(v) / len(v) for k, v in rates.items()}


def test_losing_obstacle_messages_causes_collisions_losing_poses_does_not(tmp_path: Path) -> None:
    """The paper's conclusion: B, blind to the obstacle A shares, hits it more often as obstacle
    messages are lost; losing pose messages (the camera still sees the other robot) costs less."""
    obstacle = _sweep(tmp_path, "t8", "comms.obstacle.loss", "0,0.9", seeds=6)
    pose = _sweep(tmp_path, "t8-pose", "comms.pose.loss", "0.9", seeds=6)
    print(f"B collision rate: obstacle loss {obstacle}, pose loss {pose}")
    assert obstacle["0.9"] > obstacle["0"]
    assert pose["0.9"] < obstacle["0.9"]
