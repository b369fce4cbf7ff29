"""Message schemas: every kind round-trips; malformed bytes raise DecodeError and nothing else."""

from __future__ import annotations

import contextlib
import dataclasses
import math

import msgpack
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from comms import messages as m
from comms.keys import Keys, check_name

DEPTH = m.pack_f32(np.linspace(0.5, 2.7, 640))

EXAMPLES: list[m.Message] = [
    m.Sense(
        tick=3,
        t=0.3,
        gyro=0.01,
        compass=-3.1,
        odo_left=0.015,
        odo_right=0.016,
        fix=(1.0, 2.0),
        depth=DEPTH,
        watermarks={"b": 2},
        ranges={"b": 3.5},
        true_pose=None,
    ),
    m.Sense(
        tick=0,
        t=0.0,
        gyro=0.0,
        compass=None,
        odo_left=0.0,
        odo_right=0.0,
        fix=None,
        depth=b"",
        watermarks={},
        ranges={},
        true_pose=(1.0, 2.0, 0.5),
    ),
    m.Command(
        tick=3,
        v=0.15,
        w=-0.2,
        seq=7,
        est=(1.0, 2.0, 0.1),
        done=False,
    ),
    m.Pose(sender="a", seq=1, t=0.1, x=1.0, y=2.0, theta=0.3, v=0.1, w=0.0, radius=0.2),
    m.Obstacle(sender="a", seq=2, t=0.1, points=m.pack_f32(np.array([[5.0, 3.0]]))),
    m.Telemetry(
        agent="a", tick=1, t=0.1, data={"est": [1.0, 2.0, 0.0], "forces": {"attraction": [1.0, 0.0]}}
    ),
    m.Truth(
        tick=1, t=0.1, poses={"a": (1.0, 2.0, 0.0)}, movers={"p1": (3.0, 3.0)}, collisions=(("a", "wall-0"),)
    ),
    m.RunState(phase="done", tick=10),
    m.Config(agent={"agent": {"id": "a"}, "dt": 0.1}, map={"bounds": [0.0, 0.0, 1.0, 1.0], "polygons": []}),
    m.Stats(tick=3, final=True, sent=8, received=5, dropped=1, links={"b/pose": (5, 4, 1, 0, 0, 0)}),
]


@pytest.mark.parametrize("msg", EXAMPLES, ids=lambda x: x.KIND)
def test_every_kind_round_trips(msg: m.Message) -> None:
    assert m.decode(m.encode(msg)) == msg
    assert m.decode(m.encode(msg), type(msg)) == msg


def test_wrong_kind_for_the_key_is_rejected() -> None:
    with pytest.raises(m.DecodeError) as e:
        m.decode(m.encode(EXAMPLES[3]), m.Command)
    assert e.value.reason == "wrong-kind"


def _body(msg: m.Message) -> dict:
    return msgpack.unpackb(m.encode(msg), raw=False)


@pytest.mark.parametrize(
    ("mutate", "reason"),
    [
        (lambda b: b.update(kind="teleport"), "unknown-kind"),
        (lambda b: b.update(version=99), "bad-version"),
        (lambda b: b.pop("x"), "missing-field"),
        (lambda b: b.update(extra=1), "extra-field"),
        (lambda b: b.update(x="1.0"), "bad-type"),
        (lambda b: b.update(seq=1.5), "bad-type"),
        (lambda b: b.update(seq=True), "bad-type"),
        (lambda b: b.update(x=math.nan), "non-finite"),
        (lambda b: b.update(y=math.inf), "non-finite"),
    ],
    ids=[
        "unknown-kind",
        "version",
        "missing",
        "extra",
        "str-for-float",
        "float-for-int",
        "bool-for-int",
        "nan",
        "inf",
    ],
)
def test_malformed_fields_are_named(mutate, reason: str) -> None:
    body = _body(EXAMPLES[3])
    mutate(body)
    with pytest.raises(m.DecodeError) as e:
        m.decode(msgpack.packb(body))
    assert e.value.reason == reason


def test_oversized_and_truncated_payloads() -> None:
    with pytest.raises(m.DecodeError) as e:
        m.decode(b"\x00" * (m.MAX_PAYLOAD + 1))
    assert e.value.reason == "oversized"
    whole = m.encode(EXAMPLES[0])
    for cut in (1, 10, len(whole) // 2, len(whole) - 1):
        with pytest.raises(m.DecodeError):
            m.decode(whole[:cut])


def test_non_finite_arrays_are_rejected() -> None:
    with pytest.raises(m.DecodeError):
        m.unpack_f32(m.pack_f32(np.array([1.0, np.nan])))
    with pytest.raises(m.DecodeError):
        m.unpack_f32(b"\x00\x00\x00", 1)


@settings(max_examples=400, deadline=None)
@given(st.binary(max_size=400))
def test_random_bytes_raise_only_decode_error(data: bytes) -> None:
    with contextlib.suppress(m.DecodeError):
        m.decode(data)


json_values = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(-(2**63), 2**63 - 1)
    | st.floats()
    | st.text(max_size=5)
    | st.binary(max_size=5),
    lambda c: st.lists(c, max_size=4) | st.dictionaries(st.text(max_size=4), c, max_size=4),
    max_leaves=20,
)


