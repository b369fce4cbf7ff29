"""Strict scenario loading (world/scenario.py): the full example, merging, round trips, and one
clear line for every malformed variant."""

from __future__ import annotations

import dataclasses
import json
import math
import pickle
from pathlib import Path

import msgpack
import pytest
from scenario_cases import BAD, BASE, _edit, _write

from comms.errors import FieldError
from comms.loss import LinkSpec
from world.scenario import (
    AgentDefaults,
    FrozenMap,
    ScenarioError,
    SensorSpec,
    agent_config,
    apply_overrides,
    build,
    builtin_names,
    builtin_text,
    load_scenario,
    parse_toml,
    scenario_from_dict,
    scenario_to_dict,
)
from world.sensors import SensorNoise

# ------------------------------------------------------------------------------------ valid input


def test_full_example_loads_with_defaults_merged(tmp_path: Path) -> None:
    s = load_scenario(_write(tmp_path, BASE))
    assert (s.name, s.seed, s.duration) == ("t3", 1, 150.0)
    assert s.description.startswith("Two agents")
    assert (s.world.map, s.world.size, s.world.dt, s.world.substeps) == ("lab", None, 0.1, 10)

    box, circle, polygon = s.obstacles
    assert (box.shape, box.center, box.size, box.angle, box.mapped) == (
        "box",
        (6.0, 6.0),
        (0.5, 0.5),
        0.3,
        False,
    )
    assert (circle.radius, circle.size, circle.angle) == (0.4, None, 0.0)
    assert polygon.points == ((1.0, 1.0), (2.0, 1.0), (1.5, 2.0)) and polygon.mapped
    assert all(isinstance(v, float) for pt in polygon.points for v in pt)  # TOML ints become floats

    (mover,) = s.movers
    assert (mover.id, mover.speed, mover.radius, mover.start_time, mover.loop) == (
        "p1",
        0.5,
        0.25,
        0.0,
        False,
    )

    assert s.comms.pose.rate == 10.0 and s.comms.pose.link == LinkSpec(loss=0.0)
    assert s.comms.obstacle.rate == 10.0 and s.comms.obstacle.link.loss == 0.1
    assert s.comms.link_for("a", "b", "pose").loss == 0.5
    assert s.comms.link_for("b", "a", "pose").loss == 0.0
    assert s.comms.link_for("a", "b", "obstacle").loss == 0.1
    assert dict(s.comms.links[0].link) == {"loss": 0.5}

    a, b = s.agents
    defaults = s.agent_defaults
    assert (
        a.planner
        == defaults.planner
        == {
            "name": "vff-com",
            "k_rep": 1.5,
            "k_att": 1.0,
            "alpha": 0.0,
            "d_max": 2.7,
            "d_min": 0.0,
        }
    )
    assert b.planner == {**defaults.planner, "k_rep": 2.5}  # merged: keeps the default name
    assert a.controller == b.controller == defaults.controller and a.controller["e_l"] == 1.0
    assert a.sensor == SensorSpec()
    assert b.sensor == dataclasses.replace(SensorSpec(), hold_time=0.0)  # min_range default kept
    assert a.noise == b.noise == SensorNoise()
    assert (a.start, a.goal, a.goal_heading) == ((3.3, 3.0, 0.0), (9.0, 3.0), None)
    assert (b.goal, b.goal_heading) == ((3.3, 2.7), 3.14)
    assert (a.radius, a.wheel_base, a.localization, a.communicates) == (0.2, 0.3, "ekf", True)


def test_specs_are_frozen_and_hashable(tmp_path: Path) -> None:
    s = load_scenario(_write(tmp_path, BASE))
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.agents[0].radius = 1.0  # type: ignore[misc]
    with pytest.raises(TypeError):
        s.agents[0].planner["k_rep"] = 9.0  # type: ignore[index]
    assert hash(s) == hash(load_scenario(_write(tmp_path, BASE)))


