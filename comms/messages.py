"""Message schemas: one frozen, versioned dataclass per topic, strict msgpack codec.

Every message travels as a msgpack map ``{"kind": ..., "version": ..., <field>: <value>, ...}``. Decoding
is strict (docs/design.md, "Messages and keys"): unknown kind or version, a missing or extra field, a
wrong type, a non-finite number or an oversized payload raises :class:`DecodeError`, which callers
count and drop. Arrays travel as raw little-endian float32 bytes (``depth``, ``points``), never as
lists.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import sys
import types
import typing
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar, TypeVar, Union

import msgpack
import numpy as np

from comms import codegen

MAX_PAYLOAD = 1 << 20  # [bytes] anything larger is rejected before unpacking
Carried = dict[str, Any] | bytes  # a relayed message: its unpacked map, or the payload as published
MAX_DEPTH = 8  # nesting limit for free-form (``Json``) fields

Json = Any  # a free-form msgpack value: None, bool, int, finite float, str, bytes, list, dict[str, ...]


class DecodeError(ValueError):
    """A payload that is not a well-formed message of a known kind and version."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason  # a short tag to count rejections by


# --------------------------------------------------------------------------- messages


@dataclass(frozen=True, slots=True)
class Sense:
    """World -> agent, once per tick: on-board sensor readings and peer watermarks."""

    KIND: ClassVar[str] = "sense"
    VERSION: ClassVar[int] = 1
    tick: int
    t: float  # sim time at the start of the tick [s]
    gyro: float  # mean yaw rate over the last tick [rad/s]
    compass: float | None  # heading [rad]
    odo_left: float  # left wheel distance over the last tick [m]
    odo_right: float  # right wheel distance over the last tick [m]
    fix: tuple[float, ...] | None  # absolute position fix (x, y) [m], when one is due
    depth: bytes  # float32 LE, one value per column [m]; 0 = no reading
    watermarks: dict[str, int]  # peer id -> highest net seq published by the end of tick k-1
    ranges: dict[str, float]  # peer id -> true distance [m], for range limits; {} with none (Sim.ranged)
    true_pose: tuple[float, ...] | None = None  # (x, y, heading) [m, m, rad], localization = "truth"


@dataclass(frozen=True, slots=True)
class Command:
    """Agent -> world, once per tick: the wheel command and the agent's own net sequence. Its
    statistics travel apart, at a low rate, in :class:`Stats`."""

    KIND: ClassVar[str] = "cmd"
    VERSION: ClassVar[int] = 2
    tick: int
    v: float  # linear velocity [m/s]
    w: float  # angular velocity [rad/s]
    seq: int  # highest net sequence number this agent has published
    est: tuple[float, ...]  # estimated pose (x, y, heading) [m, m, rad]
    done: bool  # the controller has converged on the final goal


@dataclass(frozen=True, slots=True)
class Stats:
    """Agent -> world, about once per simulated second, at the tick the agent first reports done,
    and once more just before it exits (``final``): its counters so far, which the world keeps
    the newest of per agent for ``result.json``. A crashed agent's numbers are therefore those of
    its newest Stats, at most a second of simulated time old."""

    KIND: ClassVar[str] = "stats"
    VERSION: ClassVar[int] = 1
    tick: int  # the tick of the agent's newest Sense when these were counted
    final: bool  # the agent's last word: it is leaving
    sent: int  # net messages published so far
    received: int  # peer net messages heard so far (before the loss model)
    dropped: int  # of those, dropped by the loss model
    links: dict[str, tuple[int, ...]]  # "<sender>/<topic>" -> ledger counts (comms.loss.compact)
    rejected: dict[str, int] = dataclasses.field(default_factory=dict)  # refusals by reason (agents.guard)
    # absolute position fixes so far: "accepted" and "rejected" by the gate, "recovered" (times the
    # filter re-initialised on the fix after a run of rejections, agents.localization)
    fixes: dict[str, int] = dataclasses.field(default_factory=dict)
    # realtime mode: the peer links as Zenoh reports them and the messages lost on the way
    # (``{"links": [{"dst", "reliability"}], "lost": {sender: n}}``); None in lockstep
    transport: Json = None
    # the planner's wall time so far (agents.receiver.PlanClock): calls, their sum and the longest
    # one [µs]; measured, so these differ between identical runs (the trajectory does not)
    plan_calls: int = 0
    plan_us_total: float = 0.0
    plan_us_max: float = 0.0
    # the CPU the agent's main thread has spent so far per phase of its ticks [µs] ("intake":
    # hearing its peers, "pipeline": the tick itself, "publish": encoding and putting what it
    # sends, "other": its Stats, telemetry, and taking the next Sense), and "ticks", the Senses
    # it acted on; measured, so not reproducible either
    cpu_us: dict[str, float] = dataclasses.field(default_factory=dict)