@settings(max_examples=300, deadline=None)
@given(st.sampled_from(EXAMPLES), st.text(max_size=8), json_values)
def test_random_field_values_raise_only_decode_error(msg: m.Message, field: str, value: object) -> None:
    body = _body(msg)
    key = field if field else next(iter(body))
    body[key] = value
    try:
        out = m.decode(msgpack.packb(body, use_bin_type=True))
    except m.DecodeError:
        return
    assert type(out) is type(msg)  # when accepted, it is a well-formed message of that kind


def _outcome(payload: bytes) -> object:
    """What decoding gives: the message, with every field's type, or the error's reason and text."""
    try:
        msg = m.decode(payload)
    except m.DecodeError as e:
        return (e.reason, str(e))
    return (repr(msg), [type(getattr(msg, f.name)) for f in dataclasses.fields(msg)])


def _general_outcome(payload: bytes) -> object:
    """The same through the general path only: every kind's generated fast decoder declining."""
    saved = dict(m._FAST)
    m._FAST.update(dict.fromkeys(m._SCHEMAS, lambda body: None))
    try:
        return _outcome(payload)
    finally:
        m._FAST.clear()
        m._FAST.update(saved)


EDGE_VALUES: list[object] = [
    *(0, 1, -1, 2**63 - 1, -(2**63), 2**64 - 1, True, False, None),
    *(0.0, -0.0, 1.5, 1e308, math.inf, -math.inf, math.nan),
    *("", "a", b"", b"\x00", [], [1.0, 2.0], [1, "a"], [math.nan], {}, {"b": 1}, {"b": 1.5}, {"b": math.inf}),
    {1: 2},
]


@pytest.mark.parametrize("msg", EXAMPLES, ids=lambda x: x.KIND)
def test_the_fast_decoder_accepts_refuses_and_names_like_the_general_path(msg: m.Message) -> None:
    """Every field of every example set to each edge value in turn (and left as it is)."""
    payloads = [m.encode(msg)]
    for f in dataclasses.fields(msg):
        for value in EDGE_VALUES:
            body = _body(msg)
            body[f.name] = value
            payloads.append(msgpack.packb(body, use_bin_type=True))
    outcomes = [(_outcome(p), _general_outcome(p)) for p in payloads]
    assert all(fast == general for fast, general in outcomes)
    assert any(isinstance(fast[1], list) for fast, _ in outcomes[1:])  # some changed values pass
    assert any(isinstance(fast[1], str) for fast, _ in outcomes)  # and some are refused


@pytest.mark.parametrize(
    ("field", "value", "reason", "where"),
    [
        ("ranges", {"b": 1.0, "c": math.inf}, "non-finite", "ranges.c"),
        ("ranges", {"b": math.nan}, "non-finite", "ranges.b"),
        ("ranges", {"b": "3"}, "bad-type", "ranges.b"),
        ("watermarks", {"b": 1, "c": 1.5}, "bad-type", "watermarks.c"),
        ("watermarks", {"b": True}, "bad-type", "watermarks.b"),
        ("watermarks", [1], "bad-type", "watermarks"),
    ],
)
def test_a_sense_map_entry_is_refused_by_name(field: str, value: object, reason: str, where: str) -> None:
    body = _body(EXAMPLES[0])
    body[field] = value
    with pytest.raises(m.DecodeError) as e:
        m.decode(msgpack.packb(body, use_bin_type=True))
    assert e.value.reason == reason and str(e.value).split(": ")[1].startswith(where)


def test_a_sense_map_of_ints_for_floats_decodes_to_floats() -> None:
    body = _body(EXAMPLES[0])
    body["ranges"] = {"b": 3, "c": 2.5}
    ranges = m.decode(msgpack.packb(body, use_bin_type=True), m.Sense).ranges
    assert ranges == {"b": 3.0, "c": 2.5} and [type(r) for r in ranges.values()] == [float, float]


def test_keys_are_under_the_run_prefix() -> None:
    k = Keys("r1")
    assert k.sense("a") == "rst/r1/sense/a"
    assert k.net("pose", "b") == "rst/r1/net/pose/b"
    assert Keys.net_parts(k.net("obstacle", "c")) == ("obstacle", "c")
    for bad in ("", "A", "a/b", "a*", "-x"):
        with pytest.raises(ValueError):
            check_name("agent", bad)


# --------------------------------------------------------------------------- typed contracts


def _setups() -> list[tuple[str, dict]]:
    from world.scenario import agent_config, load_scenario

    out = []
    for name in ("t3", "t8", "kidnap"):
        s = load_scenario(name)
        out += [(f"{name}/{a.id}", agent_config(s, a.id)) for a in s.agents]
    return out


