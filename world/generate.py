"""Seeded local-minimum scenarios: ``rasteirinho scenarios generate KIND --seed N [--out FILE]``.

Potential-field planners stop where attraction and repulsion cancel (Koren & Borenstein,
"Potential field methods and their inherent limitations for mobile robot navigation", ICRA
1991). Each kind below puts the goal behind such a place, with the geometry drawn from the seed
(``numpy.random.default_rng((seed, STREAM))``), in the middle of an empty walled 18 m x 18 m
room; every obstacle is mapped (in the known map) so every planner sees it:

- ``u-trap``: a U open towards the robot, inner width 1.0-2.5 m, depth 0.8-2.0 m, its axis
  turned by -30..30 deg from the start-goal line; the robot starts 1.5 m in front of its mouth.
- ``gap-wall``: a wall across the room with one gap 0.2-1.0 m wide (the robot is 0.4 m across:
  narrower or wider than it), 0-1 m off the start-goal line; the robot starts 2.5 m in front.
- ``corner``: two 2 m walls meeting in a concave corner of 60-120 deg that faces the robot; the
  robot starts 2.5 m in front of the corner.

The goal is GOAL_BEHIND = d_max + 0.5 m behind the obstacle's base (the U's base, the wall, the
corner's tip), and the room's walls are at least 2 d_max + 1 m from the U and the corner, so only
the trap is in the way. Both matter with the planners' table gains (α = 0, K_rep = 2 > K_att = 1:
inside d_max an obstacle pushes with twice the goal's pull): a goal inside an obstacle's danger
zone can be reached by no planner, and a room wall within 2 d_max of the obstacle makes the way
round it a second trap. The first version of this generator had both (goal 2 m behind, room
14 m x 10 m); docs/fidelity.md gives its numbers.

A member of a family is (KIND, seed); ``experiments.minima`` runs a family in-process for each
planner and tabulates the outcomes.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

KINDS = ("u-trap", "gap-wall", "corner")
STREAM = 0x6E4  # keeps these draws apart from every other seeded stream
ROOM = (18.0, 18.0)  # [m]
THICK = 0.1  # wall thickness [m]
D_MAX = 2.7  # the planners' danger distance (Table 1) [m]
PLANNER = {"name": "vff", "k_rep": 2.0, "k_att": 1.0, "alpha": 0.0, "d_max": D_MAX, "d_min": 0.0}
GOAL_BEHIND = D_MAX + 0.5  # [m] the goal outside the obstacle's danger zone


@dataclass(frozen=True)
class Geometry:
    """What was drawn: the obstacles (polygons [m]), the start (x, y, heading) and the goal."""

    walls: tuple[tuple[tuple[float, float], ...], ...]
    start: tuple[float, float, float]
    goal: tuple[float, float]
    drawn: dict[str, float]  # the drawn parameters, for the file's description


def _bar(a: tuple[float, float], b: tuple[float, float]) -> tuple[tuple[float, float], ...]:
    """A wall of thickness THICK from a to b, as a counter-clockwise rectangle [m]."""
    dx, dy = b[0] - a[0], b[1] - a[1]
    n = math.hypot(dx, dy)
    nx, ny = -dy / n * THICK / 2, dx / n * THICK / 2
    return ((a[0] - nx, a[1] - ny), (b[0] - nx, b[1] - ny), (b[0] + nx, b[1] + ny), (a[0] + nx, a[1] + ny))


def _turn(
    points: Sequence[tuple[float, float]], c: tuple[float, float], angle: float
) -> list[tuple[float, float]]:
    co, si = math.cos(angle), math.sin(angle)
    return [
        (c[0] + co * (x - c[0]) - si * (y - c[1]), c[1] + si * (x - c[0]) + co * (y - c[1]))
        for x, y in points
    ]


def draw(kind: str, seed: int) -> Geometry:
    """The geometry of member ``seed`` of family ``kind``."""
    if kind not in KINDS:
        raise ValueError(f"unknown kind {kind!r}; use one of {', '.join(KINDS)}")
    rng = np.random.default_rng((seed, STREAM, KINDS.index(kind)))
    cx, cy = ROOM[0] / 2, ROOM[1] / 2  # the obstacle's base [m]; the robot comes from -x
    start = (cx - 2.5, cy, 0.0)
    goal = (cx + GOAL_BEHIND, cy)
    if kind == "u-trap":
        width, depth, angle = rng.uniform(1.0, 2.5), rng.uniform(0.8, 2.0), rng.uniform(-30.0, 30.0)
        h = width / 2 + THICK / 2
        base = [(cx, cy - h), (cx, cy + h)]
        arms = [((cx, cy - h), (cx - depth, cy - h)), ((cx, cy + h), (cx - depth, cy + h))]
        walls = [_bar(*base)] + [_bar(a, b) for a, b in arms]
        walls = [tuple(_turn(w, (cx, cy), math.radians(angle))) for w in walls]
        start = (cx - depth - 1.5, cy, 0.0)
        drawn = {"width": width, "depth": depth, "angle_deg": angle}
    elif kind == "gap-wall":
        gap, offset = rng.uniform(0.2, 1.0), rng.uniform(-1.0, 1.0)
        lo, hi = cy + offset - gap / 2, cy + offset + gap / 2
        walls = [_bar((cx, 0.3), (cx, lo)), _bar((cx, hi), (cx, ROOM[1] - 0.3))]
        drawn = {"gap": gap, "offset": offset}
    else:
        opening = rng.uniform(60.0, 120.0)
        half = math.radians(opening / 2)
        arm = 2.0  # [m]
        tip = (cx, cy)
        walls = [
            _bar(tip, (cx - arm * math.cos(half), cy + arm * math.sin(half))),
            _bar(tip, (cx - arm * math.cos(half), cy - arm * math.sin(half))),
        ]
        drawn = {"opening_deg": opening}
    return Geometry(tuple(tuple(w) for w in walls), start, goal, {k: float(v) for k, v in drawn.items()})


def scenario_dict(kind: str, seed: int, planner: str = "vff", duration: float = 200.0) -> dict[str, Any]:
    """The TOML-shaped scenario tree of member ``seed`` (load with ``scenario_from_dict``)."""
    g = draw(kind, seed)
    drawn = ", ".join(f"{k} {v:.2f}" for k, v in g.drawn.items())
    return {
        "name": f"{kind}-{seed}",
        "description": f"Generated local minimum {kind} (seed {seed}): {drawn}",
        "seed": seed,
        "duration": duration,
        "world": {"map": "empty", "size": list(ROOM)},
        "obstacles": [{"shape": "polygon", "points": [list(p) for p in w], "mapped": True} for w in g.walls],
        "agent_defaults": {
            "planner": {**PLANNER, "name": planner},
            "localization": "truth",
            "communicates": False,
        },
        "agents": [{"id": "a", "start": list(g.start), "goal": list(g.goal)}],
    }


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, float):
        return repr(round(v, 6))
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(x)}" for k, x in v.items()) + " }"
    return str(v)


def to_toml(tree: dict[str, Any]) -> str:
    """A scenario tree of the shape ``scenario_dict`` makes, as TOML text."""
    lines = [f"{k} = {_toml_value(v)}" for k, v in tree.items() if not isinstance(v, dict | list)]
    for table in ("world", "agent_defaults"):
        lines += ["", f"[{table}]"] + [f"{k} = {_toml_value(v)}" for k, v in tree[table].items()]
    for array in ("obstacles", "agents"):
        for item in tree[array]:
            lines += ["", f"[[{array}]]"] + [f"{k} = {_toml_value(v)}" for k, v in item.items()]
    return "\n".join(lines) + "\n"
