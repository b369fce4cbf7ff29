"""The paper's simulations S1-S4 (seeds/003 §III.C-F, PAPER.md) as in-process closed loops.

No network and no physics engine: planner + Aicardi controller (agents/control.py) + exact
unicycle steps on the ``lab`` map with the truth pose, the paper's gains (γ = 0.4, λ = 0.1,
k = 0.8, h = 1.5, v_max = 0.15 m/s, w_max = 1 rad/s, e_l = 1 m, dt = 0.1 s) and planner
parameters (K_rep 2, K_att 1, α 0, d_max 2.7 m, d_min 0). The start/goal pairs in SCENARIOS are
the built-in scenarios' starts and goals, found by search with these loops (S1's with the full
simulation, where its trap is narrower: see tests/test_planner_outcomes.py).

Measures:
- arrived: within 0.05 m of the goal (inside e_l the controller drives to the goal itself);
- stalled: never arrived and moved less than 0.3 m over the last 30 s;
- clearance: minimum over the run of the distance from the robot's centre to the nearest static
  shape minus the robot radius (0.2 m); a collision would make it <= 0;
- oscillation: sign changes of the commanded turn rate (counting only |ω| > 0.2 rad/s) per metre
  travelled: how often the robot swings its heading back and forth along its path.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
import pytest

from agents.control import ControllerParams, aicardi, lookahead_target, unicycle_step
from agents.planning import KnownMap, PlannerView, make_planner
from world.maps import Polygon, lab

GEOM = lab()
LAB = KnownMap.from_dict(GEOM.known())
PAPER = ControllerParams(gamma=0.4, lam=0.1, k=0.8, h=1.5, v_max=0.15, w_max=1.0, e_l=1.0)
DT = 0.1  # [s]
DURATION = 400.0  # [s]
RADIUS = 0.2  # robot radius [m]
ARRIVED = 0.05  # [m]
NO_POINTS = np.zeros((0, 2))
NO_AGENTS = np.zeros((0, 3))

Point = tuple[float, float]


@dataclass(frozen=True)
class Scenario:
    start: Point  # [m]
    goal: Point  # [m]
    planner: str
    description: str


S1 = ((10.41, 2.78), (3.8, 10.0))  # lower corridor -> top-left, behind the cell's left end [m]
S2_MINIMUM = ((6.5, 9.4), (9.9, 5.3))  # upper passage -> the notch right of the protuberance [m]
S2_OSCILLATION = ((17.7, 8.3), (2.7, 0.4))  # right of the cell -> lower left corner [m]
ALIGNED = ((3.5, 6.9), (15.9, 8.0))  # the cell's centre of mass lies on the start-goal line [m]

SCENARIOS = {
    "s1-vff-minimum": Scenario(
        *S1, "vff", "classic VFF stalls where the protuberance's danger zone meets the cell's"
    ),
    "s3-com-passes": Scenario(*S1, "vff-com", "centre-of-mass repulsion passes the cell where S1 stalled"),
    "s2-vff90-minimum": Scenario(
        *S2_MINIMUM, "vff-90", "the kept 90° side takes the robot sideways into a local minimum"
    ),
    "s2-vff90-oscillation": Scenario(
        *S2_OSCILLATION, "vff-90", "the 90° force makes the robot swing its heading and arrive late"
    ),
    "s3-com-aligned": Scenario(
        *ALIGNED, "vff-com", "start, centre of mass and goal aligned: the robot stalls at the cell's end"
    ),
    "s4-com-aux-aligned": Scenario(
        *ALIGNED, "vff-com-aux", "the auxiliary point escapes the aligned case on a longer path"
    ),
}


@dataclass(frozen=True)
class Run:
    xy: np.ndarray  # (T, 2) positions [m]
    w: np.ndarray  # (T - 1,) commanded turn rates [rad/s]
    arrived: float | None  # arrival time [s]
    subgoals: np.ndarray  # (T - 1, 2) the planner's sub-goals [m]

    @property
    def length(self) -> float:
        return float(np.hypot(*np.diff(self.xy, axis=0).T).sum())

    @property
    def stalled(self) -> bool:
        k = round(30.0 / DT)
        return self.arrived is None and float(np.hypot(*(self.xy[-1] - self.xy[-1 - k]))) < 0.3

    @property
    def clearance(self) -> float:
        return float(distance_to_map(self.xy).min()) - RADIUS

    @property
    def oscillation(self) -> float:
        s = np.sign(self.w[np.abs(self.w) > 0.2])
        return float(np.count_nonzero(s[1:] != s[:-1])) / max(self.length, 1e-9)


def distance_to_map(xy: np.ndarray) -> np.ndarray:
    """(T,) signed distance [m] from each point to the nearest static shape (vectorized
    ``MapGeometry.distance``; every lab shape is a convex polygon)."""
    best = np.full(len(xy), np.inf)
    for shape in GEOM.shapes:
        assert isinstance(shape, Polygon)
        a = np.array(shape.points)
        e = np.roll(a, -1, axis=0) - a  # (E, 2) edges, counter-clockwise
        r = xy[:, None, :] - a[None]  # (T, E, 2)
        t = np.clip((r * e).sum(-1) / (e * e).sum(-1), 0.0, 1.0)
        d = np.hypot(*(r - t[..., None] * e).transpose(2, 0, 1)).min(axis=1)
        inside = (e[None, :, 0] * r[..., 1] - e[None, :, 1] * r[..., 0] >= 0).all(axis=1)
        best = np.minimum(best, np.where(inside, -d, d))
    return best


@functools.cache
def rollout(planner: str, start: Point, goal: Point, duration: float = DURATION) -> Run:
    """Closed loop with the truth pose; the robot starts facing its goal."""
    plan = make_planner({"name": planner}).plan
    pose = (*start, math.atan2(goal[1] - start[1], goal[0] - start[0]))
    target_goal = (*goal, None)
    memory = None
    xy, ws, subgoals = [start], [], []
    arrived = None
    for i in range(round(duration / DT)):
        out = plan(PlannerView(LAB, (pose[0], pose[1]), pose[2], goal, NO_POINTS, NO_AGENTS, memory, i * DT))
        memory = out.memory
        target = lookahead_target(pose, target_goal, out.force, PAPER.e_l)
        ctrl = aicardi(pose, target, PAPER)
        pose = unicycle_step(pose, ctrl.v, ctrl.w, DT)
        xy.append((pose[0], pose[1]))
        ws.append(ctrl.w)
        subgoals.append(out.subgoal)
        if math.hypot(pose[0] - goal[0], pose[1] - goal[1]) < ARRIVED:
            arrived = (i + 1) * DT
            break
    return Run(np.array(xy), np.array(ws), arrived, np.array(subgoals))


def run(name: str) -> Run:
    sc = SCENARIOS[name]
    return rollout(sc.planner, sc.start, sc.goal)


def protuberance_distance(p: np.ndarray) -> float:
    (prot,) = [s for s in GEOM.shapes if s.name == "cell-protuberance"]
    xs, ys = zip(*prot.points, strict=True)  # type: ignore[attr-defined]
    dx = max(min(xs) - p[0], 0.0, p[0] - max(xs))
    dy = max(min(ys) - p[1], 0.0, p[1] - max(ys))
    return math.hypot(dx, dy)


def test_clearance_helper_matches_the_geometry() -> None:
    rng = np.random.default_rng(0)
    pts = np.column_stack([rng.uniform(-1, 21, 300), rng.uniform(-2, 12, 300)])
    assert distance_to_map(pts) == pytest.approx([GEOM.distance(*p) for p in pts], abs=1e-9)


def test_scenario_points_are_in_free_space() -> None:
    for sc in SCENARIOS.values():
        for p in (sc.start, sc.goal):
            assert GEOM.distance(*p) > 0.5, sc


def test_s1_classic_vff_stalls_at_the_protuberance() -> None:
    r = run("s1-vff-minimum")
    assert r.arrived is None and r.stalled
    assert r.clearance > 0
    assert protuberance_distance(r.xy[-1]) < 2.8  # stuck on the edge of the protuberance's danger zone


def test_s3_centre_of_mass_passes_where_s1_stalled() -> None:
    r = run("s3-com-passes")
    assert r.arrived is not None and r.arrived <= DURATION
    assert r.clearance > 0


def test_s2_vff90_goes_sideways_into_a_local_minimum() -> None:
    r = run("s2-vff90-minimum")
    assert r.arrived is None and r.stalled and r.clearance > 0
    start, goal = S2_MINIMUM
    # it went sideways along the cell, past the goal's side, before stalling
    assert r.xy[-1][0] - start[0] > 2.0 and r.xy[-1][0] - goal[0] > 1.5


def test_s2_vff90_oscillates() -> None:
    sc = SCENARIOS["s2-vff90-oscillation"]
    r, classic = run("s2-vff90-oscillation"), rollout("vff", sc.start, sc.goal)
    assert r.clearance > 0 and classic.arrived is not None
    assert r.oscillation > 2 * classic.oscillation
    assert r.arrived is None or r.arrived > 1.3 * classic.arrived  # and it pays in time


def test_s3_aligned_com_is_slow_and_s4_aux_escapes_faster_on_a_longer_path() -> None:
    start, goal = ALIGNED
    c = LAB.components[1].center
    # aligned: the centre of mass lies within 0.2 m of the start-goal line, between start and goal
    (dx, dy), (cx, cy) = np.subtract(goal, start), np.subtract(c, start)
    assert abs(dx * cy - dy * cx) / math.hypot(dx, dy) < 0.2
    assert 0 < (dx * cx + dy * cy) / (dx * dx + dy * dy) < 1
    com, aux = run("s3-com-aligned"), run("s4-com-aux-aligned")
    assert aux.arrived is not None and aux.clearance > 0 and com.clearance > 0
    assert com.arrived is None or com.arrived > aux.arrived
    straight = math.dist(start, goal)
    assert aux.length > straight
    if com.arrived is not None:
        assert aux.length > com.length
    assert (np.hypot(*(aux.subgoals - np.array(goal)).T) > 1e-9).any()  # it did steer for a sub-goal