@dataclass(frozen=True, slots=True)
class Pose:
    """Agent -> peers (lossy): where the sender believes it is."""

    KIND: ClassVar[str] = "pose"
    VERSION: ClassVar[int] = 1
    sender: str
    seq: int
    t: float  # sim time [s]
    x: float  # [m]
    y: float  # [m]
    theta: float  # [rad]
    v: float  # [m/s]
    w: float  # [rad/s]
    radius: float  # [m]


@dataclass(frozen=True, slots=True)
class Obstacle:
    """Agent -> peers (lossy): obstacle points the sender saw, world frame."""

    KIND: ClassVar[str] = "obstacle"
    VERSION: ClassVar[int] = 1
    sender: str
    seq: int
    t: float  # sim time the points were seen [s]
    points: bytes  # float32 LE, shape (N, 2), world frame [m]


@dataclass(frozen=True, slots=True)
class Relay:
    """World -> agents, lockstep: the peer messages (``net/<topic>/<sender>`` samples) the world
    heard since its last relay, as they came, one sample for all of them. Each receiver takes
    them one by one as if it had heard them itself (``agents.inbox``).

    A message that is one msgpack map within ``MAX_PAYLOAD`` travels as that map: the world
    embeds its sender's bytes untouched (``world.relay.pack``), so the receiver unpacks the whole
    relay at once and then decodes each map (``decode_map``) exactly as it would have decoded
    the sample. Any other payload travels as the bytes it was, and is decoded, or refused, as
    the sample would have been."""

    KIND: ClassVar[str] = "relay"
    VERSION: ClassVar[int] = 2
    tick: int  # the tick whose Senses follow
    keys: tuple[str, ...]  # each message's Zenoh key
    messages: tuple[Carried, ...]  # each message (as above), in the same order


@dataclass(frozen=True, slots=True)
class Telemetry:
    """Agent -> viewer and recorder: what the agent thinks and plans this tick."""

    KIND: ClassVar[str] = "telemetry"
    VERSION: ClassVar[int] = 1
    agent: str
    tick: int
    t: float  # [s]
    data: Json  # a comms.schema.TelemetryData as a map (to_wire; the viewer checks it with from_wire)


@dataclass(frozen=True, slots=True)
class Truth:
    """World -> viewer and recorder, once per tick: ground truth."""

    KIND: ClassVar[str] = "truth"
    VERSION: ClassVar[int] = 1
    tick: int
    t: float  # [s]
    poses: dict[str, tuple[float, ...]]  # agent id -> (x, y, heading) [m, m, rad]
    movers: dict[str, tuple[float, ...]]  # mover id -> (x, y) [m]
    collisions: tuple[tuple[str, ...], ...]  # contact pairs that began this tick


@dataclass(frozen=True, slots=True)
class RunState:
    """World -> everyone: the run's phase; ``done`` tells agents to exit."""

    KIND: ClassVar[str] = "state"
    VERSION: ClassVar[int] = 1
    phase: str  # "running" | "done"
    tick: int


@dataclass(frozen=True, slots=True)
class Config:
    """World -> agent (queryable reply): the agent's configuration and the known map."""

    KIND: ClassVar[str] = "config"
    VERSION: ClassVar[int] = 1
    agent: Json  # resolved agent spec, timing, peers and links (world.scenario.agent_config)
    map: Json  # known map: bounds and mapped shapes (world.maps.KnownMapSpec.to_dict)


