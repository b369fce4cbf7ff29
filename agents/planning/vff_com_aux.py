"""Centre-of-mass VFF plus an auxiliary attraction point (the dissertation's §II.C eq. 8,
Figure 3, §III.F).

Source: the dissertation this project reproduces: "after choosing the robot goal the algorithm
adds a second attraction force, causing the robot to address that force before finally moving on
to the final goal"; to choose it, "measure the angle between the agent and center of mass, and
center of mass and the final objective ... if it is greater than 60 degrees, insert an auxiliary
attraction force, which goes from the object boundary, is aligned with the center of mass and has
an angle with half the magnitude of the angle calculated previously".

Our reading, made precise:
- The obstacle in the way is the nearest non-border component (``grid``) within d_max (and within
  the goal horizon when that is on); c is its centre of mass (with the planner's ``weights``).
- β is the signed angle AT c from (p - c) to (g - c): only the angle at c is large (180°) when
  start, centre and goal are aligned - the case this variant exists for - and only then is "half
  the angle" a direction between the robot and the goal as seen from c.
- If |β| > ``beta_deg`` (60° [dissertation]) a temporary goal q is inserted on the ray from c
  rotated by β/2 from (p - c) towards (g - c), at the obstacle boundary (where the ray last leaves
  the component's cells) plus d_min + ``margin`` (default 0: "from the object boundary"). The
  ray is sampled outwards every two cells, with the clearance (distance to the nearest mapped
  obstacle) at each sample:
  ``placement = "boundary"`` (default, the literal reading): the first sample at least
  d_min + margin beyond the boundary that is also that far from every mapped obstacle (so q does
  not land in the notch between the cell and its protuberance, or in a wall); failing that within
  d_max + margin, the sample of largest clearance.
  ``placement = "clearance"`` (OUR OPTION): q is the first local maximum of the clearance beyond
  that distance, the middle of the free space beside the obstacle at that bearing.
  When β is ~180° (|sin β| below 1e-9) the side is the one the robot is on relative to the line
  c -> g, ties to the left.
- ``aux_mode = "add"`` (default, the dissertation's "adds a second attraction force"): while q is
  held (in ``Plan.memory``) the robot is attracted to the goal ("attraction") AND to q
  ("auxiliary", K_att (q - p)/|q - p|); ``Plan.subgoal`` is q. ``aux_mode = "replace"`` (OUR
  OPTION): the attraction is towards q only ("attraction" is then zero).
- q is dropped when reached (|p - q| < ``reach``) or when |β| (measured for the same obstacle)
  falls below ``beta_deg``; then the robot is attracted to g alone, or to a new q if the rule fires
  again.
Repulsion, centre-of-mass force, agents and points are those of ``vff-com`` throughout.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Literal

import numpy as np

from agents.planning.base import Plan, PlannerView, Vec, make_plan, register
from agents.planning.forces import attraction
from agents.planning.grid import KnownMap
from agents.planning.vff_com import Memo, VffCenterOfMass

_TIE = 1e-9  # |sin β| below which start, centre and goal count as aligned


@register("vff-com-aux")
@dataclass(frozen=True)
class VffCenterOfMassAux(VffCenterOfMass):
    beta_deg: float = 60.0  # insert q when |β| exceeds this [deg] [paper]
    margin: float = 0.0  # distance of q beyond the obstacle boundary, on top of d_min [m]
    reach: float = 0.5  # q is reached within this distance [m]
    placement: Literal["boundary", "clearance"] = "boundary"  # where on the ray q goes
    aux_mode: Literal["add", "replace"] = "add"  # q's attraction adds to the goal's, or replaces it

    def __post_init__(self) -> None:
        super().__post_init__()
        if not 0 < self.beta_deg < 180:
            raise ValueError(f"planner parameter 'beta_deg' must be in (0, 180), got {self.beta_deg!r}")
        if self.margin < 0:
            raise ValueError(f"planner parameter 'margin' must be >= 0, got {self.margin!r}")
        if not self.reach > 0:
            raise ValueError(f"planner parameter 'reach' must be > 0, got {self.reach!r}")

    def plan(self, view: PlannerView) -> Plan:
        m, p, g = view.map, view.position, view.goal
        horizon = self.horizon(math.hypot(g[0] - p[0], g[1] - p[1]))
        threshold = math.radians(self.beta_deg)
        memo: Memo = {}
        held = _held(view.memory, len(m.components))
        if held is not None:
            q, k = held
            beta = _beta(p, self.center(m, k, p, q, memo), g)
            if math.hypot(q[0] - p[0], q[1] - p[1]) < self.reach or abs(beta) < threshold:
                held = None
        if held is None:
            near = self._in_the_way(m, p, horizon)
            if near is not None:
                c = self.center(m, near, p, g, memo)
                beta = _beta(p, c, g)
                if abs(beta) > threshold:
                    held = (self._aux_point(m, near, p, c, g, beta), near)
        target = g if held is None else held[0]
        parts = self.base_terms(view, horizon, target, memo)
        if held is None:
            parts["attraction"] = attraction(p, g, self.k_att)
            return make_plan(parts, g, None)
        parts["auxiliary"] = attraction(p, target, self.k_att)
        if self.aux_mode == "add":
            parts["attraction"] = attraction(p, g, self.k_att)
        return make_plan(parts, target, {"aux": target, "component": held[1]})

    def _in_the_way(self, m: KnownMap, p: Vec, horizon: float) -> int | None:
        best, best_d = None, math.inf
        for comp in m.components:
            if comp.border:
                continue
            d = m.component_nearest(p, comp.index)[0]
            if d < self.d_max and d <= horizon and d < best_d:
                best, best_d = comp.index, d
        return best

    def _aux_point(self, m: KnownMap, k: int, p: Vec, c: Vec, g: Vec, beta: float) -> Vec:
        ax, ay = p[0] - c[0], p[1] - c[1]
        if abs(math.sin(beta)) < _TIE and math.cos(beta) < 0:  # aligned: the robot's side of c -> g
            side = (g[0] - c[0]) * ay - (g[1] - c[1]) * ax  # > 0: robot left of c -> g
            beta = -math.pi if side >= 0 else math.pi  # rotate (p - c) onto the left (right) side
        half = beta / 2
        n = math.hypot(ax, ay)
        ax, ay = (ax / n, ay / n) if n > 0 else (1.0, 0.0)
        dx = ax * math.cos(half) - ay * math.sin(half)
        dy = ax * math.sin(half) + ay * math.cos(half)
        t0 = _exit_distance(m, k, c, (dx, dy))
        want = self.d_min + self.margin  # clearance asked of q [m]
        step = 2 * m.cell  # [m]
        steps = max(1, math.ceil((self.d_max + want) / step))
        best, best_clear = (c[0] + t0 * dx, c[1] + t0 * dy), -math.inf
        for i in range(1, steps + 1):  # outwards from the boundary, two cells at a time
            t = t0 + i * step
            q = (c[0] + t * dx, c[1] + t * dy)
            clear = m.nearest(q)[0]
            far_enough = t - t0 >= want - 1e-9
            if self.placement == "boundary":
                if far_enough and clear >= want:
                    return q
            elif not far_enough:
                continue
            elif clear < best_clear - 1e-9:
                return best  # past the middle of the free space at this bearing
            if clear > best_clear:
                best, best_clear = q, clear
        return best


def _beta(p: Vec, c: Vec, g: Vec) -> float:
    """Signed angle at c from (p - c) to (g - c) [rad], in (-π, π]."""
    ax, ay = p[0] - c[0], p[1] - c[1]
    bx, by = g[0] - c[0], g[1] - c[1]
    return math.atan2(ax * by - ay * bx, ax * bx + ay * by)


def _exit_distance(m: KnownMap, k: int, c: Vec, d: Vec) -> float:
    """Distance [m] from c along the unit ray d to where it last leaves component k's cells."""
    rim = m.components[k].rim  # the last cell a ray leaves is on the rim
    frame = np.array(((d[0], d[1]), (d[1], -d[0])))  # rows: along the ray, across it
    t, across = frame @ rim - (frame @ np.asarray(c))[:, None]  # rim cell centres relative to c [m]
    reach = 0.5 * m.cell * (abs(d[0]) + abs(d[1]))  # a square cell's half-extent across the ray
    t_hit = float(np.where(np.abs(across) <= reach, t, -np.inf).max())
    return t_hit + reach if t_hit > 0 else 0.0


def _held(memory: Mapping[str, object] | None, n: int) -> tuple[Vec, int] | None:
    if memory is None or "aux" not in memory:
        return None
    q, k = memory.get("aux"), memory.get("component")
    if not (isinstance(q, tuple) and len(q) == 2 and isinstance(k, int) and 0 <= k < n):
        return None
    return (float(q[0]), float(q[1])), k
