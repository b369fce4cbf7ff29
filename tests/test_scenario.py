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

BASE = """\
name = "t3"
description = "Two agents, opposite directions, slightly misaligned, sharing poses (paper T3)"
seed = 1
duration = 150.0                 # [s] simulated time limit

[world]
map = "lab"
dt = 0.1
substeps = 10

[[obstacles]]
shape = "box"
center = [6.0, 6.0]
size = [0.5, 0.5]
angle = 0.3
mapped = false

[[obstacles]]
shape = "circle"
center = [10.0, 6.0]
radius = 0.4

[[obstacles]]
shape = "polygon"
points = [[1, 1], [2, 1], [1.5, 2]]
mapped = true

[[movers]]
id = "p1"
path = [[12.0, 3.3], [3.0, 3.3]]
speed = 0.5

[comms]
pose = { loss = 0.0, rate = 10.0 }
obstacle = { loss = 0.1 }

[[comms.links]]
from = "a"
to = "b"
topic = "pose"
loss = 0.5

[agent_defaults]
radius = 0.2
planner = { name = "vff-com", k_rep = 1.5, k_att = 1.0, alpha = 0.0, d_max = 2.7, d_min = 0.0 }
controller = { gamma = 0.4, lam = 0.1, k = 0.8, h = 1.5, v_max = 0.15, w_max = 1.0, e_l = 1.0 }
sensor = { fov_deg = 57.0, columns = 640, max_range = 2.7, hold_time = 1.0 }
localization = "ekf"
communicates = true

[[agents]]
id = "a"
start = [3.3, 3.0, 0.0]
goal = [9.0, 3.0]

[[agents]]
id = "b"
start = [9.0, 2.7, 3.14159]
goal = [3.3, 2.7, 3.14]
planner = { k_rep = 2.5 }
sensor = { hold_time = 0.0 }
"""


def _write(tmp_path: Path, text: str, name: str = "t3") -> Path:
    path = tmp_path / f"{name}.toml"
    path.write_text(text, encoding="utf-8")
    return path


def _edit(old: str, new: str) -> str:
    assert BASE.count(old) == 1, old
    return BASE.replace(old, new)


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


# ---------------------------------------------------------------------------------- bad input

_AGENTS_START = BASE.index("[[agents]]")


_P1 = 'id = "p1"'
_PLANNER = 'planner = { name = "vff-com", k_rep = 1.5, k_att = 1.0, alpha = 0.0, d_max = 2.7, d_min = 0.0 }'


def _line(snippet: str) -> int:
    """1-based line number of `snippet` in BASE."""
    return BASE[: BASE.index(snippet)].count("\n") + 1


