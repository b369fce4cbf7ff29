"""The one adapter from a velocity-space planner's choice to a ``Plan`` (orca, dwa, mpc).

The agent drives every planner's output the same way (``agents.pipeline``): the Aicardi pose
controller (M. Aicardi, G. Casalino, A. Bicchi, A. Balestrino, "Closed loop steering of
unicycle-like vehicles via Lyapunov techniques", 1995) steers for a virtual goal ``e_l`` ahead of
the robot along ``Plan.force`` (``agents.control.lookahead_target``); only the force's DIRECTION
is used, and the controller picks the speed (u = γ cos(α) e_l, saturated at v_max). So a planner
that produces a velocity hands over the direction it wants to move in:

- a world-frame velocity (vx, vy) [m/s] (ORCA): the direction of (vx, vy);
- a unicycle command (v, ω) [m/s, rad/s] (DWA): the heading the robot will have after
  ``turn_time`` seconds of that command, θ + ω·turn_time;
- a predicted path (MPC): the direction from the robot to a point of it (``towards``), with the
  speed that reaches the point in the time the path takes to get there.

``Plan.force`` is that unit direction times ``k_att`` (reported as the "attraction" component, so
the components still sum to the force) and ``Plan.subgoal`` is the point ``reach`` metres along it
(for telemetry and plots).

How a velocity planner stops. Outside the look-ahead distance the controller offers a velocity
planner two speeds only: v_max along a direction ahead (the target then lies at α ≈ 0) and 0,
turning in place, when the direction is perpendicular to the heading (α = ±π/2 gives
u = γ cos(α) e_l = 0 and ω saturated at w_max). A planner that asks to stand still (ORCA's zero
velocity, DWA's fallback ω = ±w_max with v = 0, an MPC whose controls stay at v = 0) therefore
gets a turn in place (the direction heading ± π/2, ``stop_direction``) towards the side it names:
the side of its ω, of its velocity's direction, or of the goal. The robot does not translate (up
to float rounding, and up to the force filter's lag when ``force_tau`` > 0) until the planner's
speed rises again. Before this rule a zero velocity became a zero force, which the look-ahead
reads as "the goal direction" (and MPC's and DWA's mappings gave a direction ahead), so a blocked
planner drove on at v_max. Any speed above zero keeps its direction at the controller's speed;
the named option ``stop_speed`` [m/s] of orca, dwa and mpc (ours, default 0: off) makes every
speed below it a stop too (e.g. v_max / 2: round the planner's speed to the nearer of the two the
controller can give). Within the look-ahead distance of the goal the controller steers for the
goal itself, whatever the plan, and stops there (``agents.pipeline``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from agents.planning.base import Plan, PlannerView, Vec, make_plan

V_EPS = 1e-6  # a speed or turn rate below this is zero [m/s], [rad/s]


def at_goal(view: PlannerView) -> bool:
    """True when the robot sits on its goal (within 1e-9 m): every baseline then returns a zero force."""
    return math.hypot(view.goal[0] - view.position[0], view.goal[1] - view.position[1]) < 1e-9


def stops(speed: float, stop_speed: float) -> bool:
    """True when a planner's speed [m/s] is a stop: zero, or under ``stop_speed`` [m/s]."""
    return abs(speed) <= V_EPS or abs(speed) < stop_speed


def stop_direction(heading: float, side: float) -> float:
    """The direction [rad] that makes the controller turn in place: heading ± π/2, on the side of
    ``side``'s sign (+: left, counter-clockwise; 0 counts as left)."""
    return heading + math.copysign(0.5 * math.pi, side if side != 0 else 1.0)


def goal_side(view: PlannerView) -> float:
    """The signed angle [rad] from the heading to the goal's bearing, in [-π, π]."""
    bearing = math.atan2(view.goal[1] - view.position[1], view.goal[0] - view.position[0])
    return math.remainder(bearing - view.heading, 2 * math.pi)


def _plan(direction: float, p: Vec, k_att: float, reach: float, memory: Mapping[str, object] | None) -> Plan:
    ux, uy = math.cos(direction), math.sin(direction)
    return make_plan({"attraction": (k_att * ux, k_att * uy)}, (p[0] + reach * ux, p[1] + reach * uy), memory)


def from_world_velocity(
    vel: Vec,
    p: Vec,
    heading: float,
    stop_speed: float = 0.0,
    fallback_side: float = 0.0,
    k_att: float = 1.0,
    reach: float = 1.0,
    memory: Mapping[str, object] | None = None,
) -> Plan:
    """Plan for a world-frame velocity (vx, vy) [m/s] chosen at pose (p [m], heading [rad]).

    A stop (see ``stops``) turns in place towards the velocity's side of the heading, or, for a
    velocity with no direction, towards ``fallback_side``'s sign (the goal's side, say)."""
    speed = math.hypot(vel[0], vel[1])
    if stops(speed, stop_speed):
        side = math.remainder(math.atan2(vel[1], vel[0]) - heading, 2 * math.pi) if speed > V_EPS else 0.0
        return _plan(stop_direction(heading, side if side != 0 else fallback_side), p, k_att, reach, memory)
    return _plan(math.atan2(vel[1], vel[0]), p, k_att, reach, memory)


def from_unicycle(
    v: float,
    w: float,
    p: Vec,
    heading: float,
    turn_time: float,
    stop_speed: float = 0.0,
    fallback_side: float = 0.0,
    k_att: float = 1.0,
    reach: float = 1.0,
    memory: Mapping[str, object] | None = None,
) -> Plan:
    """Plan for a unicycle command v [m/s], w [rad/s] at pose (p, heading [rad]); see module doc.

    A stop (v zero or under ``stop_speed``) turns in place on the side of w (of ``fallback_side``
    when w is 0)."""
    if stops(v, stop_speed):
        return _plan(stop_direction(heading, w if abs(w) > V_EPS else fallback_side), p, k_att, reach, memory)
    direction = heading + w * turn_time
    if v < 0:  # driving backwards: the robot moves opposite to its heading
        direction += math.pi
    return _plan(direction, p, k_att, reach, memory)


def towards(
    q: Vec,
    p: Vec,
    heading: float,
    speed: float,
    stop_speed: float = 0.0,
    side: float = 0.0,
    k_att: float = 1.0,
    memory: Mapping[str, object] | None = None,
) -> Plan:
    """Plan for a path point q [m] the planner wants to reach from p [m] at ``speed`` [m/s].

    A stop (q == p, or a speed under ``stop_speed``) turns in place towards ``side``'s sign (the
    planner's first turn rate, say)."""
    dx, dy = q[0] - p[0], q[1] - p[1]
    d = math.hypot(dx, dy)
    if d <= V_EPS or stops(speed, stop_speed):
        return _plan(stop_direction(heading, side), p, k_att, 1.0, memory)
    return _plan(math.atan2(dy, dx), p, k_att, d, memory)
