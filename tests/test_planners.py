"""The VFF planner family (agents/planning): registry contract, danger level, grid, forces."""

from __future__ import annotations

import importlib
import math
import pkgutil
import subprocess
import sys
from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agents.planning import (
    COMPONENT_KEYS,
    PLANNER_MODULES,
    KnownMap,
    Plan,
    PlannerParams,
    PlannerView,
    danger,
    make_planner,
    planner_class,
    planner_names,
    register,
)
from agents.planning.vff_com_aux import _beta
from world.maps import lab

GEOM = lab()
LAB = KnownMap.from_dict(GEOM.known())
NO_POINTS = np.zeros((0, 2))
NO_AGENTS = np.zeros((0, 3))
XMIN, YMIN, XMAX, YMAX = GEOM.bounds  # free space inside the walls [m]


def box_of(name: str) -> tuple[float, float, float, float]:
    """(x0, y0, x1, y1) of a named lab rectangle [m]: tests follow the map, not copies of it."""
    (shape,) = [s for s in GEOM.shapes if s.name == name]
    xs, ys = zip(*shape.points, strict=True)  # type: ignore[attr-defined]
    return min(xs), min(ys), max(xs), max(ys)


CELL = box_of("cell")
PROT = box_of("cell-protuberance")
PROT_X = (PROT[0] + PROT[2]) / 2  # [m]
BELOW_PROT = (PROT_X, PROT[1] - 1.8)  # 1.8 m below the protuberance, nothing else as near [m]


def view(p, g, points=NO_POINTS, agents=NO_AGENTS, memory=None, m=LAB) -> PlannerView:
    return PlannerView(m, p, 0.0, g, np.asarray(points, float), np.asarray(agents, float), memory, 0.0)


def free_point(rng: np.random.Generator, clearance: float = 0.3) -> tuple[float, float]:
    while True:
        p = (float(rng.uniform(XMIN, XMAX)), float(rng.uniform(YMIN, YMAX)))
        if GEOM.distance(*p) > clearance:
            return p


def random_view(rng: np.random.Generator) -> PlannerView:
    p, g = free_point(rng), free_point(rng)
    if rng.random() < 0.1:
        g = (p[0] + float(rng.uniform(-0.5, 0.5)), p[1] + float(rng.uniform(-0.5, 0.5)))
    pts = [free_point(rng, 0.0) for _ in range(int(rng.integers(0, 3)))]
    if rng.random() < 0.1:
        pts.append(p)  # a point exactly at the robot must not give NaN
    ags = [(*free_point(rng, 0.0), 0.2) for _ in range(int(rng.integers(0, 3)))]
    return view(p, g, np.array(pts).reshape(-1, 2), np.array(ags).reshape(-1, 3))


def finite(v) -> bool:
    return all(math.isfinite(x) for x in v)


# --- contract over the whole registry -------------------------------------------------------------


def test_registry_holds_the_paper_family() -> None:
    assert {"vff", "vff-90", "vff-com", "vff-com-aux"} <= set(planner_names())


@pytest.mark.parametrize("name", planner_names())
def test_contract_finite_complete_deterministic(name: str) -> None:
    planner = make_planner({"name": name})
    rng = np.random.default_rng(7)
    for _ in range(150):
        v = random_view(rng)
        a, b = planner.plan(v), planner.plan(v)
        assert isinstance(a, Plan)
        assert a == b  # deterministic
        assert set(a.components) == set(COMPONENT_KEYS)
        assert finite(a.force) and finite(a.subgoal)
        assert all(finite(c) for c in a.components.values())
        total = np.sum(list(a.components.values()), axis=0)
        assert a.force == pytest.approx(tuple(total), abs=1e-12)
        # the memory handed back is accepted, and the loop stays finite
        nxt = planner.plan(view(v.position, v.goal, v.points, v.agents, a.memory))
        assert finite(nxt.force) and finite(nxt.subgoal)