def test_minimal_scenario_takes_every_default(tmp_path: Path) -> None:
    text = 'name = "m"\nduration = 10.0\n[[agents]]\nid = "solo"\nstart = [1, 1, 0]\ngoal = [2, 2]\n'
    s = load_scenario(_write(tmp_path, text, "m"))
    assert s.seed == 0 and s.obstacles == () and s.movers == () and s.comms.links == ()
    assert s.agent_defaults == AgentDefaults()
    assert s.agents[0].planner == {"name": "vff-com"} and s.agents[0].controller == {}
    assert s.comms.pose.link.range == math.inf


def test_empty_map_and_another_planner(tmp_path: Path) -> None:
    text = _edit('map = "lab"', 'map = "empty"\nsize = [12, 8]').replace(
        "planner = { k_rep = 2.5 }", 'planner = { name = "vff", k_att = 2.0 }'
    )
    s = load_scenario(_write(tmp_path, text))
    assert s.world.size == (12.0, 8.0)
    # naming another planner does not inherit vff-com's parameters
    assert s.agents[1].planner == {"name": "vff", "k_att": 2.0}


def test_round_trip_through_plain_dict(tmp_path: Path) -> None:
    s = load_scenario(_write(tmp_path, BASE))
    d = scenario_to_dict(s)
    text = json.dumps(d, allow_nan=False)  # inf is written as null
    assert scenario_from_dict(json.loads(text)) == s
    assert scenario_from_dict(msgpack.unpackb(msgpack.packb(d))) == s
    assert pickle.loads(pickle.dumps(s)) == s  # specs cross process boundaries
    assert d["comms"]["pose"]["range"] is None and d["comms"]["links"][0] == {
        "from": "a",
        "to": "b",
        "topic": "pose",
        "loss": 0.5,
    }


def test_agent_config_resolves_links(tmp_path: Path) -> None:
    s = load_scenario(_write(tmp_path, BASE))
    cfg = agent_config(s, "b")
    json.dumps(cfg, allow_nan=False)
    assert cfg["agent"]["id"] == "b" and cfg["peers"] == ["a"] and cfg["dt"] == 0.1
    assert cfg["receive"]["a"]["pose"]["loss"] == 0.5 and cfg["receive"]["a"]["obstacle"]["loss"] == 0.1
    assert cfg["agent"]["planner"]["k_rep"] == 2.5
    with pytest.raises(ScenarioError, match="did you mean 'a'"):
        agent_config(s, "aa")


def test_overrides_apply_before_building(tmp_path: Path) -> None:
    path = _write(tmp_path, BASE)
    s = load_scenario(
        path,
        [
            "comms.pose.loss=0.3",
            "agent_defaults.planner.name=vff",
            "agents.0.goal=[5,3]",
            "agents[1].start=[9, 2.5, 3.0]",
            "world.dt=0.05",
            "agents.0.planner.new_param=7",  # new keys are fine inside planner tables
            "name=renamed",  # not TOML: taken as a string
            "agent_defaults.sensor.columns=57",
            "comms.links[0].topic=all",
        ],
    )
    assert s.comms.pose.link.loss == 0.3 and s.world.dt == 0.05 and s.name == "renamed"
    assert s.agent_defaults.planner["name"] == "vff"
    assert s.agents[0].goal == (5.0, 3.0) and s.agents[1].start == (9.0, 2.5, 3.0)
    assert s.agents[0].planner["new_param"] == 7 and s.agents[0].planner["name"] == "vff"
    assert s.agents[0].sensor.columns == 57
    assert s.comms.link_for("a", "b", "obstacle").loss == 0.5

    raw = parse_toml(BASE, "t3.toml")
    changed = apply_overrides(raw, ["world.substeps=4", "movers.0.loop=true"], "t3.toml")
    assert raw["world"]["substeps"] == 10 and changed["world"]["substeps"] == 4  # input untouched
    assert changed["movers"][0]["loop"] is True


