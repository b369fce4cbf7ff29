"""Force terms shared by the VFF family (the dissertation's §II.C, eqs. 2, 3, 9, 13).

Plain-float helpers, each one term of the resultant:
- ``attraction``: K_att (t - p) / |t - p|, normalized then scaled [paper, eq. 2];
- ``map_repulsion``: K_rep U(d*) n̂ from the nearest occupied cell [paper, eq. 3];
- ``agent_repulsion``: Σ_j K_rep U(|p - p_j| - r_j) n̂_j, other agents as points with the same
  danger function [paper, eq. 9] and danger distance ``point_reach`` (``point_d_max``, default
  d_max: the dissertation: "as for static obstacles, for mobile obstacles you must also define a
  minimum and a maximum distance", and its tables give d_max = 2.7 m for every run);
- ``point_repulsion``: obstacle points (the held camera point, peers' shared points) repel like
  points, Σ_i K_rep U(|p - q_i|) n̂_i, with the same danger distance as agents. Our choice among
  "sum" and "strongest": the sum, so two distinct shared obstacles both push and a duplicate of
  one point (the same obstacle seen by the robot and shared by a peer) at most doubles its push.

``camera_repulsion`` (``camera = "all-points"``, off by default): the dissertation's first Kinect
approach, "the repulsion force as a sum of all points" whose resultant "is given by the mean of a
sum of forces, corresponding to all points" (its eqs. 11-12):
(1/J) Σ_j K_rep U(|p - c_j|) n̂_j over the J camera points c_j of the frame (one per depth column,
eq. 10's column minimum) that are neither the known map nor a peer reporting its pose. It is
added to the "points" component; the nearest-point reduction that replaced it (eq. 13) is then
not used (``agents.pipeline``), while the peers' shared points still repel as points.

``agent_tiebreak`` (OUR ADDITION, off by default): the dissertation's agents meet slightly
misaligned, which breaks the symmetry; exactly head-on, equal repulsions stop both robots. The
"right-hand" rule (as ships and pedestrians keep right) is described at ``agent_repulsion``.

The goal horizon (see ``base``) is applied by every term: anything farther than ``horizon`` [m]
does not repel. n̂ is the unit vector from the obstacle to the robot; a robot inside an occupied
cell is pushed along ``KnownMap.escape`` (towards the nearest free cell); a point exactly at the
robot gives no direction and is skipped.
"""

from __future__ import annotations

import math

import numpy as np

from agents.planning.base import ZERO, PlannerParams, PlannerView, Vec, danger
from agents.planning.grid import KnownMap
from agents.planning.sight import seen_nearest


def unit(dx: float, dy: float) -> Vec:
    n = math.hypot(dx, dy)
    return (dx / n, dy / n) if n > 0 else ZERO


def attraction(p: Vec, target: Vec, k_att: float) -> Vec:
    ux, uy = unit(target[0] - p[0], target[1] - p[1])
    return k_att * ux, k_att * uy


def map_repulsion(
    m: KnownMap, p: Vec, prm: PlannerParams, horizon: float, heading: float = 0.0
) -> tuple[Vec, float, Vec, float]:
    """(force, d* [m], nearest occupied point [m], danger U) of the nearest occupied cell; with
    ``prm.map_fov_deg`` < 360 only cells within that cone around ``heading`` [rad] count."""
    if prm.map_fov_deg >= 360.0:
        d, q = m.nearest(p)
    else:
        d, q = seen_nearest(m, p, heading, prm.map_fov_deg, prm.d_max)
    u = danger(d, prm.d_min, prm.d_max, prm.alpha) if d <= horizon else 0.0
    if u == 0.0:
        return ZERO, d, q, 0.0
    nx, ny = unit(p[0] - q[0], p[1] - q[1]) if d > 0 else m.escape(p)
    return (prm.k_rep * u * nx, prm.k_rep * u * ny), d, q, u


