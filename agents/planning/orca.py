"""ORCA, optimal reciprocal collision avoidance: J. van den Berg, S. J. Guy, M. Lin, D. Manocha,
"Reciprocal n-body collision avoidance", ISRR 2009 (Springer Tracts in Advanced Robotics 70, 2011),
through the RVO2 library's Python bindings (the ``pyrvo`` package).

Each agent solves its own small ORCA problem every tick and keeps only its own answer:
- itself: an RVO2 agent at its estimated position, with its current velocity (estimated from the
  pose change since the previous call, kept in ``Plan.memory``; zero on the first call), radius
  ``radius`` + ``margin`` and preferred velocity v_max towards the goal (the controller drives to
  the goal itself within its look-ahead distance, so no slowing down is needed here);
- every peer of the view: an RVO2 agent at its shared position, with its shared velocity
  (``PlannerView.velocities``) as both current and preferred velocity. A peer whose pose is
  ``age`` seconds old is extrapolated to p + v·min(age, ``peer_ttl``) (the pipeline forgets it
  after its peer TTL anyway);
- the view's points (held camera point, peers' shared points): squares of side 2 ``point_radius``;
- the known map: its occupied cells merged into rectangles (runs along rows, stacked while equal,
  once per map) and those within ``obstacle_range`` of the robot added as RVO2 obstacles
  (counterclockwise, as RVO2 wants).
One RVO2 step of ``dt`` gives the new velocity of the robot's agent (peers' answers are thrown
away: each computes its own, which is what makes ORCA reciprocal). RVO2 computes in float32.

Mapping (vx, vy) to the unicycle: the velocity's direction becomes the Plan's force direction
(``agents.planning.velocity.from_world_velocity``); the Aicardi controller turns towards it and
sets the speed itself; a zero velocity (ORCA asks to stand still), or with ``stop_speed`` > 0 any
slower than it, becomes a turn in place towards its side (the goal's side for a zero velocity).
Defaults: RVO2's example values for neighbours (10 within 3 m), the
time horizons 3 s (agents) and 1.5 s (obstacles) [our choice, for 0.15 m/s robots], v_max
0.15 m/s, radius 0.2 m + 0.1 m margin.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import ClassVar, cast

import numpy as np
import pyrvo

from agents.planning.base import Plan, PlannerView, check_fields, make_plan, register
from agents.planning.grid import KnownMap
from agents.planning.velocity import at_goal, from_world_velocity, goal_side


@functools.lru_cache(maxsize=8)
def rectangles(m: KnownMap) -> np.ndarray:
    """(R, 4) x0, y0, x1, y1 [m]: the map's occupied cells as rectangles (row runs, stacked)."""
    occ = m.occupancy
    out: list[list[float]] = []
    open_runs: dict[tuple[int, int], int] = {}  # (j0, j1) -> first row
    for i in range(occ.shape[0] + 1):
        runs: set[tuple[int, int]] = set()
        if i < occ.shape[0]:
            row = np.concatenate([[False], occ[i], [False]])
            edges = np.flatnonzero(row[1:] != row[:-1])
            runs = {(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2], strict=True)}
        for run in sorted(set(open_runs) - runs):
            i0 = open_runs.pop(run)
            out.append([run[0], i0, run[1], i])
        for run in runs:
            open_runs.setdefault(run, i)
    r = np.array(sorted(out), dtype=float).reshape(-1, 4)
    r[:, [0, 2]] = m.origin[0] + r[:, [0, 2]] * m.cell
    r[:, [1, 3]] = m.origin[1] + r[:, [1, 3]] * m.cell
    r.setflags(write=False)
    return r


def _box(x0: float, y0: float, x1: float, y1: float) -> list[list[float]]:
    return [[x0, y0], [x1, y0], [x1, y1], [x0, y1]]  # counterclockwise


