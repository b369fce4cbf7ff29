"""The pictures of ``rasteirinho compare``: every planner's trajectories over one map, and a bar
per planner for each metric with its 95% interval (Wilson for rates, Student t for means).

The trajectories are of one member per planner (the first seed, the further axes at their first
values): kept by the local engine, or replayed in-process (``experiments.local.run_local``) with
the replay's hash checked against the run's ``trajectory_sha256`` in ``runs.csv``.
"""

from __future__ import annotations

import io
import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from comms.osutil import write_atomic

if TYPE_CHECKING:
    from experiments.compare import CompareSpec, Row

COLORS = (
    "tab:blue",
    "tab:orange",
    "tab:green",
    "tab:red",
    "tab:purple",
    "tab:brown",
    "tab:pink",
    "tab:gray",
    "tab:olive",
    "tab:cyan",
)


def _save(fig: object, path: Path) -> None:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)  # type: ignore[attr-defined]
    write_atomic(path, buf.getvalue())


def representative(
    spec: CompareSpec, source: str, sets: Sequence[str], out: Path
) -> dict[str, dict[str, list]]:
    """Per planner its member's trajectories {agent: [(x, y), ...]}; empty when a replay differs."""
    from experiments.compare import read_runs
    from experiments.local import run_local
    from experiments.sweep import expand, parse_axes
    from experiments.validate import validated

    axes = parse_axes(sets, source)
    # by the axes' values, not the point id: a compare rerun with other planner tables reuses ids
    runs = {(tuple(r.get(a.key, "") for a in axes), r["seed"]): r for r in read_runs(out / "runs.csv")}
    found: dict[str, dict[str, list]] = {}
    for point in expand(axes):
        if any(v != a.values[0] for v, a in zip(point.values[1:], axes[1:], strict=True)):
            continue
        planner = spec.planners[axes[0].values.index(point.values[0])]
        name = f"{point.id}-s{spec.seed_base}"
        kept = out / "traj" / f"{name}.json"
        want = runs.get((point.values, str(spec.seed_base)), {}).get("trajectory_sha256")
        if kept.exists():
            data = json.loads(kept.read_text())
            if want in (None, data["sha256"]):
                found[planner] = data["trajectories"]
                continue
        run = run_local(validated(source, (*point.overrides(axes), f"seed={spec.seed_base}")))
        if want is not None and run.result["trajectory_sha256"] != want:
            print(
                f"rasteirinho: warning: the replay of {out.name} {name} differs from its run", file=sys.stderr
            )
            return {}
        found[planner] = {a: [p[:2] for p in tr] for a, tr in run.trajectories.items()}
    return found


def trajectories(spec: CompareSpec, source: str, sets: Sequence[str], out: Path, png: Path) -> bool:
    """Draw ``png``; False when a replay did not match its run (nothing drawn)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.patches import Circle
    from matplotlib.patches import Polygon as Patch

    from experiments.validate import validated
    from world import maps

    tracks = representative(spec, source, sets, out)
    if not tracks:
        return False
    scenario = validated(source, (f"seed={spec.seed_base}",))
    geometry = maps.build(scenario)
    fig = Figure(figsize=(10, 7), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    for shape in geometry.shapes:
        color = "black" if shape.mapped else "darkorange"
        if isinstance(shape, maps.Polygon):
            ax.add_patch(Patch(shape.points, closed=True, color=color))
        else:
            ax.add_patch(Circle(shape.center, shape.radius, color=color))
    for m in scenario.movers:
        ax.plot([p[0] for p in m.path], [p[1] for p in m.path], "--", color="magenta", lw=1)
    for i, (planner, by_agent) in enumerate(tracks.items()):
        for k, tr in enumerate(by_agent.values()):
            ax.plot(
                [p[0] for p in tr],
                [p[1] for p in tr],
                color=COLORS[i % len(COLORS)],
                lw=1.3,
                alpha=0.85,
                label=planner if k == 0 else None,
            )
    for a in scenario.agents:
        ax.plot(*a.start[:2], "o", color="green", ms=4)
        ax.add_patch(Circle(a.goal, 0.2, fill=False, color="red", lw=1.5))
    x0, y0, x1, y1 = geometry.bounds
    ax.set_xlim(x0 - 0.3, x1 + 0.3)
    ax.set_ylim(y0 - 0.3, y1 + 0.3)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.legend(loc="upper right", fontsize=8)
    ax.set_title(
        f"{scenario.name}, seed {spec.seed_base}: one member per planner (people dashed)", fontsize=9
    )
    _save(fig, png)
    return True


def bars(rows: Sequence[Row], name: str, png: Path) -> None:
    """A subplot per metric, a bar per planner (grouped by the further axes' values)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from experiments.compare import METRICS

    planners = list(dict.fromkeys(r.planner for r in rows))
    groups = list(dict.fromkeys(r.others for r in rows))
    cols = 4
    fig = Figure(figsize=(16, 3.6 * math.ceil(len(METRICS) / cols)), layout="constrained")
    FigureCanvasAgg(fig)
    width = 0.8 / len(groups)
    for k, (col, head, kind, over) in enumerate(METRICS):
        ax = fig.add_subplot(math.ceil(len(METRICS) / cols), cols, k + 1)
        for g, group in enumerate(groups):
            est = [
                next(r for r in rows if r.planner == p and r.others == group).estimates[col] for p in planners
            ]
            xs = [i + (g - (len(groups) - 1) / 2) * width for i in range(len(planners))]
            ys = [0.0 if math.isnan(e.mean) else e.mean for e in est]
            lo = [0.0 if math.isnan(e.low) else e.mean - e.low for e in est]
            hi = [0.0 if math.isnan(e.high) else e.high - e.mean for e in est]
            label = ", ".join(group) if group else None
            ax.bar(xs, ys, width=width, yerr=[lo, hi], capsize=3, color=COLORS[g % len(COLORS)], label=label)
        ax.set_xticks(range(len(planners)), planners, rotation=30, fontsize=8)
        if kind == "rate":
            ax.set_ylim(0.0, 1.05)
        note = ", successful runs" if over != "all" else ""
        method = {"rate": "Wilson", "count": "bootstrap"}.get(kind, "t")
        ax.set_title(f"{head} ({method} 95%{note})", fontsize=9)
        ax.grid(axis="y", alpha=0.3)
        if groups[0] and k == 0:
            ax.legend(fontsize=7)
    fig.suptitle(f"{name}: planners compared (no bar: no data)")
    _save(fig, png)
