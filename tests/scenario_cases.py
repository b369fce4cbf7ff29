"""The scenario text the loader's tests start from, and its malformed variants (each with the
substrings its one-line error must hold). Shared by tests/test_scenario.py (through the loader)
and tests/test_bad_input.py (through the command)."""

from __future__ import annotations

from pathlib import Path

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