@register("orca")
@dataclass(frozen=True)
class Orca:
    uses_velocities: ClassVar[bool] = True  # the pipeline fills PlannerView.velocities for it
    v_max: float = 0.15  # [m/s] the robot's
    radius: float = 0.2  # robot radius [m]
    margin: float = 0.1  # added to every agent's radius [m] (our choice)
    time_horizon: float = 3.0  # τ for agents [s]
    time_horizon_obst: float = 1.5  # τ for obstacles [s]
    neighbor_dist: float = 3.0  # [m]
    max_neighbors: int = 10  # [-]
    dt: float = 0.1  # RVO2 time step, the agent's tick [s]
    obstacle_range: float = 1.5  # map rectangles within this of the robot are obstacles [m]
    point_radius: float = 0.05  # half side of an obstacle point's square [m]
    peer_ttl: float = 2.0  # a peer's pose is extrapolated at most this long [s]
    stop_speed: float = 0.0  # a planner speed under this is a stop, a turn in place (ours; 0: off) [m/s]

    def __post_init__(self) -> None:
        check_fields(self)
        for name in ("v_max", "time_horizon", "time_horizon_obst", "neighbor_dist", "dt"):
            if not getattr(self, name) > 0:
                raise ValueError(f"planner parameter {name!r} must be > 0, got {getattr(self, name)!r}")
        for name in ("radius", "margin", "obstacle_range", "point_radius", "peer_ttl", "stop_speed"):
            if getattr(self, name) < 0:
                raise ValueError(f"planner parameter {name!r} must be >= 0, got {getattr(self, name)!r}")
        if self.max_neighbors < 1:
            raise ValueError(f"planner parameter 'max_neighbors' must be >= 1, got {self.max_neighbors!r}")

    def own_velocity(self, view: PlannerView) -> tuple[float, float]:
        m = view.memory
        if not m or "pose" not in m:
            return 0.0, 0.0
        x0, y0, t0 = cast(tuple[float, float, float], m["pose"])
        span = view.t - t0
        if not span > 0:
            return 0.0, 0.0
        vx, vy = (view.position[0] - x0) / span, (view.position[1] - y0) / span
        s = math.hypot(vx, vy)
        return (vx * self.v_max / s, vy * self.v_max / s) if s > self.v_max else (vx, vy)

    def peers(self, view: PlannerView) -> np.ndarray:
        """(M, 5) x, y (extrapolated), vx, vy, radius of every peer."""
        a = view.agents
        vel = view.velocities
        if vel is None or len(vel) != len(a):
            vel = np.zeros((len(a), 3))
            vel[:, 2] = view.t
        age = np.clip(view.t - vel[:, 2], 0.0, self.peer_ttl)
        return np.column_stack([a[:, 0] + vel[:, 0] * age, a[:, 1] + vel[:, 1] * age, vel[:, :2], a[:, 2]])

    def solve(self, view: PlannerView) -> tuple[float, float]:
        """The robot's new ORCA velocity (vx, vy) [m/s]."""
        p, g = view.position, view.goal
        r = self.radius + self.margin
        sim = pyrvo.RVOSimulator(
            self.dt, self.neighbor_dist, self.max_neighbors, self.time_horizon, self.time_horizon_obst,
            r, self.v_max, pyrvo.Vector2(0.0, 0.0),
        )  # fmt: skip
        rect = rectangles(view.map)
        near = (
            (rect[:, 2] >= p[0] - self.obstacle_range)
            & (rect[:, 0] <= p[0] + self.obstacle_range)
            & (rect[:, 3] >= p[1] - self.obstacle_range)
            & (rect[:, 1] <= p[1] + self.obstacle_range)
        )
        for x0, y0, x1, y1 in rect[near].tolist():
            sim.add_obstacle(_box(x0, y0, x1, y1))
        h = self.point_radius
        for x, y in view.points.tolist():
            if h > 0 and math.hypot(x - p[0], y - p[1]) <= self.neighbor_dist:
                sim.add_obstacle(_box(x - h, y - h, x + h, y + h))
        sim.process_obstacles()
        v0 = self.own_velocity(view)
        me = sim.add_agent(
            [p[0], p[1]], self.neighbor_dist, self.max_neighbors, self.time_horizon,
            self.time_horizon_obst, r, self.v_max, [v0[0], v0[1]],
        )  # fmt: skip
        dx, dy = g[0] - p[0], g[1] - p[1]
        dist = math.hypot(dx, dy)
        pref = (self.v_max * dx / dist, self.v_max * dy / dist) if dist > 1e-9 else (0.0, 0.0)
        sim.set_agent_pref_velocity(me, [pref[0], pref[1]])
        for x, y, vx, vy, pr in self.peers(view).tolist():
            k = sim.add_agent(
                [x, y], self.neighbor_dist, self.max_neighbors, self.time_horizon,
                self.time_horizon_obst, pr + self.margin, max(self.v_max, math.hypot(vx, vy)), [vx, vy],
            )  # fmt: skip
            sim.set_agent_pref_velocity(k, [vx, vy])
        sim.do_step()
        vx, vy = sim.get_agent_velocity(me).to_tuple()
        return float(vx), float(vy)

    def plan(self, view: PlannerView) -> Plan:
        if at_goal(view):
            return make_plan({}, view.goal, view.memory)
        vel = self.solve(view)
        memory = {"pose": (view.position[0], view.position[1], view.t), "velocity": vel}
        p = view.position
        return from_world_velocity(vel, p, view.heading, self.stop_speed, goal_side(view), memory=memory)
