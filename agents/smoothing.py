"""The force the controller steers by: the planner's resultant, low-pass filtered in time.

Why (measured: ``rasteirinho`` t3, t4, s5-opposite, s5-perpendicular, README "Chattering"): with
the sources' constant danger (alpha = 0) an obstacle or agent repels at full strength inside
its danger distance and not at all outside, so the resultant force jumps where two robots
meet. The look-ahead turns that jump into a virtual goal that leaps from 1 m ahead to 1 m
behind, and the saturated Aicardi controller answers it at once with +v_max / -v_max: the
robots sit on the zone's edge for tens of seconds, reversing speed every few ticks (in t3, 25
speed reversals per metre driven, the median of 30 members). Where the map is felt through the
camera's cone (``map_fov_deg = 57``, the T scenarios) a wall entering and leaving the cone as the
robot turns is a second switch of the same kind. The closed loop is a switched system chattering on its
switching surface (V. I. Utkin, "Variable structure systems with sliding modes", IEEE TAC
22(2), 1977); with alpha > 0 (a continuous field) the reversals vanish, while the look-ahead
distance and the saturation levels barely change them. The cure that keeps the sources' field
and gains is to regularise the switch in time: the controller follows

    F_f(k) = F_f(k-1) + dt / (tau + dt) (F(k) - F_f(k-1)),    F_f(0) = F(0)

(a first-order lag, the backward-Euler discretisation of tau dF_f/dt = F - F_f). The time
constant to use is the controller's own: tau = 1/γ = 2.5 s (γ = 0.4 1/s, the forward-speed gain of
the Aicardi law, u = γ cos(α) e), the time the closed loop needs to follow a change of its
target anyway; a force that switches faster than that only makes the saturated controller reverse.
At that tau the reversals fall under the bound docs/fidelity.md justifies (γ / v_max = 2.67 per
metre: one reversal per distance full speed covers in 1/γ) in t3, t4, s5-opposite and
s5-perpendicular (30-member families, docs/fidelity/chatter-*), every robot still arriving in t3,
t4 and s5-opposite, none colliding; tau = 1 s halves them only. Our option, off by default
(``controller.force_tau = 0``, the sources' algorithm): the field's switch is the cause, the filter
only regularises it in time.
"""

from __future__ import annotations

Vec = tuple[float, float]


def smooth_force(previous: Vec | None, force: Vec, dt: float, tau: float) -> Vec:
    """The filtered force after one tick of ``dt`` [s] with time constant ``tau`` [s] (0: off)."""
    if tau <= 0.0 or previous is None:
        return force
    a = dt / (tau + dt)
    return (previous[0] + a * (force[0] - previous[0]), previous[1] + a * (force[1] - previous[1]))