@pytest.mark.parametrize("name", planner_names())
def test_contract_robot_inside_an_obstacle_or_outside_the_map(name: str) -> None:
    planner = make_planner({"name": name})
    inside = (PROT_X, (PROT[1] + PROT[3]) / 2)
    for p in [inside, (XMIN - 0.1, 3.0), (-5.0, -5.0), (25.0, 3.0)]:
        plan = planner.plan(view(p, (3.0, 3.0)))
        assert finite(plan.force) and finite(plan.subgoal)
    at_goal = planner.plan(view((3.0, 3.0), (3.0, 3.0)))
    assert at_goal.force == (0.0, 0.0) and at_goal.subgoal == (3.0, 3.0)


@pytest.mark.parametrize(  # the VFF family's shared parameters; the baselines: test_baseline_planners
    "name", [n for n in planner_names() if issubclass(planner_class(n), PlannerParams)]
)
def test_contract_rejects_unknown_and_bad_parameters(name: str) -> None:
    with pytest.raises(ValueError, match=r"unknown parameter 'k_rp'.*did you mean 'k_rep'"):
        make_planner({"name": name, "k_rp": 1.0})
    for bad in [
        {"d_max": 0.0},
        {"d_min": 3.0},
        {"k_rep": -1.0},
        {"k_att": -0.1},
        {"alpha": -1.0},
        {"k_rep": "2"},
        {"k_att": True},
        {"d_max": math.nan},
        {"goal_horizon": 1},
    ]:
        with pytest.raises(ValueError):
            make_planner({"name": name, **bad})
    assert make_planner({"name": name, "k_rep": 1.5, "d_max": 3}) == make_planner(
        {"name": name, "k_rep": 1.5, "d_max": 3.0}
    )


def test_make_planner_errors_teach() -> None:
    with pytest.raises(ValueError, match=r"unknown planner 'vff-comm'.*did you mean 'vff-com'.*known: .*vff"):
        make_planner({"name": "vff-comm"})
    with pytest.raises(ValueError, match="needs a 'name'"):
        make_planner({"k_rep": 1.0})
    with pytest.raises(ValueError, match=r"'weights'.*'unit'"):
        make_planner({"name": "vff-com", "weights": "heavy"})
    with pytest.raises(ValueError, match="'repulsion'"):
        make_planner({"name": "vff", "repulsion": "sum"})
    with pytest.raises(ValueError, match="window"):
        make_planner({"name": "vff", "window": 32})
    with pytest.raises(ValueError, match="sigma_deg"):
        make_planner({"name": "vff-90", "sigma_deg": 0.0})
    with pytest.raises(ValueError, match="k_cent"):
        make_planner({"name": "vff-com", "k_cent": -1.0})
    with pytest.raises(ValueError, match="beta_deg"):
        make_planner({"name": "vff-com-aux", "beta_deg": 200.0})
    assert make_planner({"name": "vff-com", "k_cent": None}).k_cent is None


def test_register_refuses_a_duplicate_name() -> None:
    with pytest.raises(ValueError, match="already registered"):

        @register("vff")
        @dataclass(frozen=True)
        class Again(PlannerParams):
            def plan(self, view: PlannerView) -> Plan:  # pragma: no cover
                raise NotImplementedError


def test_the_name_table_is_what_the_modules_register() -> None:
    """Every module of the package imported: each name is registered by the module the table
    names for it, and no module registers a name the table lacks (``make_planner`` would never
    import it)."""
    import agents.planning as package

    for info in pkgutil.iter_modules(package.__path__):
        importlib.import_module(f"agents.planning.{info.name}")
    assert set(planner_names()) == set(PLANNER_MODULES)
    for name, module in PLANNER_MODULES.items():
        assert planner_class(name).__module__ == module


def test_register_refuses_a_table_name_from_another_module(monkeypatch: pytest.MonkeyPatch) -> None:
    from agents.planning import base

    monkeypatch.delitem(base._REGISTRY, "mpc", raising=False)  # as before mpc's module is imported
    with pytest.raises(ValueError, match=r"'mpc' is already registered by agents\.planning\.mpc"):

        @register("mpc")
        @dataclass(frozen=True)
        class NotMpc(PlannerParams):
            def plan(self, view: PlannerView) -> Plan:  # pragma: no cover
                raise NotImplementedError