def point_repulsion(points: np.ndarray, p: Vec, prm: PlannerParams, horizon: float) -> Vec:
    fx = fy = 0.0
    if len(points) == 0:
        return ZERO
    for x, y in points.tolist():
        dx, dy = p[0] - x, p[1] - y
        d = math.hypot(dx, dy)
        if d == 0 or d > horizon:
            continue
        u = danger(d, prm.d_min, prm.point_reach, prm.alpha)
        fx += prm.k_rep * u * dx / d
        fy += prm.k_rep * u * dy / d
    return fx, fy


def agent_repulsion(
    agents: np.ndarray, p: Vec, prm: PlannerParams, horizon: float, goal: Vec | None = None
) -> Vec:
    """Σ_j K_rep U(d_j) n̂_j; with ``prm.agent_tiebreak == "right-hand"`` and a ``goal``, the push
    of an agent ahead (within ``TIEBREAK_AHEAD`` of the goal direction) is turned to the robot's
    right by 45°: n̂_j + r̂ normalized, r̂ the right-hand normal of the goal direction. Two robots
    meeting head-on then both step to their own right and pass left side to left side, instead of
    pushing each other straight back for ever (the symmetric deadlock of pure repulsion)."""
    fx = fy = 0.0
    if len(agents) == 0:
        return ZERO
    ahead = ZERO if goal is None or prm.agent_tiebreak == "none" else unit(goal[0] - p[0], goal[1] - p[1])
    d_min, reach, alpha, k_rep = prm.d_min, prm.point_reach, prm.alpha, prm.k_rep
    for x, y, r in agents.tolist():
        dx, dy = p[0] - x, p[1] - y
        c = math.hypot(dx, dy)
        d = c - r  # distance to the other agent's rim [m]
        # beyond the reach U is 0: the push would be a signed zero, which leaves the sums as they
        # are (they start at +0.0 and a sum of finite floats is never -0.0 again), so skip it
        if c == 0 or d > horizon or d >= reach:
            continue
        u = danger(d, d_min, reach, alpha)
        nx, ny = dx / c, dy / c
        if ahead != ZERO and -(nx * ahead[0] + ny * ahead[1]) >= TIEBREAK_AHEAD:
            nx, ny = unit(nx + ahead[1], ny - ahead[0])  # (ay, -ax) is the right of (ax, ay)
        fx += k_rep * u * nx
        fy += k_rep * u * ny
    return fx, fy


TIEBREAK_AHEAD = math.cos(math.radians(60.0))  # an agent within ±60° of the goal direction is ahead


def camera_repulsion(points: np.ndarray | None, p: Vec, prm: PlannerParams, horizon: float) -> Vec:
    """(1/J) Σ_j K_rep U(d_j) n̂_j over the camera's J points (eqs. 11-12); zero with none."""
    if points is None or len(points) == 0:
        return ZERO
    d = np.hypot(p[0] - points[:, 0], p[1] - points[:, 1])
    ok = (d > 0) & (d <= horizon)
    if not ok.any():
        return ZERO
    u = danger(d[ok], prm.d_min, prm.point_reach, prm.alpha) / d[ok]
    n = len(points)
    fx = float(np.sum(u * (p[0] - points[ok, 0]))) / n
    fy = float(np.sum(u * (p[1] - points[ok, 1]))) / n
    return prm.k_rep * fx, prm.k_rep * fy


def dynamic_terms(view: PlannerView, prm: PlannerParams, horizon: float) -> dict[str, Vec]:
    """The "points" and "agents" components, common to every variant."""
    pts = point_repulsion(view.points, view.position, prm, horizon)
    if prm.camera == "all-points":
        cx, cy = camera_repulsion(view.camera_points, view.position, prm, horizon)
        pts = (pts[0] + cx, pts[1] + cy)
    return {
        "points": pts,
        "agents": agent_repulsion(view.agents, view.position, prm, horizon, view.goal),
    }
