"""The scenario schema: frozen dataclasses, each checking its own values (docs/design.md "The world").

A check that fails raises `FieldError` with the key relative to its table; the builder
(``world.strict``) turns it into the one-line `ScenarioError` with the full key path. The TOML
shape, the merging rules and the round trip are described in ``world.scenario``.
"""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

from comms.loss import LinkSpec
from world.kidnap import EkfSpec, EventSpec
from world.sensors import SensorNoise
from world.spec_base import (
    FieldError,
    FrozenMap,
    ScenarioError,
    check,
    check_choice,
    key_path,
    suggest,
)

MAPS = ("lab", "empty")
SHAPES = ("box", "circle", "polygon")
LOCALIZATIONS = ("ekf", "truth")
TOPICS = ("pose", "obstacle", "all")
ANY_AGENT = "*"  # wildcard for LinkOverride.from_ / to
DEFAULT_PLANNER = "vff-com"
_ID_RE = re.compile(r"[a-z0-9_-]+")

# ------------------------------------------------------------------------------------ dataclasses


@dataclass(frozen=True, kw_only=True)
class WorldSpec:
    map: str = "lab"  # "lab" | "empty" (a walled rectangle of `size`)
    size: tuple[float, float] | None = None  # [m] width, height; required iff map = "empty"
    dt: float = 0.1  # control period [s]
    substeps: int = 10  # physics substeps per control period [-]

    def __post_init__(self) -> None:
        check_choice("map", self.map, MAPS)
        if self.map == "empty" and self.size is None:
            raise FieldError("size", "required for map = 'empty'", "add size = [w, h] [m]")
        if self.map != "empty" and self.size is not None:
            raise FieldError("size", f"only used with map = 'empty', not {self.map!r}", "remove it")
        if self.size is not None:
            check(min(self.size) > 0.0, "size", f"{list(self.size)} is not positive", "use w, h > 0 [m]")
        check(self.dt > 0.0, "dt", f"{self.dt} is not positive", "use a control period > 0 [s], e.g. 0.1")
        check(self.substeps >= 1, "substeps", f"{self.substeps} is less than 1", "use an integer >= 1")


@dataclass(frozen=True, kw_only=True)
class PerturbSpec:
    """A family of starts: each agent's start jittered uniformly by the run seed (``world.perturb``).

    ``position`` is the half-width of the square around the nominal start [m], ``heading`` the
    half-width of the heading interval [deg]; 0 and 0 (the default) leave the starts as written.
    ``applied`` is set once the jitter is in ``agents[*].start``, so an exported scenario
    (``result.json``'s ``config``) loads back to the same starts instead of being jittered twice.
    """

    position: float = 0.0  # half-width of the start's x and y jitter [m]
    heading: float = 0.0  # half-width of the start heading's jitter [deg]
    mover_speed: float = 0.0  # half-width of each mover's speed jitter [m/s] (world.perturb)
    mover_heading: float = 0.0  # half-width of each mover's path rotation about its first point [deg]
    applied: bool = False

    def __post_init__(self) -> None:
        check(self.position >= 0.0, "position", f"{self.position} is negative", "use a half-width >= 0 [m]")
        check(0.0 <= self.heading <= 180.0, "heading", f"{self.heading} is out of range", "use 0..180 [deg]")
        check(self.mover_speed >= 0.0, "mover_speed", f"{self.mover_speed} is negative", "use >= 0 [m/s]")
        check(0.0 <= self.mover_heading <= 180.0, "mover_heading", "out of range", "use 0..180 [deg]")

    @property
    def active(self) -> bool:
        spread = max(self.position, self.heading, self.mover_speed, self.mover_heading) > 0.0
        return spread and not self.applied