@pytest.mark.parametrize(("name", "cfg"), _setups(), ids=[n for n, _ in _setups()])
def test_agent_setup_round_trips_as_it_travels(name: str, cfg: dict) -> None:
    from comms.schema import AgentSetup, Resume, Transport

    setup = AgentSetup.from_wire(cfg)
    assert setup.peers == tuple(cfg["peers"]) and setup.resume is None and not setup.realtime
    wire = m.decode(m.encode(m.Config(agent=setup.to_wire(), map={}))).agent
    assert AgentSetup.from_wire(wire) == setup
    assert msgpack.packb(setup.to_wire()) == msgpack.packb(cfg)  # the same bytes as the dict it replaces
    rejoin = AgentSetup(
        **{**vars_of(setup), "resume": Resume(7, (1.0, 2.0, 0.5), 12), "transport": Transport("realtime")}
    )
    again = AgentSetup.from_wire(m.decode(m.encode(m.Config(agent=rejoin.to_wire(), map={}))).agent)
    assert again == rejoin and again.realtime and again.resume == Resume(7, (1.0, 2.0, 0.5), 12)


def vars_of(obj: object) -> dict:
    import dataclasses

    return {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj)}  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("change", "reason", "where"),
    [
        ({"peers": 3}, "bad-type", "AgentSetup.peers"),
        ({"dt": float("nan")}, "non-finite", "dt"),
        ({"seed": "1"}, "bad-type", "AgentSetup.seed"),
        ({"rates": {"pose": "fast"}}, "bad-type", "AgentSetup.rates"),
        ({"extra": 1}, "extra-field", "AgentSetup"),
        ({"resume": {"tick": 1, "pose": [0.0, 0.0, 0.0]}}, "missing-field", "AgentSetup.resume"),
        ({"resume": {"tick": 1, "pose": [0.0], "seq": 0, "x": 1}}, "extra-field", "AgentSetup.resume"),
        ({"transport": "realtime"}, "bad-type", "AgentSetup.transport"),
    ],
)
def test_agent_setup_is_checked_strictly_and_names_the_field(change: dict, reason: str, where: str) -> None:
    from comms.schema import AgentSetup

    cfg = {**_setups()[0][1], **change}
    with pytest.raises(m.DecodeError) as e:
        AgentSetup.from_wire(cfg)
    assert e.value.reason == reason and where in str(e.value)
    with pytest.raises(m.DecodeError):
        AgentSetup.from_wire({k: v for k, v in _setups()[0][1].items() if k != "receive"})


def test_known_map_is_what_the_geometry_gives() -> None:
    from comms.schema import KnownMap
    from world import maps
    from world.scenario import load_scenario

    for name in ("t3", "t8", "s5-opposite"):
        known = maps.build(load_scenario(name)).known()
        km = KnownMap.from_wire(known)
        assert km.to_wire() == known and KnownMap.from_wire(km.to_wire()) == km
    with pytest.raises(m.DecodeError, match=r"KnownMap\.circles"):
        KnownMap.from_wire({**known, "circles": [[0.0, "x"]]})


def test_run_result_keys_are_the_local_and_the_process_ones() -> None:
    from comms.schema import RunResult
    from experiments.local import run_local
    from world.scenario import load_scenario

    local = run_local(load_scenario("t3", ["duration=1"])).result
    assert tuple(local) == RunResult.CORE
    r = RunResult(**{k: local[k] for k in RunResult.CORE}, run="r1", completed=True, events=({"tick": 1},))
    full = r.to_dict()
    assert set(full) == set(RunResult.__dataclass_fields__) and full["events"] == [{"tick": 1}]
    assert RunResult.from_dict(full) == r and RunResult.from_dict(local).to_dict() == local
    with pytest.raises(m.DecodeError, match="extra-field"):
        RunResult.from_dict({**local, "ticks_per_second": 1.0})


def test_scene_geometry_is_typed_without_changing_the_bytes() -> None:
    """The world's Scene reply goes through SceneGeometry: for every built-in scenario the same
    msgpack bytes as the map's own dict; a malformed shape is refused naming its field."""
    from comms.schema import SceneGeometry
    from world import maps
    from world.scenario import builtin_names, load_scenario

    for name in builtin_names():
        g = maps.build(load_scenario(name)).to_dict()
        typed = SceneGeometry.from_wire(g)
        assert msgpack.packb(typed.to_wire(), use_bin_type=True) == msgpack.packb(g, use_bin_type=True), name
    g = maps.build(load_scenario("t3")).to_dict()
    assert g["polygons"], "t3 has walls"
    g["polygons"][0]["mapped"] = "yes"
    with pytest.raises(m.DecodeError, match=r"polygons.*mapped"):
        SceneGeometry.from_wire(g)