# (id, TOML text, --set overrides, substrings the one line must hold besides the file name)
BAD: list[tuple[str, str, list[str], list[str]]] = [
    # TOML syntax: the line number
    (
        "syntax-double-equals",
        _edit("seed = 1", "seed = = 1"),
        [],
        [f"line {_line('seed =')}", "invalid TOML"],
    ),
    (
        "syntax-bad-array",
        _edit("goal = [9.0, 3.0]", "goal = [9.0,, 3.0]"),
        [],
        [f"line {_line('goal = [9.0, 3.0]')}"],
    ),
    (
        "syntax-duplicate-key",
        _edit("substeps = 10", "substeps = 10\nsubsteps = 11"),
        [],
        [f"line {_line('substeps') + 1}"],
    ),
    ("syntax-bad-string", _edit(_P1, _P1[:-1]), [], [f"line {_line(_P1)}"]),
    # unknown keys at every level, with the nearest valid key
    ("unknown-top", _edit('name = "t3"', 'nmae = "t3"'), [], ["nmae: unknown key", "'name'"]),
    ("unknown-world", _edit("dt = 0.1", "dtt = 0.1"), [], ["world.dtt: unknown key", "'dt'"]),
    (
        "unknown-obstacle",
        _edit("center = [6.0, 6.0]", "centre = [6.0, 6.0]"),
        [],
        ["obstacles[0].centre", "'center'"],
    ),
    ("unknown-mover", _edit("speed = 0.5", "sped = 0.5"), [], ["movers[0].sped", "'speed'"]),
    (
        "unknown-topic-field",
        _edit("pose = { loss = 0.0", "pose = { los = 0.0"),
        [],
        ["comms.pose.los", "'loss'"],
    ),
    (
        "unknown-comms",
        _edit("obstacle = { loss = 0.1 }", "obstacles = { loss = 0.1 }"),
        [],
        ["comms.obstacles", "'obstacle'"],
    ),
    ("unknown-link-override", _edit('to = "b"', 'too = "b"'), [], ["comms.links[0].too", "'to'"]),
    ("unknown-defaults", _edit("radius = 0.2", "radious = 0.2"), [], ["agent_defaults.radious", "'radius'"]),
    (
        "unknown-defaults-sensor",
        _edit("sensor = { fov_deg", "sensor = { fov"),
        [],
        ["agent_defaults.sensor.fov", "'fov_deg'"],
    ),
    (
        "unknown-agent",
        _edit("planner = { k_rep = 2.5 }", "planer = { k_rep = 2.5 }"),
        [],
        ["agents[1].planer", "'planner'"],
    ),
    (
        "unknown-agent-sensor",
        _edit("sensor = { hold_time = 0.0 }", "sensor = { hold_tme = 0.0 }"),
        [],
        ["agents[1].sensor.hold_tme", "'hold_time'"],
    ),
    (
        "unknown-agent-noise",
        BASE + "noise = { gyro_nois = 0.1 }\n",
        [],
        ["agents[1].noise.gyro_nois", "'gyro_noise_density'"],
    ),
    (
        "unknown-far-from-all",
        _edit("seed = 1", "zzzzqqq = 1"),
        [],
        ["zzzzqqq: unknown key", "valid keys: name,"],
    ),
    (
        "unknown-link-subtable",
        _edit("pose = { loss = 0.0, rate = 10.0 }", "pose = { link = { loss = 0.0 } }"),
        [],
        ["comms.pose.link"],
    ),
    # wrong types, naming the expected type
    ("type-seed-string", _edit("seed = 1", 'seed = "1"'), [], ["seed: expected an integer, got string"]),
    (
        "type-duration-string",
        _edit("duration = 150.0", 'duration = "long"'),
        [],
        ["duration: expected a number"],
    ),
    ("type-bool-as-number", _edit("dt = 0.1", "dt = true"), [], ["world.dt: expected a number, got boolean"]),
    (
        "type-float-substeps",
        _edit("substeps = 10", "substeps = 10.5"),
        [],
        ["world.substeps: expected an integer"],
    ),
    (
        "type-start-short",
        _edit("start = [3.3, 3.0, 0.0]", "start = [3.3, 3.0]"),
        [],
        ["agents[0].start", "3 numbers"],
    ),
    (
        "type-start-element",
        _edit("start = [3.3, 3.0, 0.0]", 'start = [3.3, "x", 0.0]'),
        [],
        ["agents[0].start[1]"],
    ),
    (
        "type-communicates",
        _edit("communicates = true", 'communicates = "yes"'),
        [],
        ["agent_defaults.communicates", "true or false"],
    ),
    (
        "type-planner-string",
        _edit(_PLANNER, 'planner = "vff-com"'),
        [],
        ["agent_defaults.planner: expected a table"],
    ),
    ("type-movers-table", _edit("[[movers]]", "[movers]"), [], ["movers: expected an array of tables"]),
    (
        "type-planner-nested",
        _edit("planner = { k_rep = 2.5 }", "planner = { k_rep = { x = 1 } }"),
        [],
        ["agents[1].planner.k_rep"],
    ),
    (
        "type-planner-nan",
        _edit("planner = { k_rep = 2.5 }", "planner = { k_rep = nan }"),
        [],
        ["agents[1].planner.k_rep", "not finite"],
    ),
    ("nan-duration", _edit("duration = 150.0", "duration = nan"), [], ["duration", "not finite"]),
    ("inf-dt", _edit("dt = 0.1", "dt = inf"), [], ["world.dt", "not finite"]),
    # values out of range
    ("negative-agent-radius", BASE + "radius = -0.2\n", [], ["agents[1].radius", "not positive"]),
    ("negative-default-radius", _edit("radius = 0.2", "radius = -0.2"), [], ["agent_defaults.radius"]),
    (
        "zero-wheel-base",
        _edit("radius = 0.2", "radius = 0.2\nwheel_base = 0.0"),
        [],
        ["agent_defaults.wheel_base"],
    ),
    ("dt-zero", _edit("dt = 0.1", "dt = 0.0"), [], ["world.dt", "not positive"]),
    ("dt-negative", _edit("dt = 0.1", "dt = -0.1"), [], ["world.dt"]),
    ("substeps-zero", _edit("substeps = 10", "substeps = 0"), [], ["world.substeps"]),
    ("duration-zero", _edit("duration = 150.0", "duration = 0.0"), [], ["duration", "not positive"]),
    ("seed-negative", _edit("seed = 1", "seed = -1"), [], ["seed"]),
    ("zero-agents", BASE[:_AGENTS_START], [], ["agents: no agents"]),
    ("duplicate-ids", _edit('id = "b"', 'id = "a"'), [], ["agents[1].id", "already agents[0]"]),
    ("bad-agent-id", _edit('id = "a"', 'id = "A B"'), [], ["agents[0].id", "simple name"]),
    ("unknown-map", _edit('map = "lab"', 'map = "lab2"'), [], ["world.map", "did you mean 'lab'"]),
    ("empty-map-no-size", _edit('map = "lab"', 'map = "empty"'), [], ["world.size", "required"]),
    ("size-with-lab", _edit('map = "lab"', 'map = "lab"\nsize = [3, 3]'), [], ["world.size", "only used"]),
    (
        "localization",
        _edit('localization = "ekf"', 'localization = "gps"'),
        [],
        ["agent_defaults.localization"],
    ),
    ("fov-too-wide", _edit("fov_deg = 57.0", "fov_deg = 400.0"), [], ["agent_defaults.sensor.fov_deg"]),
    ("columns-zero", _edit("columns = 640", "columns = 0"), [], ["agent_defaults.sensor.columns"]),
    (
        "min-over-max-range",
        _edit("sensor = { hold_time = 0.0 }", "sensor = { min_range = 3.0 }"),
        [],
        ["agents[1].sensor.max_range"],
    ),
    ("hold-negative", _edit("hold_time = 1.0", "hold_time = -1.0"), [], ["agent_defaults.sensor.hold_time"]),
    (
        "noise-negative",
        BASE + "noise = { fix_sigma = -0.1 }\n",
        [],
        ["agents[1].noise.fix_sigma", "negative"],
    ),
    # missing fields
    ("missing-goal", _edit("goal = [3.3, 2.7, 3.14]", ""), [], ["agents[1].goal: missing required key"]),
    ("missing-id", _edit('id = "a"\n', ""), [], ["agents[0].id: missing required key"]),
    ("missing-name", _edit('name = "t3"\n', ""), [], ["name: missing required key"]),
    ("missing-link-to", _edit('to = "b"\n', ""), [], ["comms.links[0].to: missing required key"]),
    (
        "goal-four-values",
        _edit("goal = [9.0, 3.0]", "goal = [9.0, 3.0, 0.0, 1.0]"),
        [],
        ["agents[0].goal", "2 or 3"],
    ),
    ("goal-heading-twice", BASE + "goal_heading = 1.0\n", [], ["agents[1].goal_heading", "twice"]),
    (
        "goal-inside-obstacle",
        _edit("goal = [9.0, 3.0]", "goal = [6.0, 6.0]"),
        [],
        ["agents[0].goal", "obstacles[0]"],
    ),
    (
        "starts-overlap",
        _edit("start = [9.0, 2.7, 3.14159]", "start = [3.4, 3.0, 0.0]"),
        [],
        ["agents[1].start", "overlaps"],
    ),
    # obstacles and movers
    ("box-without-size", _edit("size = [0.5, 0.5]", ""), [], ["obstacles[0].size", "required"]),
    (
        "circle-with-size",
        _edit("radius = 0.4", "radius = 0.4\nsize = [1, 1]"),
        [],
        ["obstacles[1].size", "not used"],
    ),
    (
        "polygon-two-points",
        _edit("points = [[1, 1], [2, 1], [1.5, 2]]", "points = [[1, 1], [2, 1]]"),
        [],
        ["obstacles[2].points"],
    ),
    ("unknown-shape", _edit('shape = "box"', 'shape = "sphere"'), [], ["obstacles[0].shape", "valid values"]),
    (
        "mover-one-point",
        _edit("path = [[12.0, 3.3], [3.0, 3.3]]", "path = [[12.0, 3.3]]"),
        [],
        ["movers[0].path"],
    ),
    ("mover-speed-zero", _edit("speed = 0.5", "speed = 0.0"), [], ["movers[0].speed"]),
    ("mover-agent-id", _edit('id = "p1"', 'id = "a"'), [], ["movers[0].id", "agent id"]),
    # link values
    ("link-loss-above-one", _edit("pose = { loss = 0.0", "pose = { loss = 1.5"), [], ["comms.pose.loss"]),
    (
        "link-model-typo",
        _edit("obstacle = { loss = 0.1 }", 'obstacle = { model = "bernouli" }'),
        [],
        ["comms.obstacle.model", "'bernoulli'"],
    ),
    (
        "link-delay-negative",
        _edit("obstacle = { loss = 0.1 }", "obstacle = { delay = -1.0 }"),
        [],
        ["comms.obstacle.delay"],
    ),
    (
        "link-rate-zero",
        _edit("pose = { loss = 0.0, rate = 10.0 }", "pose = { rate = 0.0 }"),
        [],
        ["comms.pose.rate"],
    ),
    ("override-loss", _edit("loss = 0.5", "loss = 2.0"), [], ["comms.links[0].loss"]),
    (
        "override-from-unknown",
        _edit('from = "a"', 'from = "aa"'),
        [],
        ["comms.links[0].from", "did you mean 'a'"],
    ),
    ("override-topic", _edit('topic = "pose"', 'topic = "poses"'), [], ["comms.links[0].topic", "'pose'"]),
    # --set
    ("set-unknown-key", BASE, ["world.dtt=0.05"], ["--set world.dtt: unknown key", "'dt'"]),
    ("set-unknown-top", BASE, ["sed=3"], ["--set sed", "'seed'"]),
    ("set-bad-value", BASE, ["world.dt=abc"], ["world.dt (from --set world.dt=abc)", "expected a number"]),
    ("set-bad-loss", BASE, ["comms.pose.loss=2"], ["comms.pose.loss (from --set comms.pose.loss=2)"]),
    ("set-no-equals", BASE, ["world.dt"], ["--set world.dt", "KEY=VALUE"]),
    ("set-index-range", BASE, ["agents.9.goal=[1, 2]"], ["--set agents[9]", "out of range"]),
    ("set-inside-scalar", BASE, ["world.dt.x=1"], ["--set world.dt.x", "single value"]),
    ("set-malformed-path", BASE, ["world..dt=1"], ["--set world..dt", "malformed"]),
    ("set-goal-short", BASE, ["agents[0].goal=[1]"], ["agents[0].goal (from --set", "2 or 3"]),
    ("set-agent-unknown", BASE, ["agents.0.planer.k_rep=1"], ["--set agents[0].planer", "'planner'"]),
]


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
