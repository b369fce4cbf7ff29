"""Built-in maps and the static geometry of a scenario.

``lab`` approximates the laboratory of the dissertation this project reproduces (its Figure 6;
docs/fidelity.md):
about 20 m x 12 m inside its walls, a large work cell in the middle with a protuberance on its
lower face, and a narrower passage above the cell with gutters on the wall. The paper gives no
exact plan, so the layout is chosen so that the table's start and goal points (T1-T8) sit in free
space where the paper put them and its straight runs (y = 2.1 to 3.0 m) are outside every static
obstacle's 2.7 m danger zone, as the paper's straight trajectories imply.

Every static shape is a convex polygon or a circle, so pymunk can hold it as a solid shape and the
camera can ray-cast its edges; larger non-convex obstacles are unions of convex parts.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from comms.shapes import Circle, Polygon, Shape
from world.scenario import ObstacleSpec, Scenario

WALL = 0.2  # [m] wall thickness


@dataclass(frozen=True)
class MapGeometry:
    """The static world: bounds of the free space and every static shape."""

    name: str
    bounds: tuple[float, float, float, float]  # inner free-space rectangle (xmin, ymin, xmax, ymax) [m]
    shapes: tuple[Shape, ...]

    def known(self) -> dict[str, object]:
        """The mapped shapes, as the plain dict sent to agents (their known map)."""
        return {
            "bounds": list(self.bounds),
            "polygons": [
                [list(p) for p in s.points] for s in self.shapes if isinstance(s, Polygon) and s.mapped
            ],
            "circles": [[*s.center, s.radius] for s in self.shapes if isinstance(s, Circle) and s.mapped],
        }

    def to_dict(self) -> dict[str, object]:
        """Every static shape, mapped or not, as a plain dict (the viewer's scene)."""
        return {
            "bounds": list(self.bounds),
            "polygons": [
                {"points": [list(p) for p in s.points], "mapped": s.mapped, "name": s.name}
                for s in self.shapes
                if isinstance(s, Polygon)
            ],
            "circles": [
                {"center": list(s.center), "radius": s.radius, "mapped": s.mapped, "name": s.name}
                for s in self.shapes
                if isinstance(s, Circle)
            ],
        }

    def segments(self, viewer: str | None = None) -> np.ndarray:
        """Edges of every polygon a camera of ``viewer`` can see, shape (M, 4) [x0, y0, x1, y1]."""
        segs = [
            (*s.points[i], *s.points[(i + 1) % len(s.points)])
            for s in self.shapes
            if isinstance(s, Polygon) and _visible(s, viewer)
            for i in range(len(s.points))
        ]
        return np.array(segs, dtype=float).reshape(-1, 4)

    def circles(self, viewer: str | None = None) -> np.ndarray:
        """Static circles a camera of ``viewer`` can see, shape (K, 3) [x, y, r]."""
        rows = [(*s.center, s.radius) for s in self.shapes if isinstance(s, Circle) and _visible(s, viewer)]
        return np.array(rows, dtype=float).reshape(-1, 3)

    def distance(self, x: float, y: float) -> float:
        """Distance from a point to the nearest static shape (negative inside one) [m]."""
        return min(_distance(s, x, y) for s in self.shapes)


def _visible(s: Shape, viewer: str | None) -> bool:
    return s.visible_to is None or viewer is None or viewer in s.visible_to


def box(cx: float, cy: float, w: float, h: float, angle: float = 0.0) -> tuple[tuple[float, float], ...]:
    """Corners of a w x h box centred at (cx, cy), rotated by ``angle`` [rad], counter-clockwise."""
    c, s = math.cos(angle), math.sin(angle)
    corners = ((-w / 2, -h / 2), (w / 2, -h / 2), (w / 2, h / 2), (-w / 2, h / 2))
    return tuple((cx + c * x - s * y, cy + s * x + c * y) for x, y in corners)


def rect(x0: float, y0: float, x1: float, y1: float) -> tuple[tuple[float, float], ...]:
    return box((x0 + x1) / 2, (y0 + y1) / 2, x1 - x0, y1 - y0)


def walls(x0: float, y0: float, x1: float, y1: float) -> list[Polygon]:
    """Four walls around the free rectangle [x0, x1] x [y0, y1]."""
    t = WALL
    parts = [
        rect(x0 - t, y0 - t, x1 + t, y0),
        rect(x0 - t, y1, x1 + t, y1 + t),
        rect(x0 - t, y0, x0, y1),
        rect(x1, y0, x1 + t, y1),
    ]
    return [Polygon(p, True, f"wall-{i}") for i, p in enumerate(parts)]


def lab() -> MapGeometry:
    """The lab: free space [-0.5, 20] x [-1, 11] m (the paper's coordinates put robots 2.1 m
    from the origin, so the walls sit a little outside it), the work cell [4.5, 14] x [6.6, 8.6]
    with a protuberance [6.5, 7.5] x [5.8, 6.6] below it, and the narrower 2.4 m passage above
    the cell with two gutters on the wall. The corridor below the cell is free of
    danger (d_max = 2.7 m) between y = 1.7 and y = 3.1, where the paper's robots drive."""
    x0, y0, x1, y1 = -0.5, -1.0, 20.0, 11.0
    cell = [
        Polygon(rect(4.5, 6.6, 14.0, 8.6), True, "cell"),
        Polygon(rect(6.5, 5.8, 7.5, 6.6), True, "cell-protuberance"),
    ]
    gutters = [
        Polygon(rect(x, y1 - 0.3, x + 0.4, y1), True, f"gutter-{i}") for i, x in enumerate((7.0, 11.0))
    ]
    return MapGeometry("lab", (x0, y0, x1, y1), tuple(walls(x0, y0, x1, y1) + cell + gutters))


def empty(size: tuple[float, float]) -> MapGeometry:
    return MapGeometry("empty", (0.0, 0.0, *size), tuple(walls(0.0, 0.0, *size)))


def obstacle_shape(o: ObstacleSpec, i: int) -> Shape:
    name = f"obstacle-{i}"
    vis = o.visible_to
    if o.shape == "circle":
        assert o.center is not None and o.radius is not None  # checked by the loader
        return Circle(o.center, o.radius, o.mapped, name, vis)
    if o.shape == "box":
        assert o.center is not None and o.size is not None
        return Polygon(box(*o.center, *o.size, o.angle), o.mapped, name, vis)
    assert o.points is not None
    return Polygon(_ccw(o.points), o.mapped, name, vis)


def build(scenario: Scenario) -> MapGeometry:
    """The scenario's map plus its obstacles."""
    base = lab() if scenario.world.map == "lab" else empty(scenario.world.size or (10.0, 10.0))
    extra = [obstacle_shape(o, i) for i, o in enumerate(scenario.obstacles)]
    return MapGeometry(base.name, base.bounds, base.shapes + tuple(extra))


def _ccw(points: Iterable[tuple[float, float]]) -> tuple[tuple[float, float], ...]:
    pts = tuple(points)
    area2 = sum(x0 * y1 - x1 * y0 for (x0, y0), (x1, y1) in zip(pts, pts[1:] + pts[:1], strict=True))
    return pts if area2 > 0 else pts[::-1]


def _distance(s: Shape, x: float, y: float) -> float:
    if isinstance(s, Circle):
        return math.hypot(x - s.center[0], y - s.center[1]) - s.radius
    pts = s.points
    best, inside = math.inf, True
    for (x0, y0), (x1, y1) in zip(pts, pts[1:] + pts[:1], strict=True):
        dx, dy = x1 - x0, y1 - y0
        t = max(0.0, min(1.0, ((x - x0) * dx + (y - y0) * dy) / (dx * dx + dy * dy)))
        best = min(best, math.hypot(x - x0 - t * dx, y - y0 - t * dy))
        inside &= dx * (y - y0) - dy * (x - x0) >= 0  # left of every ccw edge
    return -best if inside else best