@dataclass(frozen=True, kw_only=True)
class ObstacleSpec:
    shape: str  # "box" | "circle" | "polygon"
    center: tuple[float, float] | None = None  # [m] box and circle
    size: tuple[float, float] | None = None  # [m] box width, height
    radius: float | None = None  # [m] circle
    points: tuple[tuple[float, float], ...] | None = None  # [m] polygon vertices, world frame
    angle: float = 0.0  # [rad] box rotation about its centre
    mapped: bool = False  # True: in every agent's known map; False: only seen by cameras
    visible_to: tuple[str, ...] | None = None  # ids of the agents whose cameras see it; None: all

    def __post_init__(self) -> None:
        check_choice("shape", self.shape, SHAPES)
        needs = {"box": ("center", "size"), "circle": ("center", "radius"), "polygon": ("points",)}
        for name in ("center", "size", "radius", "points"):
            given = getattr(self, name) is not None
            if name in needs[self.shape]:
                check(given, name, f"required for shape = {self.shape!r}", f"add {name} = {_EXAMPLES[name]}")
            else:
                check(not given, name, f"not used by shape = {self.shape!r}", "remove it")
        check(self.shape == "box" or self.angle == 0.0, "angle", "only used by shape = 'box'", "remove it")
        if self.size is not None:
            check(min(self.size) > 0.0, "size", f"{list(self.size)} is not positive", "use w, h > 0 [m]")
        if self.radius is not None:
            check(self.radius > 0.0, "radius", f"{self.radius} is not positive", "use a radius > 0 [m]")
        if self.points is not None:
            check(
                len(self.points) >= 3, "points", f"{len(self.points)} points", "a polygon needs >= 3 points"
            )
            check(
                abs(_polygon_area(self.points)) > 1e-12,
                "points",
                "the polygon has no area",
                "give vertices that are not all on one line",
            )

    def contains(self, x: float, y: float) -> bool:
        """Whether the point (x, y) [m] lies inside the obstacle."""
        if self.center is not None and self.radius is not None:  # circle
            return math.hypot(x - self.center[0], y - self.center[1]) < self.radius
        if self.center is not None and self.size is not None:  # box, rotated by angle
            c, s = math.cos(self.angle), math.sin(self.angle)
            dx, dy = x - self.center[0], y - self.center[1]
            u, v = c * dx + s * dy, -s * dx + c * dy
            return abs(u) < self.size[0] / 2 and abs(v) < self.size[1] / 2
        inside = False  # polygon: even-odd ray casting
        pts = self.points or ()
        for (x1, y1), (x2, y2) in zip(pts, pts[1:] + pts[:1], strict=True):
            if (y1 > y) != (y2 > y) and x < x1 + (y - y1) * (x2 - x1) / (y2 - y1):
                inside = not inside
        return inside


_EXAMPLES = {"center": "[x, y]", "size": "[w, h]", "radius": "0.5", "points": "[[x, y], ...]"}


def _polygon_area(points: Sequence[tuple[float, float]]) -> float:
    return 0.5 * sum(
        x1 * y2 - x2 * y1 for (x1, y1), (x2, y2) in zip(points, [*points[1:], points[0]], strict=True)
    )


@dataclass(frozen=True, kw_only=True)
class MoverSpec:
    """A scripted person: kinematic, non-communicating, walks `path` at `speed`."""

    id: str
    path: tuple[tuple[float, float], ...]  # [m] waypoints, >= 2
    speed: float  # [m/s] > 0
    radius: float = 0.25  # [m]
    start_time: float = 0.0  # [s] sim time it starts walking
    loop: bool = False  # True: walk back to the first waypoint and repeat

    def __post_init__(self) -> None:
        check(
            bool(_ID_RE.fullmatch(self.id)),
            "id",
            f"{self.id!r} is not a simple name",
            "use lowercase letters, digits, '_' and '-' only",
        )
        check(
            len(self.path) >= 2,
            "path",
            f"{len(self.path)} point(s)",
            "a path needs >= 2 points [[x, y], ...]",
        )
        check(self.speed > 0.0, "speed", f"{self.speed} is not positive", "use a speed > 0 [m/s]")
        check(self.radius > 0.0, "radius", f"{self.radius} is not positive", "use a radius > 0 [m]")
        check(self.start_time >= 0.0, "start_time", f"{self.start_time} is negative", "use a time >= 0 [s]")