@dataclass(frozen=True, slots=True)
class Scene:
    """World -> viewer (queryable reply on ``rst/<run>/scene``): everything static about the run."""

    KIND: ClassVar[str] = "scene"
    VERSION: ClassVar[int] = 1
    geometry: Json  # every static shape, mapped or not (world.maps.MapGeometry.to_dict)
    scenario: Json  # the resolved scenario (world.scenario.scenario_to_dict)


Message = Sense | Command | Stats | Pose | Obstacle | Relay | Telemetry | Truth | RunState | Config | Scene
M = TypeVar("M", Sense, Command, Stats, Pose, Obstacle, Relay, Telemetry, Truth, RunState, Config, Scene)


# --------------------------------------------------------------------------- arrays


def pack_f32(a: np.ndarray) -> bytes:
    """Raw little-endian float32 bytes of an array (any shape)."""
    return np.ascontiguousarray(a, dtype="<f4").tobytes()


def unpack_f32(b: bytes, cols: int = 1) -> np.ndarray:
    """Inverse of :func:`pack_f32`; shape (N,) or (N, cols). Non-finite values raise."""
    if len(b) % (4 * cols):
        raise DecodeError("bad-array", f"{len(b)} bytes is not a whole number of {cols} float32")
    a = np.frombuffer(b, dtype="<f4")
    if not np.isfinite(a).all():
        raise DecodeError("non-finite", "array holds NaN or infinity")
    return a.reshape(-1, cols) if cols > 1 else a


# --------------------------------------------------------------------------- codec

Check = Callable[[Any, str], Any]


def _fail(field: str, want: str, got: Any) -> typing.NoReturn:
    raise DecodeError("bad-type", f"{field}: expected {want}, got {type(got).__name__}")


def _check_float(v: Any, field: str) -> float:
    if type(v) is float or type(v) is int:
        if not math.isfinite(v):
            raise DecodeError("non-finite", f"{field} is {v}")
        return float(v)
    _fail(field, "float", v)


def _check_int(v: Any, field: str) -> int:
    if type(v) is int:
        return v
    _fail(field, "int", v)


@functools.cache  # one check per type: the fast decoder recognises it (_INLINE)
def _simple(t: type) -> Check:
    def check(v: Any, field: str) -> Any:
        if type(v) is t:
            return v
        _fail(field, t.__name__, v)

    return check


def _check_json(v: Any, field: str, depth: int = 0) -> Any:
    if depth > MAX_DEPTH:
        raise DecodeError("too-deep", f"{field} nests deeper than {MAX_DEPTH}")
    if v is None or type(v) in (bool, int, str, bytes):
        return v
    if type(v) is float:
        return _check_float(v, field)
    if type(v) is list:
        return [_check_json(x, field, depth + 1) for x in v]
    if type(v) is dict:
        for key in v:
            if type(key) is not str:
                _fail(field, "str keys", key)
        return {k: _check_json(x, field, depth + 1) for k, x in v.items()}
    _fail(field, "a msgpack value", v)


def _check_carried(v: Any, field: str) -> Any:
    if type(v) is dict or type(v) is bytes:  # a map's fields are its own decode's to check
        return v
    _fail(field, "map or bytes", v)