def test_an_agent_imports_only_the_planner_it_runs() -> None:
    """A fresh interpreter: the agent's modules and a vff-com planner load neither mpc's casadi
    nor orca's pyrvo (about 16 MB of every agent process); asking for mpc then loads it."""
    code = (
        "import sys, agents.runtime\n"
        "from agents.planning import make_planner, planner_names\n"
        "make_planner({'name': 'vff-com'})\n"
        "print(sorted(m for m in ('casadi', 'pyrvo', 'scipy', 'agents.planning.mpc') if m in sys.modules))\n"
        "print(len(planner_names()))\n"
        "make_planner({'name': 'mpc'})\n"
        "print('casadi' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.split("\n")[:3] == ["[]", str(len(PLANNER_MODULES)), "True"]


# --- danger level ---------------------------------------------------------------------------------


@pytest.mark.parametrize("alpha", [0.0, 0.5, 1.0, 2.0])
def test_danger_boundaries_and_monotone(alpha: float) -> None:
    d_min, d_max = 0.3, 2.7
    assert danger(0.0, d_min, d_max, alpha) == 1.0
    assert danger(d_min, d_min, d_max, alpha) == 1.0
    assert danger(d_max, d_min, d_max, alpha) == 0.0
    assert danger(5.0, d_min, d_max, alpha) == 0.0
    d = np.linspace(-1.0, 4.0, 2001)
    u = danger(d, d_min, d_max, alpha)
    assert np.all(np.diff(u) <= 0)  # monotone non-increasing
    assert u == pytest.approx([danger(float(x), d_min, d_max, alpha) for x in d], rel=1e-12, abs=1e-15)


def test_danger_alpha_zero_is_constant_inside_d_max() -> None:
    d = np.linspace(0.0, 2.7, 500, endpoint=False)
    assert np.all(danger(d, 0.0, 2.7, 0.0) == 1.0)
    assert danger(2.7, 0.0, 2.7, 0.0) == 0.0


@given(st.floats(0.2, 5.0), st.floats(0.0, 1.0), st.floats(0.1, 3.0))
@settings(max_examples=200, deadline=None)
def test_danger_continuous_for_positive_alpha(alpha: float, d_min: float, span: float) -> None:
    d_max = d_min + span
    near_max = [danger(d_max - e * span, d_min, d_max, alpha) for e in (1e-3, 1e-6, 1e-12)]
    assert near_max == pytest.approx([e**alpha for e in (1e-3, 1e-6, 1e-12)], rel=1e-2)
    assert near_max[-1] < 1e-2 and near_max[0] > near_max[1] > near_max[2] > 0  # -> U(d_max) = 0
    assert danger(d_min + 1e-12 * span, d_min, d_max, alpha) == pytest.approx(1.0, abs=1e-9)


# --- the known map --------------------------------------------------------------------------------


def test_lab_components_and_centre_of_mass() -> None:
    comps = LAB.components
    assert len(comps) == 2
    wall = [c for c in comps if c.border]
    inner = [c for c in comps if not c.border]
    assert len(wall) == 1 and len(inner) == 1
    # The work cell and its protuberance, edges on the 0.1 m grid: one cell per 0.01 m².
    areas = [(b[2] - b[0]) * (b[3] - b[1]) for b in (CELL, PROT)]
    centres = [((b[0] + b[2]) / 2, (b[1] + b[3]) / 2) for b in (CELL, PROT)]
    assert inner[0].size == round(sum(areas) / 0.01)
    expected = tuple(sum(a * c[i] for a, c in zip(areas, centres, strict=True)) / sum(areas) for i in (0, 1))
    assert inner[0].center == pytest.approx(expected, abs=1e-9)
    # the gutters touch the top wall: part of the wall ring
    gutter = box_of("gutter-0")
    k = LAB.index(((gutter[0] + gutter[2]) / 2, (gutter[1] + gutter[3]) / 2))
    assert LAB.labels.flat[k] == wall[0].index + 1


def test_centres_of_mass_of_an_l_shape_unit_and_variable() -> None:
    # A: x [2.0, 2.4] x y [2.0, 2.8] (4 x 8 cells), B: x [2.4, 3.2] x y [2.0, 2.4] (8 x 4 cells).
    m = KnownMap.from_dict(
        {
            "bounds": [0, 0, 5, 5],
            "polygons": [
                [[2.0, 2.0], [2.4, 2.0], [2.4, 2.8], [2.0, 2.8]],
                [[2.4, 2.0], [3.2, 2.0], [3.2, 2.4], [2.4, 2.4]],
            ],
            "circles": [],
        }
    )
    (shape,) = [c for c in m.components if not c.border]
    assert shape.size == 64
    assert shape.center == pytest.approx((2.5, 2.3), abs=1e-9)  # equal areas, centres (2.2, 2.4), (2.8, 2.2)
    # Variable weights w = 1 + (y - 2) for the attraction line y = 2 (robot (0.5, 2), goal (5, 2)):
    # A: Σw = 4 * (1.05 + ... + 1.75) = 44.8, Σwx = 11.2 * 8.8 = 98.56, Σwy = 4 * Σ(y² - y) = 109.2
    # B: Σw = 8 * (1.05 + ... + 1.35) = 38.4, Σwx = 4.8 * 22.4 = 107.52, Σwy = 8 * 10.61 = 84.88
    expected = ((98.56 + 107.52) / (44.8 + 38.4), (109.2 + 84.88) / (44.8 + 38.4))
    assert shape.weighted_center((0.5, 2.0), (1.0, 0.0)) == pytest.approx(expected, abs=1e-9)
    planner = make_planner({"name": "vff-com", "weights": "variable"})
    assert planner.center(m, shape.index, (0.5, 2.0), (5.0, 2.0)) == pytest.approx(expected, abs=1e-9)


def test_known_map_distance_matches_the_geometry() -> None:
    rng = np.random.default_rng(3)
    worst = 0.0
    for _ in range(2000):
        p = (float(rng.uniform(XMIN - 0.5, XMAX + 0.5)), float(rng.uniform(YMIN - 0.5, YMAX + 0.5)))
        true = max(GEOM.distance(*p), 0.0)
        if not (XMIN - 0.2 <= p[0] <= XMAX + 0.2 and YMIN - 0.2 <= p[1] <= YMAX + 0.2):
            true = 0.0  # beyond the walls: outside the map counts as occupied
        d, q = LAB.nearest(p)
        worst = max(worst, abs(d - true))
        assert math.hypot(p[0] - q[0], p[1] - q[1]) == pytest.approx(d)
        assert (d == 0.0) == LAB.occupied(p)
    assert worst < LAB.cell
    pts = np.array([free_point(rng, 0.0) for _ in range(50)])
    assert LAB.distances(pts) == pytest.approx([LAB.nearest(p)[0] for p in pts])


def test_component_distances_and_escape() -> None:
    d = LAB.component_distances(BELOW_PROT)
    wall = next(c.index for c in LAB.components if c.border)
    assert d[wall] == pytest.approx(BELOW_PROT[1] - YMIN)  # the floor
    assert d[1 - wall] == pytest.approx(1.8)  # the protuberance's lower face
    just_inside = (PROT_X + 0.05, PROT[1] + 0.05)  # a cell centre in the protuberance's lowest row
    assert LAB.escape(just_inside) == pytest.approx((0.0, -1.0))  # out through the lower face
    assert LAB.escape((3.0, 3.0)) == (0.0, 0.0)


def test_thin_shapes_are_not_lost() -> None:
    # a 0.04 m diagonal wall: no cell centre need lie inside it, yet it must block
    a, b, w = np.array([1.0, 1.0]), np.array([4.0, 3.0]), 0.02
    n = np.array([-(b - a)[1], (b - a)[0]]) / np.linalg.norm(b - a) * w
    poly = [list(a - n), list(b - n), list(b + n), list(a + n)]
    m = KnownMap.from_dict({"bounds": [0, 0, 5, 5], "polygons": [poly], "circles": [[2.0, 4.0, 0.03]]})
    inner = [c for c in m.components if not c.border]
    assert len(inner) == 2  # the wall is one connected obstacle, the small circle another
    for t in np.linspace(0.0, 1.0, 50):
        assert m.nearest(tuple(a + t * (b - a)))[0] < 0.03
    assert m.occupied((2.0, 4.0))


# --- forces ---------------------------------------------------------------------------------------


def test_goal_horizon() -> None:
    # robot 1.5 m below the top wall, goal 1.0 m away: the wall is beyond the goal
    p, g = (3.0, YMAX - 1.5), (2.0, YMAX - 1.5)
    assert GEOM.distance(*p) == pytest.approx(1.5)  # nothing nearer than the wall
    for name in [n for n in planner_names() if issubclass(planner_class(n), PlannerParams)]:
        on = make_planner({"name": name, "goal_horizon": True}).plan(view(p, g))
        off = make_planner({"name": name}).plan(view(p, g))  # off by default: nothing in the sources
        assert on.components["repulsion"] == (0.0, 0.0), name
        assert off.components["repulsion"][1] < 0, name  # pushed down, away from the top wall
    vff = make_planner({"name": "vff", "goal_horizon": True})
    far = vff.plan(view((3.0, 3.0), (4.0, 3.0), points=[[1.8, 3.0]], agents=[[3.0, 1.5, 0.2]]))
    assert far.components["points"] == (0.0, 0.0) and far.components["agents"] == (0.0, 0.0)
    near = vff.plan(view((3.0, 3.0), (7.0, 3.0), points=[[1.8, 3.0]], agents=[[3.0, 1.5, 0.2]]))
    assert near.components["points"] == pytest.approx((2.0, 0.0))
    assert near.components["agents"] == pytest.approx((0.0, 2.0))


def test_classic_vff_forces() -> None:
    vff = make_planner({"name": "vff"})
    g = (17.0, BELOW_PROT[1])
    plan = vff.plan(view(BELOW_PROT, g))
    assert plan.components["attraction"] == pytest.approx((1.0, 0.0))
    assert plan.components["repulsion"] == pytest.approx((0.0, -2.0))  # protuberance 1.8 m above
    assert plan.force == pytest.approx((1.0, -2.0))
    assert plan.subgoal == g and plan.memory is None
    decayed = make_planner({"name": "vff", "alpha": 1.0}).plan(view(BELOW_PROT, g))
    assert decayed.components["repulsion"] == pytest.approx((0.0, -2.0 * (2.7 - 1.8) / 2.7))
    # two points are summed
    two = vff.plan(view((3.0, 3.0), (13.0, 3.0), points=[[4.0, 3.0], [3.0, 4.0]]))
    assert two.components["points"] == pytest.approx((-2.0, -2.0))


def test_window_sum_pushes_away_from_walls_and_is_zero_in_the_open() -> None:
    ws = make_planner({"name": "vff", "repulsion": "window-sum"})
    open_space = (10.0, (YMIN + CELL[1]) / 2)
    assert GEOM.distance(*open_space) > 1.65 * math.sqrt(2)  # the 33 x 33 window holds no cell
    assert ws.plan(view(open_space, (15.0, open_space[1]))).components["repulsion"] == (0.0, 0.0)
    fx, fy = ws.plan(view((10.0, YMIN + 0.55), (15.0, YMIN + 0.55))).components["repulsion"]
    assert fy > 0.3 and abs(fx) < 1e-9
    _, near_fy = ws.plan(view((10.0, YMIN + 0.35), (15.0, YMIN + 0.35))).components["repulsion"]
    assert near_fy > fy  # closer, harder


def test_vff_90_side_is_always_the_robots_right_by_default() -> None:
    p = BELOW_PROT  # nearest point straight up
    for g in ((p[0] + 5.0, p[1] + 6.0), (p[0] - 5.0, p[1] + 6.0)):  # goal right or left of it
        plan = make_planner({"name": "vff-90"}).plan(view(p, g))
        ux, uy = (g[0] - p[0]) / math.dist(p, g), (g[1] - p[1]) / math.dist(p, g)
        aux = plan.components["auxiliary"]
        assert aux[0] * ux + aux[1] * uy == pytest.approx(0.0, abs=1e-12)
        assert aux[0] * uy - aux[1] * ux > 0  # to the right of the attraction, whatever the goal
        assert plan.memory is None
        left = make_planner({"name": "vff-90", "side": "left"}).plan(view(p, g)).components["auxiliary"]
        assert left == pytest.approx((-aux[0], -aux[1]))


def test_vff_90_answers_a_point_or_an_agent_dead_ahead_only_with_obstacle_nearest() -> None:
    p = (6.0, 3.0)  # in the open: the lab's walls are more than d_max away
    g = (12.0, 3.0)
    assert LAB.nearest(p)[0] > 2.7
    for points, agents in (([(7.5, 3.0)], NO_AGENTS), (NO_POINTS, [(7.5, 3.0, 0.2)])):
        plain = make_planner({"name": "vff-90"}).plan(view(p, g, points, agents))
        assert plain.components["auxiliary"] == (0.0, 0.0)  # the map has nothing in range
        near = make_planner({"name": "vff-90", "obstacle": "nearest"}).plan(view(p, g, points, agents))
        assert near.components["auxiliary"] == pytest.approx((0.0, -1.0))  # ψ = 0: K_att, to the right
        far = make_planner({"name": "vff-90", "obstacle": "nearest"}).plan(view(p, g, [(9.0, 3.0)]))
        assert far.components["auxiliary"] == (0.0, 0.0)  # 3 m away: outside the danger zone


def test_vff_90_towards_goal_side_is_the_goals_side_and_is_kept() -> None:
    planner = make_planner({"name": "vff-90", "side": "towards-goal", "release": 0.3})
    # under the protuberance (nearest point straight up), goal up and to the right
    p = BELOW_PROT
    g = (p[0] + 5.0, p[1] + 6.0)
    first = planner.plan(view(p, g))
    assert first.memory == {"side": -1}  # the goal is right of the obstacle direction
    ux, uy = (g[0] - p[0]) / math.dist(p, g), (g[1] - p[1]) / math.dist(p, g)
    aux = first.components["auxiliary"]
    assert aux[0] * ux + aux[1] * uy == pytest.approx(0.0, abs=1e-12)  # perpendicular
    psi = math.acos(uy)  # angle between goal direction and obstacle direction (0, 1)
    assert math.hypot(*aux) == pytest.approx(math.exp(-(psi**2) / (2 * math.radians(30) ** 2)))
    assert aux[0] > 0  # right of the goal direction
    # the goal moves to the left side: the kept side does not change while in danger
    g_left = (p[0] - 5.0, p[1] + 6.0)
    assert planner.plan(view(p, g_left, memory=first.memory)).memory == {"side": -1}
    assert planner.plan(view(p, g_left)).memory == {"side": 1}
    # just outside d_max the force is off but the side is kept (release margin), then forgotten
    edge = (PROT_X, PROT[1] - 2.8)
    assert GEOM.distance(*edge) == pytest.approx(2.8)
    kept = planner.plan(view(edge, g, memory=first.memory))
    assert kept.components["auxiliary"] == (0.0, 0.0) and kept.memory == {"side": -1}
    literal_release = make_planner({"name": "vff-90", "side": "towards-goal"})  # release 0: at d_max
    literal = literal_release.plan(view(edge, g, memory=first.memory))
    assert literal.memory is None
    far = (PROT_X, PROT[1] - 3.2)
    assert GEOM.distance(*far) > 3.0
    assert planner.plan(view(far, g, memory=first.memory)).memory is None


def test_vff_com_force_and_border_exclusion() -> None:
    planner = make_planner({"name": "vff-com", "k_cent": 2.0})
    c = LAB.components[1].center
    p = (9.0, CELL[1] - 2.5)
    plan = planner.plan(view(p, (17.0, p[1])))
    n = math.dist(p, c)
    assert plan.components["center_of_mass"] == pytest.approx((2 * (p[0] - c[0]) / n, 2 * (p[1] - c[1]) / n))
    as_rep = make_planner({"name": "vff-com", "k_cent": None}).plan(view(p, (17.0, p[1])))
    assert as_rep.components["center_of_mass"] == plan.components["center_of_mass"]  # None: K_cent = K_rep
    # near the outer walls only: no centre-of-mass force (the wall ring's centre is the room's middle)
    corner = (XMIN + 1.0, YMIN + 1.0)
    assert planner.plan(view(corner, (corner[0], corner[1] + 2.0))).components["center_of_mass"] == (0.0, 0.0)
    half = make_planner({"name": "vff-com", "k_cent": 1.0}).plan(view(p, (17.0, p[1])))
    assert half.components["center_of_mass"] == pytest.approx(np.array(plan.components["center_of_mass"]) / 2)


def test_beta_is_the_angle_at_the_centre() -> None:
    assert abs(_beta((0.0, -1.0), (0.0, 0.0), (0.0, 1.0))) == pytest.approx(math.pi)  # aligned: 180°
    assert _beta((1.0, 0.0), (0.0, 0.0), (0.0, 1.0)) == pytest.approx(math.pi / 2)
    assert _beta((0.0, 1.0), (0.0, 0.0), (1.0, 0.0)) == pytest.approx(-math.pi / 2)


def test_vff_com_aux_inserts_holds_and_drops_the_auxiliary_point() -> None:
    spec = {"name": "vff-com-aux", "aux_mode": "replace", "placement": "clearance", "margin": 0.5}
    planner = make_planner(spec)
    c = LAB.components[1].center
    g = (XMIN + 1.5, c[1])  # start, centre and goal aligned, robot right of the cell
    far = planner.plan(view((CELL[2] + 4.5, c[1]), g))
    assert far.memory is None and far.subgoal == g  # the cell is 4.5 m away: not yet in the way
    p = (CELL[2] + 2.5, c[1])
    plan = planner.plan(view(p, g))
    q = plan.subgoal
    assert plan.memory == {"aux": q, "component": 1}
    # below the cell (the left of c -> g: the tie rule), in the middle of the corridor
    assert q[1] < CELL[1] - 0.5 and CELL[0] < q[0] < CELL[2]
    assert LAB.nearest(q)[0] >= 0.5 and not LAB.occupied(q)
    assert plan.components["attraction"] == (0.0, 0.0)
    d = math.dist(p, q)
    assert plan.components["auxiliary"] == pytest.approx(((q[0] - p[0]) / d, (q[1] - p[1]) / d))
    held = planner.plan(view((p[0] - 0.1, p[1] - 0.2), g, memory=plan.memory))
    assert held.subgoal == q and held.memory == plan.memory  # kept
    reached = planner.plan(view((q[0] + 0.2, q[1]), g, memory=plan.memory))
    assert reached.subgoal != q  # reached: dropped
    past = planner.plan(view((XMIN + 3.5, CELL[1] - 3.6), g, memory=plan.memory))
    assert past.memory is None and past.subgoal == g  # |β| < 60° and nothing in the way: the goal
    boundary = make_planner({**spec, "placement": "boundary"}).plan(view(p, g))
    qb = boundary.subgoal
    assert CELL[1] - 0.5 - 0.25 < qb[1] <= CELL[1] - 0.5 + 1e-9  # just beyond the margin


def test_the_plan_clock_times_calls_and_stands_in_for_its_planner() -> None:
    import copy
    import pickle

    from agents.receiver import PlanClock

    planner = make_planner({"name": "vff-90", "side": "left"})
    clock = PlanClock(planner)
    v = view(BELOW_PROT, (BELOW_PROT[0] + 5.0, BELOW_PROT[1] + 6.0))
    assert clock.plan(v) == planner.plan(v) and clock.plan(v) == planner.plan(v)
    assert clock.calls == 2 and 0.0 < clock.max_us <= clock.total_us
    assert clock.side == "left" and getattr(clock, "uses_scan", False) is False
    for twin in (copy.deepcopy(clock), pickle.loads(pickle.dumps(clock))):
        assert twin.calls == 2 and twin.plan(v) == planner.plan(v)
