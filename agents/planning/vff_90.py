"""VFF with the 90° auxiliary force (the dissertation's §II.C eq. 5, §III.D).

Source: the dissertation this project reproduces, after its reference [11]: instead of a sum of
repulsions, one repulsion (from the nearest occupied cell) plus a force perpendicular to the
attraction, of the attraction's magnitude, weighted by a non-normalized Gaussian of the angle ψ
between the goal direction and the obstacle direction:

    F_total = F_att + F_rep + F_90,   F_90 = s U(d*) K_att exp(-ψ² / (2 σ²)) perp(û_att),

σ = 30° [choice], perp the left normal, s = ±1 the side. The danger U(d*) factor is ours: it is
1 throughout the danger zone for the dissertation's α = 0 (so F_90 has the attraction's
magnitude, as described) and makes F_90 vanish continuously at d_max for α > 0.

Side, ``side`` (default "right"): the dissertation (§III.D) says the 90° force "always has the
same direction", effective in some cases and leading to local minima in others, and its Fig. 8
robot "begins to go to the right". So by default F_90 always points to the robot's right of the
attraction (s = -1); ``side = "left"`` is the mirror image.

``side = "towards-goal"`` (OUR OPTION, off by default): the goal's side of the obstacle direction,
s = sign((q - p) × (g - p)), ties to the left, chosen when the force is inserted and kept in
``Plan.memory`` (hysteresis) until the nearest obstacle is farther than d_max + ``release``
(default 0 m, the literal "until the danger drops to 0"; with α = 0 the danger is a step at d_max
and a robot sliding along that boundary crosses it every other tick, which a margin such as
0.3 m smooths over).

``obstacle`` (default "map"): the obstacle F_90 answers is the nearest occupied cell of the known
map; obstacle points and agents repel as in every variant (``forces``) but do not steer F_90.
``obstacle = "nearest"`` (OUR OPTION, off by default): the nearest of the map cell, the obstacle
points (the held camera point, shared points) and the other agents' rims, each within its own
danger distance. The dissertation's eq. 5 replaces "a sum of repulsion forces" by "only a
repulsion force and a force perpendicular", without saying which obstacles count; this reading
lets a person or a robot dead ahead, which the map does not hold, turn the robot aside.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from agents.planning.base import Plan, PlannerParams, PlannerView, Vec, danger, make_plan, register
from agents.planning.forces import attraction, dynamic_terms, map_repulsion, unit


@register("vff-90")
@dataclass(frozen=True)
class Vff90(PlannerParams):
    sigma_deg: float = 30.0  # width of the Gaussian weighting of ψ [deg]
    side: Literal["right", "left", "towards-goal"] = "right"  # F_90's side (see above) [-]
    release: float = 0.0  # "towards-goal": the side is forgotten beyond d_max + release [m]
    obstacle: Literal["map", "nearest"] = "map"  # what F_90 answers (see above) [-]

    def __post_init__(self) -> None:
        super().__post_init__()
        if not self.sigma_deg > 0:
            raise ValueError(f"planner parameter 'sigma_deg' must be > 0, got {self.sigma_deg!r}")
        if self.release < 0:
            raise ValueError(f"planner parameter 'release' must be >= 0, got {self.release!r}")

    def plan(self, view: PlannerView) -> Plan:
        p, g = view.position, view.goal
        horizon = self.horizon(math.hypot(g[0] - p[0], g[1] - p[1]))
        parts = dynamic_terms(view, self, horizon)
        att = attraction(p, g, self.k_att)
        rep, d, q, u = map_repulsion(view.map, p, self, horizon, view.heading)
        parts["attraction"], parts["repulsion"] = att, rep
        if self.obstacle == "nearest":
            d, q, u = _nearest(view, self, horizon, (d, q, u))
            if u > 0.0 and d > 0:
                rep = unit(p[0] - q[0], p[1] - q[1])  # only the direction is read below
        ux, uy = unit(g[0] - p[0], g[1] - p[1])
        if self.side != "towards-goal":
            if u > 0.0 and (ux != 0.0 or uy != 0.0):
                sign = -1.0 if self.side == "right" else 1.0
                mag = sign * u * self.k_att * self._gauss(p, q, d, rep, ux, uy)
                parts["auxiliary"] = (-uy * mag, ux * mag)
            return make_plan(parts, g, None)
        side = _kept_side(view.memory)
        if side is not None and d > self.d_max + self.release:
            side = None  # out of the danger zone (with the release margin): forget the side
        if u == 0.0 or (ux == 0.0 and uy == 0.0):
            return make_plan(parts, g, None if side is None else {"side": side})
        ox, oy = unit(q[0] - p[0], q[1] - p[1]) if d > 0 else (-rep[0], -rep[1])
        ox, oy = unit(ox, oy)
        cross = ox * uy - oy * ux  # > 0: the goal is left of the obstacle direction
        if side is None:
            side = 1 if cross >= 0 else -1
        mag = side * u * self.k_att * self._gauss(p, q, d, rep, ux, uy)
        parts["auxiliary"] = (-uy * mag, ux * mag)
        return make_plan(parts, g, {"side": side})

    def _gauss(self, p: Vec, q: Vec, d: float, rep: Vec, ux: float, uy: float) -> float:
        """exp(-ψ²/(2σ²)), ψ the angle between the goal direction û and the obstacle direction."""
        ox, oy = unit(q[0] - p[0], q[1] - p[1]) if d > 0 else unit(-rep[0], -rep[1])
        psi = math.atan2(abs(ox * uy - oy * ux), ox * ux + oy * uy)  # [rad], in [0, π]
        sigma = math.radians(self.sigma_deg)
        return math.exp(-psi * psi / (2 * sigma * sigma))


def _nearest(
    view: PlannerView, prm: PlannerParams, horizon: float, best: tuple[float, Vec, float]
) -> tuple[float, Vec, float]:
    """(d [m], nearest point [m], danger U) of the nearest obstacle of any kind in its danger zone,
    starting from the map's ``best``."""
    p = view.position
    if best[2] == 0.0:
        best = (math.inf, best[1], 0.0)
    for x, y in view.points.tolist():
        d = math.hypot(p[0] - x, p[1] - y)
        if 0 < d < best[0] and d <= horizon:
            u = danger(d, prm.d_min, prm.point_reach, prm.alpha)
            if u > 0.0:
                best = (d, (x, y), u)
    for x, y, r in view.agents.tolist():
        c = math.hypot(p[0] - x, p[1] - y)
        d = c - r
        if c > 0 and d < best[0] and d <= horizon:
            u = danger(d, prm.d_min, prm.point_reach, prm.alpha)
            if u > 0.0:
                best = (max(d, 0.0), (x + r * (p[0] - x) / c, y + r * (p[1] - y) / c), u)
    return best if best[2] > 0.0 else (math.inf, best[1], 0.0)


def _kept_side(memory: object) -> int | None:
    if isinstance(memory, dict) or hasattr(memory, "get"):
        side = memory.get("side")
        if side in (1, -1):
            return int(side)
    return None