def _checker(t: Any) -> Check:
    """Build the strict check-and-convert function for one annotated type."""
    if t == Carried:
        return _check_carried
    if t is Any:
        return _check_json
    if t is float:
        return _check_float
    if t is int:
        return _check_int
    if t in (str, bool, bytes):
        return _simple(t)
    if dataclasses.is_dataclass(t):
        return _struct(t)  # type: ignore[arg-type]
    origin, args = typing.get_origin(t), typing.get_args(t)
    if origin in (Union, types.UnionType):
        (inner,) = [a for a in args if a is not type(None)]
        inner_check = _checker(inner)
        return lambda v, f: None if v is None else inner_check(v, f)
    if origin is tuple:
        item = _checker(args[0])
        # the common cases, checked with no call per item: ints, strs (a Relay's keys), and a
        # Relay's messages
        plain = {_check_int: int, _simple(str): str}.get(item)
        carried = item is _check_carried

        def check_tuple(v: Any, f: str) -> tuple[Any, ...]:
            if type(v) is not list:
                _fail(f, "array", v)
            if plain is not None and not [x for x in v if type(x) is not plain]:
                return tuple(v)
            if carried and not [x for x in v if type(x) is not dict and type(x) is not bytes]:
                return tuple(v)
            return tuple(item(x, f) for x in v)

        return check_tuple
    if origin is dict:
        value = _checker(args[1])
        ints, floats = value is _check_int, value is _check_float

        def check_dict(v: Any, f: str) -> dict[str, Any]:
            if type(v) is not dict:
                _fail(f, "map", v)
            # the common cases (a Sense's watermarks and ranges): str keys, int or finite float
            # values (x - x is 0.0 only for a finite float), checked with no call per entry
            if ints and not [k for k, x in v.items() if type(k) is not str or type(x) is not int]:
                return dict(v)
            if floats and not [
                k for k, x in v.items() if type(k) is not str or type(x) is not float or x - x != 0.0
            ]:
                return dict(v)
            out = {}
            for key, x in v.items():
                if type(key) is not str:
                    _fail(f, "str keys", key)
                try:
                    out[key] = value(x, f)
                except DecodeError:  # again, to name the entry (not formatted for every good one)
                    value(x, f"{f}.{key}")
                    raise
            return out

        return check_dict
    raise TypeError(f"no codec for type {t!r}")


@dataclass(frozen=True)
class _Schema:
    cls: type[Any]  # a message dataclass: KIND, VERSION and its fields
    fields: tuple[str, ...]
    checks: tuple[Check, ...]
    required: frozenset[str]
    names: frozenset[str] = frozenset()  # every field
    pairs: tuple[tuple[str, Check], ...] = ()  # (field, its check), in field order


def _schema(cls: type) -> _Schema:
    hints = typing.get_type_hints(cls, globalns={**vars(sys.modules[cls.__module__]), "Json": Any})
    fs = [f for f in dataclasses.fields(cls)]
    required = frozenset(
        f.name for f in fs if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
    )
    names = tuple(f.name for f in fs)
    checks = tuple(_checker(hints[f.name]) for f in fs)
    return _Schema(cls, names, checks, required, frozenset(names), tuple(zip(names, checks, strict=True)))


# the checks the fast decoder writes out inline, by the name of their type
_INLINE = {_check_int: "int", _check_float: "float", **{_simple(t): t.__name__ for t in (str, bool, bytes)}}


def _fast(cls: type, pairs: tuple[tuple[str, Check], ...]) -> Callable[[dict[str, Any]], Any]:
    """The decoder of ``cls`` for the common case, a body with exactly its fields
    (``codegen.dict_decoder``): int, float, str, bool and bytes fields are checked inline, any
    other field by its check. It returns None as soon as an inline field is not of its type (or
    a float is not finite), and the general path then names that field exactly as before, so
    what is accepted, what it decodes to and every error are unchanged; only a good message
    costs fewer calls. Made on a kind's first decode (``_FAST``): a process compiles only the
    kinds it hears."""
    return codegen.dict_decoder(cls, [(name, _INLINE.get(chk, chk)) for name, chk in pairs])


@functools.cache
def _struct(cls: type) -> Check:
    """The check of a nested dataclass (``comms.schema``): a map with exactly its fields."""
    schema = _schema(cls)
    fields = set(schema.fields)

    def check(v: Any, f: str) -> Any:
        if type(v) is not dict:
            _fail(f, "map", v)
        extra = v.keys() - fields
        if extra:
            raise DecodeError("extra-field", f"{f}: unexpected {sorted(map(str, extra))[:3]}")
        missing = schema.required - v.keys()
        if missing:
            raise DecodeError("missing-field", f"{f}: missing {sorted(missing)[:3]}")
        checks = zip(schema.fields, schema.checks, strict=True)
        return cls(**{n: chk(v[n], f"{f}.{n}") for n, chk in checks if n in v})

    return check


_SCHEMAS: dict[str, _Schema] = {
    c.KIND: _schema(c)
    for c in (Sense, Command, Stats, Pose, Obstacle, Relay, Telemetry, Truth, RunState, Config, Scene)
}


_FAST: dict[str, Callable[[dict[str, Any]], Any]] = {}  # kind -> its fast decoder (_fast)


