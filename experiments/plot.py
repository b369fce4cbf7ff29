"""A run as a picture, like the paper's Figures 7-25: the map, each agent's trajectory, its start
(green) and goal (red), unmapped obstacles (orange) and the people's paths (dashed).

The trajectories come from replaying the scenario in one process (``experiments.local``), which
is the same run bit for bit: the replay's trajectory hash is checked against the real run's.
"""

from __future__ import annotations

import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from experiments.local import LocalRun, run_local
from world import maps
from world.scenario import Scenario

COLORS = ("tab:blue", "tab:orange", "tab:green", "tab:purple", "tab:brown", "tab:pink", "tab:gray")


def draw(scenario: Scenario, run: LocalRun, out: Path) -> Path:
    geometry = maps.build(scenario)
    fig, ax = plt.subplots(figsize=(11, 6.5))
    for shape in geometry.shapes:
        color = "black" if shape.mapped else "darkorange"
        if isinstance(shape, maps.Polygon):
            xs, ys = zip(*(shape.points + shape.points[:1]), strict=True)
            ax.fill(xs, ys, color=color)
        else:
            ax.add_patch(plt.Circle(shape.center, shape.radius, color=color))
    for m in scenario.movers:
        xs, ys = zip(*m.path, strict=True)
        ax.plot(xs, ys, "--", color="magenta", lw=1, label=f"person {m.id}")
    for i, a in enumerate(scenario.agents):
        tr = run.trajectories[a.id]
        color = COLORS[i % len(COLORS)]
        ax.plot([p[0] for p in tr], [p[1] for p in tr], color=color, lw=1.5, label=f"agent {a.id}")
        ax.plot(*a.start[:2], "o", color="green")
        ax.add_patch(plt.Circle(a.goal, 0.15, fill=False, color="red", lw=2))
    x0, y0, x1, y1 = geometry.bounds
    ax.set_xlim(x0 - 0.5, x1 + 0.5)
    ax.set_ylim(y0 - 0.5, y1 + 0.5)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(f"{scenario.name} (seed {scenario.seed}): {scenario.description}", fontsize=9)
    ax.legend(loc="upper right", fontsize=8)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.{os.getpid()}.tmp.png")
    fig.savefig(tmp, dpi=90, bbox_inches="tight")
    plt.close(fig)
    os.replace(tmp, out)
    return out


def plot_scenario(scenario: Scenario, out: Path, expect_sha256: str | None = None) -> tuple[Path, bool]:
    """Replay and draw; returns the PNG and whether the replay matched ``expect_sha256``."""
    run = run_local(scenario)
    same = expect_sha256 is None or run.result["trajectory_sha256"] == expect_sha256
    return draw(scenario, run, out), same