def test_build_is_generic() -> None:
    spec = build(SensorSpec, {"columns": 57, "max_range": 4}, "agent_defaults.sensor", "x.toml")
    assert spec == SensorSpec(columns=57, max_range=4.0) and isinstance(spec.max_range, float)
    with pytest.raises(ScenarioError, match=r"^x\.toml: s\.columns: expected an integer, got float 1\.5"):
        build(SensorSpec, {"columns": 1.5}, "s", "x.toml")
    assert isinstance(FrozenMap({"a": 1}), FrozenMap)


def test_error_line_matches_the_documented_shape(tmp_path: Path) -> None:
    path = _write(tmp_path, _edit("planner = { k_rep = 2.5 }", "planer = { k_rep = 2.5 }"))
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert str(info.value) == f"{path}: agents[1].planer: unknown key; did you mean 'planner'?"
    assert isinstance(info.value, ValueError)
    assert (info.value.path, info.value.file) == ("agents[1].planer", str(path))


def test_unknown_builtin_and_builtins() -> None:
    names = builtin_names()
    assert names == sorted(names) and all(isinstance(n, str) for n in names)
    with pytest.raises(ScenarioError) as info:
        load_scenario("no-such-scenario")
    assert "\n" not in str(info.value) and "no-such-scenario" in str(info.value)
    with pytest.raises(ScenarioError):
        builtin_text("no-such-scenario")
    with pytest.raises(ScenarioError, match=r"missing\.toml: cannot read"):
        load_scenario("/nonexistent/missing.toml")
    err = pickle.loads(pickle.dumps(ScenarioError("f.toml", "world.dt", "bad", "fix")))
    assert (str(err), err.path) == ("f.toml: world.dt: bad; fix", "world.dt")


@pytest.mark.parametrize("name", builtin_names())
def test_every_builtin_loads(name: str) -> None:
    assert load_scenario(name).agents




@pytest.mark.parametrize(("case", "text", "overrides", "expected"), BAD, ids=[b[0] for b in BAD])
def test_malformed_scenario_gives_one_clear_line(
    tmp_path: Path, case: str, text: str, overrides: list[str], expected: list[str]
) -> None:
    path = _write(tmp_path, text, case)
    with pytest.raises(ScenarioError) as info:
        load_scenario(path, overrides)
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(f"{path}: ")
    assert f"{case}.toml" in message
    for part in expected:
        assert part in message, message
    assert "; " in message  # every error says what to do


def test_there_are_at_least_thirty_variants() -> None:
    assert len(BAD) >= 30
    assert len({b[0] for b in BAD}) == len(BAD)


def test_a_failed_check_is_placed_by_its_field_not_by_its_text() -> None:
    """LinkSpec's checks raise a FieldError that carries the field (and pickles, to cross a process
    pool); the builder joins the field to the key path."""
    with pytest.raises(FieldError) as info:
        LinkSpec(loss=2.0)
    assert (info.value.key, info.value.owner) == ("loss", LinkSpec)
    assert pickle.loads(pickle.dumps(info.value)).key == "loss"
    raw = parse_toml(builtin_text("t3"), "t3.toml")
    raw.setdefault("comms", {})["obstacle"] = {"delay": -1.0}
    with pytest.raises(ScenarioError) as err:
        scenario_from_dict(raw, "t3.toml")
    assert err.value.path == "comms.obstacle.delay", err.value


def test_a_check_that_names_no_field_still_gives_one_line_naming_it() -> None:
    raw = parse_toml(builtin_text("kidnap"), "kidnap.toml")
    raw["events"][0]["time"] = -1.0
    with pytest.raises(ScenarioError) as err:
        scenario_from_dict(raw, "kidnap.toml")
    message = str(err.value)
    assert err.value.path.startswith("events[0]") and "time" in message and "negative" in message, message
    assert "\n" not in message