@functools.cache
def wire_decoder(cls: type[M]) -> Callable[[Any], M | None]:
    """A msgspec decoder of one msgpack map of ``cls`` (bytes, or a ``msgspec.Raw`` cut from a
    relay) for the common case (``codegen.wire_decoder``): what :func:`decode` would return, or
    None where ``decode`` must decide, so every refusal and its reason stay ``decode``'s. For the
    kinds whose fields are all required str, int, float or bytes (Pose, Obstacle)."""
    schema = _SCHEMAS[cls.KIND]
    types_ = {_check_int: int, _check_float: float, _simple(str): str, _simple(bytes): bytes}
    if schema.required != schema.names or any(chk not in types_ for _, chk in schema.pairs):
        raise TypeError(f"{cls.__name__} has fields the wire decoder does not take")
    return codegen.wire_decoder(cls, [(name, types_[chk]) for name, chk in schema.pairs])


def encode(msg: Message) -> bytes:
    """msgpack bytes of a message (tuples become arrays)."""
    body: dict[str, Any] = {"kind": msg.KIND, "version": msg.VERSION}
    for name in _SCHEMAS[msg.KIND].fields:
        body[name] = getattr(msg, name)
    return msgpack.packb(body, use_bin_type=True)


T = TypeVar("T")


def convert(data: Any, cls: type[T]) -> T:
    """Strictly convert plain data (as it travels: maps, arrays, numbers) into the dataclass
    ``cls``, by the same checks as :func:`decode`; raises :class:`DecodeError` naming the field."""
    try:
        body = msgpack.unpackb(msgpack.packb(data, use_bin_type=True), raw=False, strict_map_key=True)
    except (TypeError, ValueError, OverflowError) as exc:
        raise DecodeError("malformed", f"{cls.__name__}: not plain data ({exc})") from None
    target: type = cls  # the checks are cached per class
    return _struct(target)(body, cls.__name__)


def decode(payload: bytes, expect: type[M] | None = None) -> M:
    """Strictly decode ``payload``; with ``expect``, any other kind is rejected too."""
    if len(payload) > MAX_PAYLOAD:
        raise DecodeError("oversized", f"{len(payload)} bytes > {MAX_PAYLOAD}")
    try:
        body = msgpack.unpackb(payload, raw=False, strict_map_key=True)
    except Exception as exc:  # msgpack raises several unrelated types for garbage
        raise DecodeError("malformed", f"not msgpack ({type(exc).__name__})") from None
    if type(body) is not dict:
        raise DecodeError("malformed", f"top level is {type(body).__name__}, not a map")
    return decode_map(body, expect)


def decode_map(body: dict[str, Any], expect: type[M] | None = None) -> M:
    """:func:`decode` of a payload already unpacked into ``body`` (which it consumes): a
    relayed map (``Relay``) is decoded, or refused, as its sample would have been."""
    kind, version = body.pop("kind", None), body.pop("version", None)
    schema = _SCHEMAS.get(kind) if type(kind) is str else None
    if schema is None:
        raise DecodeError("unknown-kind", f"kind {kind!r}")
    if expect is not None and schema.cls is not expect:
        raise DecodeError("wrong-kind", f"expected {expect.KIND}, got {kind}")
    if version != schema.cls.VERSION or type(version) is not int:
        raise DecodeError("bad-version", f"{kind} version {version!r}, expected {schema.cls.VERSION}")
    if body.keys() == schema.names:  # the common case, every field and nothing else: in order
        fast = _FAST.get(kind)
        if fast is None:
            fast = _FAST[kind] = _fast(schema.cls, schema.pairs)
        if (msg := fast(body)) is not None:
            return msg
        return schema.cls(*[chk(body[n], n) for n, chk in schema.pairs])
    extra = body.keys() - schema.names
    if extra:
        raise DecodeError("extra-field", f"{kind}: unexpected {sorted(extra)[:3]}")
    missing = schema.required - body.keys()
    if missing:
        raise DecodeError("missing-field", f"{kind}: missing {sorted(missing)[:3]}")
    values = {n: chk(body[n], n) for n, chk in zip(schema.fields, schema.checks, strict=True) if n in body}
    return schema.cls(**values)
