"""People walking at the robot (people-headon) and generated local minima (world/generate.py)."""

from __future__ import annotations

import math
from pathlib import Path

from support import rasteirinho

from experiments.local import run_local
from experiments.stats import fisher
from world.generate import D_MAX, KINDS, ROOM, draw, scenario_dict, to_toml
from world.scenario import load_scenario, parse_toml, scenario_from_dict

MEMBERS = range(1, 11)


def test_people_family_varies_the_people_and_counts_a_collision_per_person() -> None:
    speeds, avoided = [], 0
    for seed in MEMBERS:
        s = load_scenario("people-headon", [f"seed={seed}"])
        speeds += [m.speed for m in s.movers]
        a = run_local(s).result["agents"]["a"]
        people = {k: n for k, n in a["collided_with"].items() if k in {m.id for m in s.movers}}
        assert sum(a["collided_with"].values()) == a["collisions"]  # every contact is someone's
        assert a["arrived"]
        avoided += not people
    p1 = speeds[0::2]
    assert min(p1) >= 0.2 and max(p1) <= 0.4 and len({round(v, 3) for v in p1}) == len(p1)
    assert sum(v > 0.15 for v in speeds) >= len(speeds) // 2  # most people are faster than the robot
    assert avoided >= len(MEMBERS) // 2  # the measured rate is in docs/fidelity/people (below 90 %)


def _members(overrides: list[str], seeds: range) -> list[tuple[bool, str]]:
    """Per member (people-headon, in process): did the robot touch a person, and the hash."""
    out = []
    for seed in seeds:
        s = load_scenario("people-headon", [*overrides, f"seed={seed}"])
        result = run_local(s).result
        touched = any(k in {m.id for m in s.movers} for k in result["agents"]["a"]["collided_with"])
        out.append((touched, result["trajectory_sha256"]))
    return out


def test_a_view_all_round_is_what_lets_the_robot_keep_clear_of_people(tmp_path: Path) -> None:
    # The claim (docs/fidelity.md, 100 members each, Fisher p = 0.001): with the Kinect's 57° the
    # robot turns away, loses the person from view and turns back into them; seeing all round
    # (the dissertation's simulations' assumption) it keeps clear in >= 90 %. Here its first 30.
    wide_view = "agent_defaults.sensor.fov_deg=360"
    narrow = [t for t, _ in _members([], range(1, 31))]
    wide_members = _members([wide_view], range(1, 31))
    wide = [t for t, _ in wide_members]
    assert len(wide) - sum(wide) >= 0.9 * len(wide)  # >= 90 % kept clear of every person
    assert sum(narrow) > sum(wide)  # the control touches more (significant at 100 members)
    # member 1 over real processes: the same trajectory as in process
    r = rasteirinho("run", "people-headon", "--quiet", "--seed", "1", "--set", wide_view, out=tmp_path / "p")
    assert r.status == 0, r.stderr
    assert r.result is not None
    assert r.result["trajectory_sha256"] == wide_members[0][1]


def test_generated_minima_are_seeded_valid_and_put_the_goal_behind() -> None:
    for kind in KINDS:
        a, b, c = draw(kind, 3), draw(kind, 3), draw(kind, 4)
        assert a == b and a.drawn != c.drawn
        s = scenario_from_dict(parse_toml(to_toml(scenario_dict(kind, 3)), f"{kind}.toml"))
        (agent,) = s.agents
        assert agent.start[0] < min(x for w in a.walls for x, _ in w) < agent.goal[0]
    gaps = [draw("gap-wall", seed).drawn["gap"] for seed in range(1, 40)]
    assert min(gaps) < 0.4 < max(gaps)  # narrower and wider than the robot


def _distance(p: tuple[float, float], polygon: tuple[tuple[float, float], ...]) -> float:
    """From p to the polygon's edges [m] (p is outside every wall here)."""
    best = math.inf
    for a, b in zip(polygon, polygon[1:] + polygon[:1], strict=True):
        ab, ap = (b[0] - a[0], b[1] - a[1]), (p[0] - a[0], p[1] - a[1])
        t = max(0.0, min(1.0, (ap[0] * ab[0] + ap[1] * ab[1]) / (ab[0] ** 2 + ab[1] ** 2)))
        best = min(best, math.dist(p, (a[0] + t * ab[0], a[1] + t * ab[1])))
    return best


def test_generated_goals_lie_outside_every_danger_zone_and_the_room_leaves_a_way_round() -> None:
    """With α = 0 and K_rep > K_att no planner reaches a goal inside d_max of an obstacle, and a
    room wall within 2 d_max of a U or a corner is a second trap on the way round it."""
    for kind in KINDS:
        for seed in range(1, 51):
            g = draw(kind, seed)
            assert min(_distance(g.goal, w) for w in g.walls) > D_MAX
            assert min(g.goal[0], ROOM[0] - g.goal[0], g.goal[1], ROOM[1] - g.goal[1]) > D_MAX
            if kind != "gap-wall":  # that wall spans the room: its gap is the only way
                xs = [x for w in g.walls for x, _ in w]
                ys = [y for w in g.walls for _, y in w]
                room_gap = min(min(xs), ROOM[0] - max(xs), min(ys), ROOM[1] - max(ys))
                assert room_gap >= 2 * D_MAX + 1.0, (kind, seed, room_gap)


def test_the_auxiliary_point_gets_out_of_u_traps_where_classic_and_centre_of_mass_vff_stay() -> None:
    """The dissertation: classic VFF is trapped; centre of mass + auxiliary point "should make the
    robot be able to exit most of the local minima". Reduced family (20 U-traps, 300 s); the
    full 50 are in docs/fidelity/minima."""
    arrived: dict[str, list[bool]] = {}
    for planner in ("vff", "vff-com", "vff-com-aux"):
        outcomes = []
        for seed in range(1, 21):
            a = run_local(scenario_from_dict(scenario_dict("u-trap", seed, planner, 300.0))).result["agents"][
                "a"
            ]
            assert a["collisions"] == 0
            outcomes.append(bool(a["arrived"]))
        arrived[planner] = outcomes
    rate = {k: sum(v) / len(v) for k, v in arrived.items()}
    print(f"\nU-traps arrived: {rate}")
    assert rate["vff-com-aux"] > 0.5 > rate["vff"] and rate["vff-com"] < 0.5  # most escape / most stay
    aux = arrived["vff-com-aux"]
    for control in ("vff", "vff-com"):
        c = arrived[control]
        assert fisher(sum(aux), len(aux), sum(c), len(c)).p < 0.01


def test_variable_weights_get_the_auxiliary_point_out_of_concave_corners() -> None:
    """The dissertation: "by using variable weight there is less likelihood that the agent will
    find a local minimum". Reduced family (10 corners, 300 s); the full 50 in docs/fidelity/minima."""
    arrived: dict[str, list[bool]] = {}
    for weights in ("unit", "variable"):
        outcomes = []
        for seed in range(1, 11):
            tree = scenario_dict("corner", seed, "vff-com-aux", 300.0)
            tree["agent_defaults"]["planner"]["weights"] = weights
            a = run_local(scenario_from_dict(tree)).result["agents"]["a"]
            assert a["collisions"] == 0
            outcomes.append(bool(a["arrived"]))
        arrived[weights] = outcomes
    unit, variable = sum(arrived["unit"]), sum(arrived["variable"])
    print(f"\ncorners arrived: unit weights {unit}/10, variable {variable}/10")
    assert variable >= 8 and unit <= 2
    assert fisher(variable, 10, unit, 10).p < 0.01
