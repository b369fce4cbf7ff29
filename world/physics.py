"""pymunk physics of the world: static map shapes, agents, scripted movers, collision counting.

Agents are dynamic circles pulled by kinematic control bodies through a pivot joint (linear) and
a gear joint (angular), each with a bounded force (pymunk's "tank" pattern): the robot follows
its wheel command exactly in free space, and a robot pushing into a wall stays outside it instead
of tunnelling. The pivot also cancels lateral velocity, as wheels do. Movers (the paper's people)
are kinematic bodies placed on their polyline at every tick. Collisions are counted from pymunk's
``begin`` callbacks, once per pair per contact.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pymunk

try:  # the C calls behind Body.angle and Body.velocity, without pymunk's Python layers (~2 µs a call)
    from pymunk._chipmunk_cffi import lib as _chipmunk
except ImportError:  # another pymunk: the public properties, which make the same calls
    _chipmunk = None

from world.maps import Circle, MapGeometry, Polygon
from world.scenario import MoverSpec

AGENT, STATIC, MOVER = 1, 2, 3
MASS = 3.0  # [kg] robot body
MAX_FORCE = 60.0  # [N] bounded traction of the pivot joint
MAX_TORQUE = 10.0  # [N m] bounded torque of the gear joint
STATIC_FILTER = pymunk.ShapeFilter(categories=0b1)  # what static shapes are
STATIC_ONLY = pymunk.ShapeFilter(mask=0b1)  # a query that sees only static shapes


def _angle(body: pymunk.Body) -> float:
    return body.angle


def _set_velocity(body: pymunk.Body, velocity: tuple[float, float]) -> None:
    body.velocity = velocity


@dataclass(frozen=True)
class AgentBody:
    id: str
    start: tuple[float, float, float]  # (x, y, heading) [m, m, rad]
    radius: float  # [m]


def mover_position(m: MoverSpec, t: float) -> tuple[float, float]:
    """Where a mover is at sim time ``t``: at its first point until ``start_time``, then along
    the polyline at ``speed``; it stops at the end, or starts over when ``loop`` is set."""
    pts = m.path
    lengths = [math.dist(a, b) for a, b in itertools.pairwise(pts)]
    total = sum(lengths)
    s = max(0.0, t - m.start_time) * m.speed
    s = s % total if m.loop and total > 0 else min(s, total)
    for (a, b), seg in zip(itertools.pairwise(pts), lengths, strict=True):
        if s <= seg and seg > 0:
            f = s / seg
            return (a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1]))
        s -= seg
    return pts[-1]


class Physics:
    def __init__(
        self,
        geometry: MapGeometry,
        agents: Sequence[AgentBody],
        movers: Sequence[MoverSpec],
        dt: float,
        substeps: int,
    ) -> None:
        self.dt, self.substeps = dt, substeps
        self.space = pymunk.Space()
        self.space.iterations = 20
        self._names: dict[pymunk.Shape, str] = {}
        self._add_static(geometry)
        self.bodies: dict[str, pymunk.Body] = {}
        self._controls: dict[str, pymunk.Body] = {}
        self.radius: dict[str, float] = {}
        for a in agents:
            self._add_agent(a)
        self.movers = {m.id: m for m in movers}
        self._mover_bodies: dict[str, pymunk.Body] = {}
        for m in movers:
            body = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
            body.position = m.path[0]
            shape = pymunk.Circle(body, m.radius)
            shape.collision_type = MOVER
            shape.filter = pymunk.ShapeFilter(categories=0b100)
            self._names[shape] = m.id
            self.space.add(body, shape)
            self._mover_bodies[m.id] = body
        self._touching: set[tuple[str, str]] = set()
        self.new_collisions: list[tuple[str, str]] = []
        for other in (AGENT, STATIC, MOVER):
            self.space.on_collision(AGENT, other, begin=self._begin, separate=self._separate)

    # -- construction

    def _add_static(self, geometry: MapGeometry) -> None:
        body = self.space.static_body
        for s in geometry.shapes:
            if isinstance(s, Polygon):
                shape: pymunk.Shape = pymunk.Poly(body, s.points)
            elif isinstance(s, Circle):
                shape = pymunk.Circle(body, s.radius, s.center)
            shape.collision_type = STATIC
            shape.filter = STATIC_FILTER
            shape.friction = 0.5
            self._names[shape] = s.name
            self.space.add(shape)

    def _add_agent(self, a: AgentBody) -> None:
        body = pymunk.Body(MASS, pymunk.moment_for_circle(MASS, 0, a.radius))
        body.position = a.start[:2]
        body.angle = a.start[2]
        shape = pymunk.Circle(body, a.radius)
        shape.collision_type = AGENT
        shape.friction = 0.5
        shape.filter = pymunk.ShapeFilter(categories=0b10)
        control = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        control.position = body.position
        pivot = pymunk.PivotJoint(control, body, (0, 0), (0, 0))
        pivot.max_bias, pivot.max_force = 0.0, MAX_FORCE
        gear = pymunk.GearJoint(control, body, 0.0, 1.0)
        gear.error_bias, gear.max_bias, gear.max_force = 0.0, 0.0, MAX_TORQUE
        self.space.add(body, shape, control, pivot, gear)
        self._names[shape] = a.id
        self.bodies[a.id] = body
        self._controls[a.id] = control
        self.radius[a.id] = a.radius

    # -- collisions

    def _pair(self, arbiter: pymunk.Arbiter) -> tuple[str, str]:
        a, b = arbiter.shapes
        return tuple(sorted((self._names[a], self._names[b])))  # type: ignore[return-value]

    def _begin(self, arbiter: pymunk.Arbiter, space: pymunk.Space, data: object) -> None:
        pair = self._pair(arbiter)
        if pair not in self._touching:
            self._touching.add(pair)
            self.new_collisions.append(pair)

    def _separate(self, arbiter: pymunk.Arbiter, space: pymunk.Space, data: object) -> None:
        self._touching.discard(self._pair(arbiter))

    # -- stepping

    def step(self, commands: Mapping[str, tuple[float, float]], t: float) -> list[tuple[str, str]]:
        """Advance one control period from sim time ``t`` under ``commands`` (id -> (v [m/s],
        w [rad/s])); returns the contact pairs that began during it."""
        self.new_collisions = []
        for mid, body in self._mover_bodies.items():
            x0, y0 = mover_position(self.movers[mid], t)
            x1, y1 = mover_position(self.movers[mid], t + self.dt)
            body.position = (x0, y0)
            body.velocity = ((x1 - x0) / self.dt, (y1 - y0) / self.dt)
        h = self.dt / self.substeps
        drive = []  # (body, its control body, v [m/s]) of every agent
        for aid, body in self.bodies.items():
            v, w = commands.get(aid, (0.0, 0.0))
            control = self._controls[aid]
            control.angular_velocity = w  # a kinematic body keeps the velocity it is given
            drive.append((body, control, v))
        cos, sin = math.cos, math.sin
        if _chipmunk is not None:  # 10 substeps x N agents: the world's own per-tick Python
            get_angle, set_velocity = _chipmunk.cpBodyGetAngle, _chipmunk.cpBodySetVelocity
            handles: list[tuple[Any, Any, float]] = [(b._body, c._body, v) for b, c, v in drive]
        else:
            get_angle, set_velocity = _angle, _set_velocity
            handles = drive
        for _ in range(self.substeps):
            for b, c, v in handles:  # the pull along the body's heading, as it turns
                a = get_angle(b)
                set_velocity(c, (v * cos(a), v * sin(a)))
            self.space.step(h)
        return self.new_collisions

    # -- queries

    def pose(self, aid: str) -> tuple[float, float, float]:
        b = self.bodies[aid]
        return (b.position.x, b.position.y, math.remainder(b.angle, math.tau))

    def poses(self) -> dict[str, tuple[float, float, float]]:
        return {aid: self.pose(aid) for aid in self.bodies}

    def mover_positions(self) -> dict[str, tuple[float, float]]:
        return {mid: (b.position.x, b.position.y) for mid, b in self._mover_bodies.items()}

    def clearance(self, aid: str, max_distance: float = 5.0) -> float:
        """Gap between the robot's rim and the nearest static shape [m] (<= max_distance)."""
        b = self.bodies[aid]
        hit = self.space.point_query_nearest(b.position, max_distance, STATIC_ONLY)
        return (hit.distance if hit else max_distance) - self.radius[aid]

    def circles(self, exclude: str | None = None) -> np.ndarray:
        """Agents and movers as circles for the camera, shape (K, 3) [x, y, r]."""
        rows = [
            (b.position.x, b.position.y, self.radius[aid]) for aid, b in self.bodies.items() if aid != exclude
        ]
        rows += [
            (b.position.x, b.position.y, self.movers[mid].radius) for mid, b in self._mover_bodies.items()
        ]
        return np.array(rows, dtype=float).reshape(-1, 3)

    def place(self, aid: str, pose: tuple[float, float, float]) -> None:
        """Put agent ``aid`` down at ``pose`` (x [m], y [m], heading [rad]) at rest (a kidnap)."""
        body, control = self.bodies[aid], self._controls[aid]
        body.position = control.position = pose[:2]
        body.angle = control.angle = pose[2]
        body.velocity = control.velocity = (0.0, 0.0)
        body.angular_velocity = control.angular_velocity = 0.0
        self.space.reindex_shapes_for_body(body)

    def stop(self, aid: str) -> None:
        """Zero an agent's control body (motor watchdog)."""
        self._controls[aid].velocity = (0.0, 0.0)
        self._controls[aid].angular_velocity = 0.0