@dataclass(frozen=True, kw_only=True)
class TopicSpec:
    """One peer topic: publish rate and the default link every receiver hears it through.

    TOML is flat: `pose = { rate = 10.0, loss = 0.2 }`, i.e. `rate` plus any LinkSpec field.
    """

    rate: float = 10.0  # publish rate [Hz]
    link: LinkSpec = field(default_factory=LinkSpec)

    def __post_init__(self) -> None:
        check(self.rate > 0.0, "rate", f"{self.rate} is not positive", "use a rate > 0 [Hz]")
        # the link's values are checked by LinkSpec itself, on construction


@dataclass(frozen=True, kw_only=True)
class LinkOverride:
    """Overrides some LinkSpec fields for messages `from_` -> `to` on `topic`.

    TOML is flat: `{ from = "a", to = "b", topic = "pose", loss = 0.5 }`. `link` holds only the
    fields given (field name -> value); the others come from the topic's spec.
    """

    from_: str  # sender agent id or "*"; TOML key "from"
    to: str  # receiver agent id or "*"
    topic: str = "all"  # "pose" | "obstacle" | "all"
    link: Mapping[str, object] = field(default_factory=FrozenMap)

    def __post_init__(self) -> None:
        check_choice("topic", self.topic, TOPICS)
        names = [f.name for f in dataclasses.fields(LinkSpec)]
        for name in self.link:
            check(name in names, name, "unknown key", suggest(name, names))

    def matches(self, sender: str, receiver: str, topic: str) -> bool:
        return (
            self.from_ in (sender, ANY_AGENT)
            and self.to in (receiver, ANY_AGENT)
            and self.topic in (topic, "all")
        )

    def apply(self, base: LinkSpec) -> LinkSpec:
        return dataclasses.replace(base, **self.link)  # type: ignore[arg-type]


@dataclass(frozen=True, kw_only=True)
class CommsSpec:
    pose: TopicSpec = field(default_factory=TopicSpec)
    obstacle: TopicSpec = field(default_factory=TopicSpec)
    links: tuple[LinkOverride, ...] = ()

    def __post_init__(self) -> None:
        for i, override in enumerate(self.links):
            for topic in ("pose", "obstacle"):
                if override.topic in (topic, "all"):
                    try:  # LinkSpec checks the overridden values on construction
                        override.apply(self.topic(topic).link)
                    except FieldError as exc:
                        where = key_path(f"links[{i}]", exc.key)
                        raise FieldError(where, exc.problem, exc.fix, exc.owner) from None

    def topic(self, topic: str) -> TopicSpec:
        check_choice("topic", topic, ("pose", "obstacle"))
        return self.pose if topic == "pose" else self.obstacle

    def link_for(self, sender: str, receiver: str, topic: str) -> LinkSpec:
        """The effective link `sender` -> `receiver` for `topic` ("pose" | "obstacle")."""
        spec = self.topic(topic).link
        for override in self.links:
            if override.matches(sender, receiver, topic):
                spec = override.apply(spec)
        return spec


@dataclass(frozen=True, kw_only=True)
class SensorSpec:
    """Front depth camera (docs/algorithms.md §3)."""

    fov_deg: float = 57.0  # horizontal field of view [deg]
    columns: int = 640  # depth columns across the field of view [-]
    max_range: float = 2.7  # readings beyond are dropped [m]
    min_range: float = 0.5  # readings below are dropped [m]
    hold_time: float = 1.0  # nearest point held after it leaves the view [s]; 0 disables the hold
    track: bool = False  # the held point moves at its estimated velocity (ours; the sources hold it still)
    share_points: int = 8  # most points of the seen obstacle's visible face sent to peers; 1: the nearest [-]
    shared_hold: float | None = None  # a peer's shared obstacle is kept this long after it was seen [s];
    # None: hold_time (a shared point is held like one's own)
    noise_coeff: float = 1.43e-3  # axial sigma = noise_coeff * z^2 [1/m]
    dropout: float = 0.01  # probability a column reads nothing [-]

    def __post_init__(self) -> None:
        check(
            0.0 < self.fov_deg <= 360.0,
            "fov_deg",
            f"{self.fov_deg} is outside (0, 360]",
            "use a field of view in degrees, e.g. 57.0",
        )
        check(self.columns >= 1, "columns", f"{self.columns} is less than 1", "use an integer >= 1")
        check(self.min_range >= 0.0, "min_range", f"{self.min_range} is negative", "use a range >= 0 [m]")
        check(
            self.max_range > self.min_range,
            "max_range",
            f"{self.max_range} is not above min_range = {self.min_range}",
            "use max_range > min_range [m]",
        )
        check(self.hold_time >= 0.0, "hold_time", f"{self.hold_time} is negative", "use a time >= 0 [s]")
        check(self.share_points >= 1, "share_points", f"{self.share_points} < 1", "use an integer >= 1")
        check(
            self.shared_hold is None or self.shared_hold >= 0.0,
            "shared_hold",
            f"{self.shared_hold} is negative",
            "use a time >= 0 [s], or leave it out to use hold_time",
        )
        check(self.noise_coeff >= 0.0, "noise_coeff", f"{self.noise_coeff} is negative", "use a value >= 0")
        check(
            0.0 <= self.dropout < 1.0,
            "dropout",
            f"{self.dropout} is outside [0, 1)",
            "use a probability in [0, 1)",
        )


