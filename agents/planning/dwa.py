"""Dynamic window approach: D. Fox, W. Burgard, S. Thrun, "The dynamic window approach to collision
avoidance", IEEE Robotics & Automation Magazine 4(1), 1997.

The search space is the robot's velocities (v, ω), restricted to
- V_s: the robot's limits, v in [0, v_max] (0.15 m/s), ω in [−w_max, w_max] (1 rad/s);
- V_d, the dynamic window: what the accelerations reach within one control interval dt from the
  current (v_a, ω_a): [v_a − a_v dt, v_a + a_v dt] × [ω_a − a_ω dt, ω_a + a_ω dt];
- V_a, admissible velocities: v ≤ √(2 dist(v, ω) v̇_b) and |ω| ≤ √(2 dist(v, ω) a_ω), the robot
  can stop before the nearest obstacle on the circular arc of (v, ω). v̇_b (``brake``) is 0.02
  m/s², a stopping distance of 0.56 m from v_max (our choice): the agent's controller keeps
  driving at its own speed whatever DWA picks (the adapter hands over a direction only), so with
  the robot's real braking (0.5 m/s², 2 cm) an arc straight at an obstacle would stay admissible
  until too late.
- ``speed = "controller"`` (default, our deviation): for the same reason the window spans only
  v = v_max, the speed the controller drives at outside the look-ahead distance; DWA then
  chooses ω, and a slower v (which the robot would not take) never wins by keeping the heading.
  ``speed = "window"`` searches the paper's full [v_a ± a_v dt].

Among the ``n_v`` × ``n_w`` samples of V_s ∩ V_d ∩ V_a it takes the maximum of the paper's objective

    G(v, ω) = σ(α heading(v, ω) + β dist(v, ω) + γ velocity(v, ω))

- heading = 1 − |angle between the robot's heading at the predicted pose and the goal| / π
  (the paper's 180° − θ, scaled to [0, 1]), the pose predicted after ``sim_time`` on the arc;
- dist = arc length to the first collision on the arc, capped at ``dist_cap`` [m] (the paper
  uses "a large constant" where no obstacle lies on the curvature), divided by the cap;
- velocity = v / v_max;
- σ, the paper's smoothing: the three normalized terms' weighted sum is convolved with a [1 2 1]/4
  kernel along both axes of the (v, ω) grid (our choice of kernel), so an isolated good sample next
  to inadmissible ones scores lower than one inside a good region.

Weights: α = 2, β = 0.2, γ = 0.2, as commonly quoted from the paper's experiments (not rechecked
against its text here; each is a named option).
Accelerations (our choice; the paper's robot is faster): a_v = 0.5 m/s², a_ω = 2 rad/s²
(the robots reach v_max in 0.3 s and w_max in 0.5 s). Obstacles: the known map (cells), the
camera's readings (``PlannerView.scan``, the paper's sensor readings; each kept ``scan_memory`` s in
``Plan.memory``, since the camera is blind within 0.5 m), the view's
points (held, shared) and peers as discs; a sample point of an arc collides when its distance to the
map is under the robot ``radius``, to a point under radius + ``point_radius``, to a peer under
radius + its radius. The current (v_a, ω_a) is not in the view: it is estimated from the pose
change since the previous call (kept in ``Plan.memory``); on the first call it is (0, 0).
The chosen (v, ω) becomes the Plan through ``agents.planning.velocity.from_unicycle``. When no
sample is admissible the robot turns in place towards the goal side (ω = ±w_max, v = 0, which
the adapter makes a turn in place; with ``stop_speed`` > 0 so is any v below it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar, Literal, cast

import numpy as np

from agents.planning.base import Plan, PlannerView, check_fields, make_plan, register
from agents.planning.velocity import at_goal, from_unicycle, goal_side


def _wrap(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2 * np.pi) - np.pi


def clearance(
    view: PlannerView, xy: np.ndarray, radius: float, point_radius: float, scan: np.ndarray | None = None
) -> np.ndarray:
    """(N,) free distance [m] of each (N, 2) robot centre: to the map, points, camera points and
    peers, minus radii."""
    c = view.map.distances(xy) - radius
    if scan is not None and len(scan):
        from scipy.spatial import cKDTree  # here: only dwa needs it, and importing it costs every agent

        c = np.minimum(c, cKDTree(scan).query(xy)[0] - radius)
    if len(view.points):
        d = np.hypot(xy[:, None, 0] - view.points[None, :, 0], xy[:, None, 1] - view.points[None, :, 1])
        c = np.minimum(c, d.min(axis=1) - radius - point_radius)
    if len(view.agents):
        a = view.agents
        d = np.hypot(xy[:, None, 0] - a[None, :, 0], xy[:, None, 1] - a[None, :, 1]) - a[None, :, 2]
        c = np.minimum(c, d.min(axis=1) - radius)
    return c


@register("dwa")
@dataclass(frozen=True)
class Dwa:
    uses_scan: ClassVar[bool] = True  # the camera's points of this frame are obstacles too

    alpha: float = 2.0  # α, weight of heading [-] [paper]
    beta: float = 0.2  # β, weight of dist [-] [paper]
    gamma: float = 0.2  # γ, weight of velocity [-] [paper]
    v_max: float = 0.15  # [m/s] the robot's
    w_max: float = 1.0  # [rad/s] the robot's
    acc_v: float = 0.5  # a_v, translational acceleration and braking [m/s²] (our choice)
    acc_w: float = 2.0  # a_ω, rotational acceleration [rad/s²] (our choice)
    brake: float = 0.02  # v̇_b, braking deceleration of the admissibility test [m/s²] (our choice)
    dt: float = 0.1  # control interval, the agent's tick [s]
    n_v: int = 7  # samples of v in the window [-]
    n_w: int = 21  # samples of ω in the window [-]
    sim_time: float = 2.0  # heading evaluated at the pose after this long on the arc [s]
    dist_cap: float = 1.0  # dist beyond this counts as free [m]
    radius: float = 0.2  # robot radius [m]
    point_radius: float = 0.05  # size given to an obstacle point [m]
    turn_time: float = 1.0  # the velocity adapter's look ahead in time [s]
    smooth: bool = True  # σ, the [1 2 1] smoothing of the objective [-]
    speed: Literal["controller", "window"] = "controller"  # what v the search spans (see doc)
    scan_memory: float = 2.0  # camera points are kept this long (0: this frame only) [s] (our choice)
    stop_speed: float = 0.0  # a planner speed under this is a stop, a turn in place (ours; 0: off) [m/s]

    def __post_init__(self) -> None:
        check_fields(self)
        for name in ("alpha", "beta", "gamma", "radius", "point_radius", "stop_speed"):
            if getattr(self, name) < 0:
                raise ValueError(f"planner parameter {name!r} must be >= 0, got {getattr(self, name)!r}")
        for name in ("v_max", "w_max", "acc_v", "acc_w", "brake", "dt", "sim_time", "dist_cap", "turn_time"):
            if not getattr(self, name) > 0:
                raise ValueError(f"planner parameter {name!r} must be > 0, got {getattr(self, name)!r}")
        for name in ("n_v", "n_w"):
            if getattr(self, name) < 2:
                raise ValueError(f"planner parameter {name!r} must be >= 2, got {getattr(self, name)!r}")

    def seen(self, view: PlannerView) -> np.ndarray:
        """(K, 3) camera points x, y [m] and when seen [s], one per 5 cm cell, newest kept."""
        kept = (view.memory or {}).get("seen")
        old = np.array(kept, dtype=float).reshape(-1, 3) if isinstance(kept, tuple) else np.zeros((0, 3))
        rows = [old[old[:, 2] >= view.t - self.scan_memory]]
        if view.scan is not None and len(view.scan):
            snapped = np.unique(np.round(view.scan / 0.05) * 0.05, axis=0)
            rows.append(np.column_stack([snapped, np.full(len(snapped), view.t)]))
        if not rows:
            return np.zeros((0, 3))
        allp = np.vstack(rows)
        _, idx = np.unique(np.round(allp[::-1, :2] / 0.05), axis=0, return_index=True)
        return allp[::-1][np.sort(idx)]

    def remembered(self, view: PlannerView) -> np.ndarray:
        """(K, 2) camera points within reach of an arc: this frame's and the remembered ones [m]."""
        pts = self.seen(view)[:, :2]
        x, y = view.position
        return pts[np.hypot(pts[:, 0] - x, pts[:, 1] - y) <= self.dist_cap + 2 * self.radius]

    def current(self, view: PlannerView) -> tuple[float, float]:
        """(v_a, ω_a) estimated from the pose change since the last call [m/s, rad/s]."""
        m = view.memory
        if not m or "pose" not in m:
            return 0.0, 0.0
        x0, y0, th0, t0 = cast(tuple[float, float, float, float], m["pose"])
        span = view.t - t0
        if not span > 0:
            return 0.0, 0.0
        dx, dy = view.position[0] - x0, view.position[1] - y0
        v = (dx * math.cos(th0) + dy * math.sin(th0)) / span
        w = math.remainder(view.heading - th0, 2 * math.pi) / span
        return min(max(v, 0.0), self.v_max), min(max(w, -self.w_max), self.w_max)

    def window(self, v_a: float, w_a: float) -> tuple[np.ndarray, np.ndarray]:
        """(v, ω) sample grids of V_s ∩ V_d, each (n_v, n_w)."""
        lo_v = max(0.0, v_a - self.acc_v * self.dt)
        hi_v = min(self.v_max, v_a + self.acc_v * self.dt)
        if self.speed == "controller":
            lo_v = hi_v = self.v_max
        lo_w = max(-self.w_max, w_a - self.acc_w * self.dt)
        hi_w = min(self.w_max, w_a + self.acc_w * self.dt)
        return np.meshgrid(
            np.linspace(lo_v, hi_v, self.n_v), np.linspace(lo_w, hi_w, self.n_w), indexing="ij"
        )

    def scores(self, view: PlannerView, v: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(objective G, admissible) over the (n_v, n_w) grid."""
        x, y, th = view.position[0], view.position[1], view.heading
        steps = max(2, math.ceil(self.dist_cap / (0.5 * view.map.cell)))
        # arc samples by length: time to cover dist_cap at each v (pure turns: one sim_time)
        vf, wf = v.ravel(), w.ravel()
        horizon = np.where(vf > 1e-9, self.dist_cap / np.maximum(vf, 1e-9), self.sim_time)
        frac = np.linspace(0.0, 1.0, steps + 1)[1:]
        times = horizon[:, None] * frac[None, :]
        vv, ww, tt = vf[:, None], wf[:, None], times
        ang = th + ww * tt
        small = np.abs(ww) < 1e-9
        sw = np.where(small, 1.0, ww)
        px = np.where(small, x + vv * tt * math.cos(th), x + vv / sw * (np.sin(ang) - math.sin(th)))
        py = np.where(small, y + vv * tt * math.sin(th), y - vv / sw * (np.cos(ang) - math.cos(th)))
        scan = self.remembered(view)
        if len(scan):  # only readings an arc could reach
            near = np.hypot(scan[:, 0] - x, scan[:, 1] - y) <= self.dist_cap + 2 * self.radius
            scan = scan[near]
        pts = np.column_stack([px.ravel(), py.ravel()])
        free = clearance(view, pts, self.radius, self.point_radius, scan)
        hit = (free <= 0).reshape(px.shape)
        length = vv * tt  # arc length at each sample [m]
        first = np.where(hit.any(axis=1), np.argmax(hit, axis=1), -1)
        dist = np.where(first >= 0, length[np.arange(len(vf)), np.maximum(first, 0)], self.dist_cap)
        here = clearance(view, np.array([[x, y]]), self.radius, self.point_radius, scan)[0]
        dist = np.where(here <= 0, 0.0, np.minimum(dist, self.dist_cap))
        admissible = (vf <= np.sqrt(2 * dist * self.brake) + 1e-12) & (
            np.abs(wf) <= np.sqrt(2 * np.maximum(dist, 0.0) * self.acc_w) + 1e-12
        )
        admissible |= vf <= 1e-9  # turning on the spot cannot hit what the robot is not touching
        # heading at the pose after sim_time on the arc
        a = th + wf * self.sim_time
        sm = np.abs(wf) < 1e-9
        sw1 = np.where(sm, 1.0, wf)
        ex = np.where(sm, x + vf * self.sim_time * math.cos(th), x + vf / sw1 * (np.sin(a) - math.sin(th)))
        ey = np.where(sm, y + vf * self.sim_time * math.sin(th), y - vf / sw1 * (np.cos(a) - math.cos(th)))
        g = view.goal
        bearing = np.arctan2(g[1] - ey, g[0] - ex)
        heading = 1.0 - np.abs(_wrap(bearing - a)) / math.pi
        velocity = vf / self.v_max
        total = self.alpha * heading + self.beta * dist / self.dist_cap + self.gamma * velocity
        total = total.reshape(v.shape)
        if self.smooth:
            total = _smooth(total)
        return total, admissible.reshape(v.shape)

    def plan(self, view: PlannerView) -> Plan:
        if at_goal(view):
            return make_plan({}, view.goal, view.memory)
        v_a, w_a = self.current(view)
        v, w = self.window(v_a, w_a)
        total, ok = self.scores(view, v, w)
        memory: dict[str, object] = {"pose": (view.position[0], view.position[1], view.heading, view.t)}
        memory["seen"] = tuple(map(tuple, self.seen(view).tolist()))  # tuples: plans compare with ==
        if ok.any():
            k = int(np.argmax(np.where(ok, total, -np.inf)))
            vc, wc = float(v.ravel()[k]), float(w.ravel()[k])
        else:
            vc, wc = 0.0, math.copysign(self.w_max, goal_side(view))
        memory["cmd"] = (vc, wc)
        return from_unicycle(
            vc,
            wc,
            view.position,
            view.heading,
            self.turn_time,
            self.stop_speed,
            goal_side(view),
            memory=memory,
        )


def _smooth(a: np.ndarray) -> np.ndarray:
    """[1 2 1]/4 along both axes, edges replicated."""
    p = np.pad(a, 1, mode="edge")
    r = (p[:-2, :] + 2 * p[1:-1, :] + p[2:, :]) / 4
    return (r[:, :-2] + 2 * r[:, 1:-1] + r[:, 2:]) / 4
