"""The static shapes of a map, shared by the world (``world.maps``) and the viewer (``viz.scene``).

They live in ``comms`` because ``world`` and ``viz`` import only ``comms``, never each other.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

CIRCLE_SEGMENTS = 48  # a circle is drawn as this many-sided polygon


@dataclass(frozen=True)
class Polygon:
    points: tuple[tuple[float, float], ...]  # convex, counter-clockwise in a world map [m]
    mapped: bool  # in every agent's known map
    name: str = ""
    visible_to: tuple[str, ...] | None = None  # ids of the agents whose cameras see it; None: all


@dataclass(frozen=True)
class Circle:
    center: tuple[float, float]  # [m]
    radius: float  # [m]
    mapped: bool  # in every agent's known map
    name: str = ""
    visible_to: tuple[str, ...] | None = None  # ids of the agents whose cameras see it; None: all

    def outline(self, n: int = CIRCLE_SEGMENTS) -> tuple[tuple[float, float], ...]:
        """``n`` points on the circle, counter-clockwise from angle 0 [m]."""
        a = np.linspace(0.0, 2.0 * math.pi, n, endpoint=False)
        x, y = self.center
        return tuple((x + self.radius * math.cos(t), y + self.radius * math.sin(t)) for t in a)


Shape = Polygon | Circle
