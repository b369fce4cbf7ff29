"""What the bridge knows about a run that does not change: the static map and each agent's build.

It is assembled from the world's replies over Zenoh, never from the scenario file (``viz`` imports
only ``comms``): either one full scene reply (every static shape, mapped or not, and every agent;
``from_scene``), or, from a world that only serves agents' configurations, each agent's
``Config`` reply (``from_configs``), whose map holds the *mapped* shapes only.

Geometry helpers are vectorized: ``points: (N, 2)`` world frame [m].
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from comms.schema import SceneGeometry
from comms.shapes import Circle, Polygon

# Tableau-like colours, one per agent in scenario order (RGB 0-255).
PALETTE: tuple[tuple[int, int, int], ...] = (
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (23, 190, 207),
    (188, 189, 34),
    (127, 127, 127),
)
DEFAULT_MOVER_RADIUS = 0.25  # [m] the scenario default, when the world did not send movers' radii
FOCUS_MARGIN = 2.5  # [m] around the starts and goals, for the 2D view's initial bounds


@dataclass(frozen=True)
class StaticMap:
    bounds: tuple[float, float, float, float]  # free space (xmin, ymin, xmax, ymax) [m]
    polygons: tuple[Polygon, ...] = ()
    circles: tuple[Circle, ...] = ()
    complete: bool = True  # False: only the mapped shapes are known (unmapped ones were not sent)

    def strips(self, mapped: bool) -> list[np.ndarray]:
        """Closed outlines of the mapped (or unmapped) shapes, each (K+1, 2) [m]."""
        outlines = [p.points for p in self.polygons if p.mapped == mapped]
        outlines += [c.outline() for c in self.circles if c.mapped == mapped]
        return [np.array([*o, o[0]], dtype=np.float64) for o in outlines]

    @functools.cached_property
    def _segments(self) -> np.ndarray:
        segs = [
            (*p.points[i], *p.points[(i + 1) % len(p.points)])
            for p in self.polygons
            for i in range(len(p.points))
        ]
        return np.array(segs, dtype=np.float64).reshape(-1, 4)

    @functools.cached_property
    def _circles(self) -> np.ndarray:
        return np.array([(*c.center, c.radius) for c in self.circles], dtype=np.float64).reshape(-1, 3)

    def distance(self, points: np.ndarray) -> np.ndarray:
        """Distance from each point to the nearest static shape's boundary, (N,) [m] (inf if none).

        Points inside a shape also get their (positive) distance to its boundary: the robots never
        are inside one, and the time series only needs the rim clearance near contact.
        """
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        best = np.full(len(pts), math.inf)
        s = self._segments
        if len(s):
            p0, d = s[None, :, :2], (s[:, 2:] - s[:, :2])[None]
            rel = pts[:, None, :] - p0
            u = np.clip((rel * d).sum(-1) / np.maximum((d * d).sum(-1), 1e-18), 0.0, 1.0)
            best = np.minimum(best, np.linalg.norm(rel - u[..., None] * d, axis=-1).min(axis=1))
        c = self._circles
        if len(c):
            dist = np.abs(np.linalg.norm(pts[:, None, :] - c[None, :, :2], axis=-1) - c[None, :, 2])
            best = np.minimum(best, dist.min(axis=1))
        return best


@dataclass(frozen=True)
class AgentInfo:
    id: str
    radius: float  # [m]
    start: tuple[float, float]  # [m]
    goal: tuple[float, float]  # [m]
    fov_deg: float  # camera field of view [deg]
    max_range: float  # camera readings beyond are dropped [m]
    columns: int  # depth columns
    color: tuple[int, int, int]


@dataclass(frozen=True)
class Scene:
    map: StaticMap
    agents: Mapping[str, AgentInfo]  # scenario order
    mover_radius: Mapping[str, float] = field(default_factory=dict)  # [m]

    def agent_ids(self) -> list[str]:
        return list(self.agents)

    def focus(self, margin: float = FOCUS_MARGIN) -> tuple[float, float, float, float]:
        """Where the action is: the box around every start and goal, ``margin`` [m] wider, within
        the map (xmin, ymin, xmax, ymax) [m]."""
        pts = np.array([p for a in self.agents.values() for p in (a.start, a.goal)]).reshape(-1, 2)
        x0, y0, x1, y1 = self.map.bounds
        lo = np.maximum(pts.min(axis=0) - margin, (x0 - 0.5, y0 - 0.5))
        hi = np.minimum(pts.max(axis=0) + margin, (x1 + 0.5, y1 + 0.5))
        return (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))


def _xy(v: Any) -> tuple[float, float]:
    return float(v[0]), float(v[1])


def _bounds(v: Any) -> tuple[float, float, float, float]:
    x0, y0, x1, y1 = (float(b) for b in v)  # ValueError unless four
    return x0, y0, x1, y1


def agent_info(spec: Mapping[str, Any], index: int) -> AgentInfo:
    """From a resolved agent spec (``Config.agent["agent"]`` or a scenario's ``agents[i]``)."""
    sensor = spec.get("sensor") or {}
    return AgentInfo(
        id=str(spec["id"]),
        radius=float(spec.get("radius", 0.2)),
        start=_xy(spec.get("start", spec["goal"])),
        goal=_xy(spec["goal"]),
        fov_deg=float(sensor.get("fov_deg", 57.0)),
        max_range=float(sensor.get("max_range", 2.7)),
        columns=int(sensor.get("columns", 640)),
        color=PALETTE[index % len(PALETTE)],
    )


def map_from_known(known: Mapping[str, Any]) -> StaticMap:
    """An agent's known map (``Config.map``): bounds and the mapped shapes only."""
    polygons = tuple(Polygon(tuple(_xy(p) for p in poly), True) for poly in known.get("polygons", ()))
    circles = tuple(Circle(_xy(c), float(c[2]), True) for c in known.get("circles", ()))
    return StaticMap(_bounds(known["bounds"]), polygons, circles, complete=False)


def map_from_geometry(geometry: Mapping[str, Any] | SceneGeometry) -> StaticMap:
    """Every static shape (the world's full scene reply, ``comms.schema.SceneGeometry``; a plain
    map is converted strictly, ``messages.DecodeError`` naming a bad field)."""
    g = geometry if isinstance(geometry, SceneGeometry) else SceneGeometry.from_wire(geometry)
    polygons = tuple(Polygon(tuple(_xy(p) for p in s.points), s.mapped, s.name) for s in g.polygons)
    circles = tuple(Circle(_xy(s.center), s.radius, s.mapped, s.name) for s in g.circles)
    return StaticMap(_bounds(g.bounds), polygons, circles, complete=True)


def from_configs(configs: Sequence[tuple[Mapping[str, Any], Mapping[str, Any]]]) -> Scene:
    """From ``(Config.agent, Config.map)`` replies, in scenario order (the first map is used)."""
    if not configs:
        raise ValueError("no agent configuration to build a scene from")
    agents = [agent_info(cfg["agent"], i) for i, (cfg, _) in enumerate(configs)]
    return Scene(map_from_known(configs[0][1]), {a.id: a for a in agents})


def from_scene(geometry: Mapping[str, Any] | SceneGeometry, scenario: Mapping[str, Any]) -> Scene:
    """From the world's full scene: every static shape and the resolved scenario dict."""
    agents = [agent_info(spec, i) for i, spec in enumerate(scenario["agents"])]
    movers = {str(m["id"]): float(m.get("radius", DEFAULT_MOVER_RADIUS)) for m in scenario.get("movers", ())}
    return Scene(map_from_geometry(geometry), {a.id: a for a in agents}, movers)


def cones(poses: np.ndarray, fov_deg: np.ndarray, max_range: np.ndarray, arc: int = 12) -> np.ndarray:
    """Outlines of cameras' views: apex, arc, apex, for poses (N, 3) (x, y, heading) with fields
    of view (N,) [deg] and ranges (N,) [m]; shape (N, arc + 3, 2) [m]."""
    poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    half = np.radians(np.minimum(np.asarray(fov_deg, dtype=np.float64), 359.9)) / 2.0
    u = np.linspace(-1.0, 1.0, arc + 1)
    a = poses[:, 2:3] + half.reshape(-1, 1) * u[None, :]  # (N, arc + 1)
    r = np.asarray(max_range, dtype=np.float64).reshape(-1, 1)
    ring = np.stack([poses[:, :1] + r * np.cos(a), poses[:, 1:2] + r * np.sin(a)], axis=-1)
    apex = poses[:, None, :2]
    return np.concatenate([apex, ring, apex], axis=1)