def _check_noise(noise: SensorNoise) -> None:
    """Every SensorNoise field is a std, a rate, a time or a bound: none is negative."""
    for f in dataclasses.fields(noise):
        value = getattr(noise, f.name)
        if isinstance(value, int | float):
            check(value >= 0.0, f"noise.{f.name}", f"{value} is negative", "use a value >= 0")
        low = f.name.removesuffix("_max") + "_min"
        if f.name.endswith("_max") and hasattr(noise, low):
            check(
                value >= getattr(noise, low),
                f"noise.{f.name}",
                f"{value} is below {low}",
                f"use {f.name} >= {low}",
            )
    check(
        noise.fix_outlier_prob <= 1.0,
        "noise.fix_outlier_prob",
        f"{noise.fix_outlier_prob} is above 1",
        "use a probability in [0, 1]",
    )


def _check_robot(spec: AgentDefaults | AgentSpec) -> None:
    check(spec.radius > 0.0, "radius", f"{spec.radius} is not positive", "use a radius > 0 [m], e.g. 0.2")
    check(
        spec.wheel_base > 0.0,
        "wheel_base",
        f"{spec.wheel_base} is not positive",
        "use a wheel base > 0 [m], e.g. 0.3",
    )
    check(
        isinstance(spec.planner.get("name"), str),
        "planner.name",
        "missing or not a string",
        f'add name = "{DEFAULT_PLANNER}" to the planner table',
    )
    check_choice("localization", spec.localization, LOCALIZATIONS)
    _check_noise(spec.noise)


@dataclass(frozen=True, kw_only=True)
class AgentDefaults:
    radius: float = 0.2  # [m]
    wheel_base: float = 0.3  # distance between the wheels [m]
    planner: Mapping[str, object] = FrozenMap({"name": DEFAULT_PLANNER})  # validated by agents.planning
    controller: Mapping[str, object] = FrozenMap()  # validated by agents.control
    sensor: SensorSpec = field(default_factory=SensorSpec)
    noise: SensorNoise = field(default_factory=SensorNoise)
    ekf: EkfSpec = field(default_factory=EkfSpec)  # the filter's recovery rule (world.kidnap)
    localization: str = "ekf"  # "ekf" | "truth"
    communicates: bool = True  # False: publishes and hears nothing on net/*

    def __post_init__(self) -> None:
        _check_robot(self)


@dataclass(frozen=True, kw_only=True)
class AgentSpec:
    """One robot, with agent_defaults already merged in."""

    id: str  # simple name, used in Zenoh keys
    start: tuple[float, float, float]  # x [m], y [m], heading [rad]
    goal: tuple[float, float]  # x [m], y [m]
    goal_heading: float | None = None  # final heading [rad]; None: any
    radius: float = 0.2  # [m]
    wheel_base: float = 0.3  # [m]
    planner: Mapping[str, object] = FrozenMap({"name": DEFAULT_PLANNER})
    controller: Mapping[str, object] = FrozenMap()
    sensor: SensorSpec = field(default_factory=SensorSpec)
    noise: SensorNoise = field(default_factory=SensorNoise)
    ekf: EkfSpec = field(default_factory=EkfSpec)
    localization: str = "ekf"
    communicates: bool = True

    def __post_init__(self) -> None:
        check(
            bool(_ID_RE.fullmatch(self.id)),
            "id",
            f"{self.id!r} is not a simple name",
            "use lowercase letters, digits, '_' and '-' only (it is part of Zenoh keys)",
        )
        _check_robot(self)


