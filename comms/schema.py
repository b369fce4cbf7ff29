"""The contracts between the processes that are not messages of their own, typed: what the world
tells an agent when it joins (:class:`AgentSetup`, :class:`KnownMap`, in the ``Config`` reply),
what the viewer draws (:class:`SceneGeometry`, in the ``Scene`` reply; :class:`TelemetryData`,
in every ``Telemetry``) and what a run leaves behind (:class:`RunResult`, ``result.json``).

On the wire they stay what they were, plain msgpack maps inside a ``messages.Config`` or
``Telemetry`` (whose fields are free-form, so the viewer reads them as they are); each side
converts at its boundary with ``to_wire`` and ``from_wire``, which checks strictly with the
messages' own codec (``messages.convert``): a missing, extra or mistyped field is a
``messages.DecodeError`` that names it.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, TypeVar

from comms import messages

Json = Any  # a free-form msgpack value (see comms.messages)
T = TypeVar("T")


def _to_wire(obj: object) -> dict[str, Any]:
    """A dataclass as the plain map it travels as: tuples stay (msgpack packs them as arrays),
    nested dataclasses become maps, ``None`` optional fields are left out."""

    def plain(v: Any) -> Any:
        if dataclasses.is_dataclass(v) and not isinstance(v, type):
            return _to_wire(v)
        return v

    return {
        f.name: plain(getattr(obj, f.name))
        for f in dataclasses.fields(obj)  # type: ignore[arg-type]
        if not (getattr(obj, f.name) is None and f.default is None)
    }


@dataclass(frozen=True, slots=True)
class Resume:
    """A rejoin: where the run stands when a (re)started agent joins it under way."""

    tick: int  # the tick the world is at
    pose: tuple[float, ...]  # the robot's true pose (x, y, heading) [m, m, rad]: the estimator starts here
    seq: int  # the last net sequence number the world saw from this agent


@dataclass(frozen=True, slots=True)
class Transport:
    mode: str  # "realtime": peer messages over UDP, best effort, to the world's UDP twin endpoint


@dataclass(frozen=True, slots=True)
class AgentSetup:
    """One agent's configuration (``Config.agent``): its resolved spec, the clock, its peers, the
    receiver-side link it hears each peer's topic through, and the publish rates. Built from
    ``world.scenario.agent_config``; read by ``agents.config.from_config``."""

    scenario: str
    seed: int
    dt: float  # [s]
    duration: float  # [s]
    agent: dict[str, Json]  # the agent's resolved spec (world.scenario's AgentSpec, as plain data)
    peers: tuple[str, ...]
    rates: dict[str, float]  # topic -> publish rate [Hz]
    receive: dict[str, dict[str, dict[str, Json]]]  # peer -> topic -> LinkSpec fields
    resume: Resume | None = None  # present when the agent (re)joins a run already under way
    transport: Transport | None = None  # present in realtime mode

    @classmethod
    def from_wire(cls, data: Mapping[str, Any]) -> AgentSetup:
        return messages.convert(data, cls)

    def to_wire(self) -> dict[str, Any]:
        return _to_wire(self)

    @property
    def realtime(self) -> bool:
        return self.transport is not None and self.transport.mode == "realtime"


@dataclass(frozen=True, slots=True)
class KnownMap:
    """The map an agent is given (``Config.map``): the free-space bounds and the mapped shapes
    only (``world.maps.MapGeometry.known``)."""

    bounds: tuple[float, ...]  # (xmin, ymin, xmax, ymax) [m]
    polygons: tuple[tuple[tuple[float, ...], ...], ...]  # each a ring of (x, y) [m]
    circles: tuple[tuple[float, ...], ...]  # each (x, y, radius) [m]

    @classmethod
    def from_wire(cls, data: Mapping[str, Any]) -> KnownMap:
        return messages.convert(data, cls)

    def to_wire(self) -> dict[str, Any]:
        """As ``MapGeometry.known`` gives it: lists (the agents' field cache is keyed by it)."""
        return {
            "bounds": list(self.bounds),
            "polygons": [[list(p) for p in poly] for poly in self.polygons],
            "circles": [list(c) for c in self.circles],
        }


@dataclass(frozen=True, slots=True)
class ScenePolygon:
    points: tuple[tuple[float, ...], ...]  # a ring of (x, y) [m]
    mapped: bool  # in the agents' known map
    name: str = ""


@dataclass(frozen=True, slots=True)
class SceneCircle:
    center: tuple[float, ...]  # (x, y) [m]
    radius: float  # [m]
    mapped: bool  # in the agents' known map
    name: str = ""


@dataclass(frozen=True, slots=True)
class SceneGeometry:
    """Every static shape of a run, mapped or not (``messages.Scene.geometry``, from
    ``world.maps.MapGeometry.to_dict``): what the viewer draws."""

    bounds: tuple[float, ...]  # (xmin, ymin, xmax, ymax) [m]
    polygons: tuple[ScenePolygon, ...] = ()
    circles: tuple[SceneCircle, ...] = ()

    @classmethod
    def from_wire(cls, data: Mapping[str, Any]) -> SceneGeometry:
        return messages.convert(data, cls)

    def to_wire(self) -> dict[str, Any]:
        """As ``MapGeometry.to_dict`` gives it: lists, every key present."""
        return {
            "bounds": list(self.bounds),
            "polygons": [
                {"points": [list(p) for p in s.points], "mapped": s.mapped, "name": s.name}
                for s in self.polygons
            ],
            "circles": [
                {"center": list(s.center), "radius": s.radius, "mapped": s.mapped, "name": s.name}
                for s in self.circles
            ],
        }


@dataclass(frozen=True, slots=True)
class TelemetryData:
    """What an agent thinks and plans at one tick (``messages.Telemetry.data``), built by
    ``agents.pipeline.telemetry`` and drawn by the viewer (``viz.telemetry``), which checks it
    with :meth:`from_wire` as it arrives. ``held``, ``forces``, ``force`` and ``subgoal`` are
    left out on the wire when there are none."""

    est: tuple[float, ...]  # estimated pose (x, y, heading) [m, m, rad]
    cmd: tuple[float, ...]  # the command (v, w) [m/s, rad/s]
    V: float  # the controller's Lyapunov function [-]
    done: bool  # converged on the final goal
    peers: dict[str, tuple[float, ...]]  # peer id -> where it is believed to be (x, y) [m]
    sent: int  # net messages published so far
    links: dict[str, tuple[int, ...]]  # "<sender>/<topic>" -> ledger counts (comms.loss.compact)
    rejected: dict[str, int]  # refusals so far by reason (agents.guard)
    depth: bytes  # the camera's columns this tick, float32 LE [m]
    held: tuple[float, ...] | None = None  # the held obstacle point (x, y) [m]
    forces: dict[str, tuple[float, ...]] | None = None  # the planner's components [-]
    force: tuple[float, ...] | None = None  # their resultant [-]
    subgoal: tuple[float, ...] | None = None  # the point steered for (x, y) [m]

    @classmethod
    def from_wire(cls, data: Mapping[str, Any]) -> TelemetryData:
        return messages.convert(data, cls)

    def to_wire(self) -> dict[str, Any]:
        return _to_wire(self)


@dataclass(frozen=True, slots=True)
class RunResult:
    """A run's ``result.json``. An in-process run (``experiments.local``) has the first seven
    fields only; the world process fills the rest. ``to_dict`` gives exactly the keys each has
    (``experiments.runs`` and ``experiments.summary`` read them by name)."""

    scenario: str
    seed: int
    sim_time: float  # [s]
    ticks: int
    collisions: int
    trajectory_sha256: str
    agents: dict[str, Json]  # per agent: world.metrics.Metrics.agents
    # the world process's (None in an in-process run)
    run: str | None = None
    completed: bool | None = None
    wall_time: float | None = None  # [s]
    ticks_per_s: float | None = None
    mode: str | None = None  # "lockstep" | "realtime"
    late_commands: int | None = None
    overruns: int | None = None
    timing: dict[str, float] | None = None  # [us/tick] per phase of the world's loop
    tick_ms: dict[str, float] | None = None  # world's wall time per tick [ms]: p50, p90, p99, max
    # [us/tick] the agents' main threads' CPU per phase of their ticks, mean over the agents that
    # reported it (messages.Stats.cpu_us): intake, pipeline, publish, other
    agent_cpu: dict[str, float] | None = None
    rejected: dict[str, int] | None = None  # commands refused, by reason
    commands: dict[str, int] | None = None  # accepted per agent
    events: tuple[dict[str, Json], ...] | None = None  # crashes, rejoins, stalls, in order
    config: dict[str, Json] | None = None  # the resolved scenario

    CORE = ("scenario", "seed", "sim_time", "ticks", "collisions", "trajectory_sha256", "agents")

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> RunResult:
        """A result as read back from ``result.json`` (checked: ``messages.DecodeError``)."""
        return messages.convert(data, cls)

    def to_dict(self) -> dict[str, Any]:
        names = [f.name for f in dataclasses.fields(self)] if self.run is not None else list(self.CORE)
        out = {n: getattr(self, n) for n in names}
        if out.get("events") is not None:
            out["events"] = list(out["events"])
        return out