@dataclass(frozen=True, kw_only=True)
class Scenario:
    name: str
    description: str = ""
    seed: int = 0  # run seed [-], >= 0
    duration: float  # simulated time limit [s]
    world: WorldSpec = field(default_factory=WorldSpec)
    obstacles: tuple[ObstacleSpec, ...] = ()
    movers: tuple[MoverSpec, ...] = ()
    comms: CommsSpec = field(default_factory=CommsSpec)
    agent_defaults: AgentDefaults = field(default_factory=AgentDefaults)
    agents: tuple[AgentSpec, ...]
    perturb: PerturbSpec = field(default_factory=PerturbSpec)
    events: tuple[EventSpec, ...] = ()  # scripted events on the truth (world.kidnap)

    def __post_init__(self) -> None:
        check(self.seed >= 0, "seed", f"{self.seed} is negative", "use an integer >= 0")
        check(
            self.duration > 0.0,
            "duration",
            f"{self.duration} is not positive",
            "use a simulated time limit > 0 [s]",
        )
        check(
            len(self.agents) >= 1,
            "agents",
            "no agents",
            "add at least one [[agents]] table with id, start, goal",
        )
        ids: dict[str, int] = {}
        for i, agent in enumerate(self.agents):
            check(
                agent.id not in ids,
                f"agents[{i}].id",
                f"{agent.id!r} is already agents[{ids.get(agent.id)}]",
                "give every agent its own id",
            )
            ids[agent.id] = i
        movers: dict[str, int] = {}
        for i, mover in enumerate(self.movers):
            check(
                mover.id not in movers,
                f"movers[{i}].id",
                f"{mover.id!r} is already movers[{movers.get(mover.id)}]",
                "give every mover its own id",
            )
            check(
                mover.id not in ids,
                f"movers[{i}].id",
                f"{mover.id!r} is also an agent id",
                "movers and agents need different ids",
            )
            movers[mover.id] = i
        for i, event in enumerate(self.events):
            check(
                event.agent in ids,
                f"events[{i}].agent",
                f"no agent {event.agent!r}",
                suggest(event.agent, list(ids), "agent ids"),
            )
        for i, override in enumerate(self.comms.links):
            for key, value in (("from", override.from_), ("to", override.to)):
                check(
                    value == ANY_AGENT or value in ids,
                    f"comms.links[{i}].{key}",
                    f"no agent {value!r}",
                    suggest(value, [*ids, ANY_AGENT], "agent ids"),
                )
        for i, agent in enumerate(self.agents):
            for key, (x, y) in (("start", agent.start[:2]), ("goal", agent.goal)):
                for j, ob in enumerate(self.obstacles):
                    check(
                        not ob.contains(x, y),
                        f"agents[{i}].{key}",
                        f"({x}, {y}) is inside obstacles[{j}]",
                        f"move the {key} out of the {ob.shape}",
                    )
            for j in range(i):
                other = self.agents[j]
                gap = math.dist(agent.start[:2], other.start[:2]) - agent.radius - other.radius
                check(
                    gap >= 0.0,
                    f"agents[{i}].start",
                    f"overlaps agents[{j}] ({other.id!r}) by {-gap:.3g} m",
                    "move the robots apart",
                )

    def agent(self, agent_id: str) -> AgentSpec:
        for agent in self.agents:
            if agent.id == agent_id:
                return agent
        raise ScenarioError(
            self.name,
            "agents",
            f"no agent {agent_id!r}",
            suggest(agent_id, [a.id for a in self.agents], "agent ids"),
        )
