"""Strict loading of scenario TOML into frozen dataclasses (docs/design.md "The world").

Every problem is one `ScenarioError` line, `<file>: <key.path>: <what is wrong>; <fix>`:

    t3.toml: agents[1].planer: unknown key; did you mean 'planner'?

The TOML shape::

    name, description, seed, duration         # duration [s] simulated time limit
    [world]          map, size, dt, substeps
    [[obstacles]]    shape = box | circle | polygon, center, size, radius, points, angle, mapped
    [[movers]]       id, path, speed, radius, start_time, loop
    [comms]          pose = {rate, <LinkSpec fields>}, obstacle = {...}
    [[comms.links]]  from, to, topic = pose | obstacle | all, <LinkSpec fields to override>
    [agent_defaults] radius, wheel_base, planner, controller, sensor, noise, localization, communicates
    [[agents]]       id, start = [x, y, heading], goal = [x, y] or [x, y, heading], + any default
    [perturb]        position [m], heading [deg]: a family of starts drawn from the seed
    [[events]]       kind = kidnap, agent, time [s], offset [m], turn [deg] (world.kidnap)

Choices made here:
- Per-agent tables merge into `agent_defaults`, and `agent_defaults` into the built-in defaults,
  key by key for the tables `planner`, `controller`, `sensor` and `noise`. A planner table that
  names a *different* planner does not inherit the other planner's parameters.
- `LinkOverride.link` holds only the LinkSpec fields the override sets (a dict of overrides);
  `CommsSpec.link_for(sender, receiver, topic)` resolves the effective `LinkSpec`. `from`/`to`
  may be `"*"` for any agent. Later overrides win.
- `goal = [x, y, heading]` is stored as `goal = (x, y)` and `goal_heading = heading`; the TOML key
  `goal_heading` is accepted too (it is what `scenario_to_dict` writes).
- `scenario_to_dict` writes the same TOML-shaped tree, fully resolved, with `math.inf` written as
  `None` (strict JSON and the strict message decoder refuse non-finite numbers); the builder reads
  `None` back as `math.inf` for the fields whose default is `math.inf`.
  `scenario_from_dict(scenario_to_dict(s)) == s`.

The pieces: ``world.spec`` (the frozen dataclasses and their checks), ``world.spec_base`` (the
error and the shared checks), ``world.strict`` (the strict builder and its inverse),
``world.overrides`` (``--set`` paths); this module loads, exports and re-exports them all.
"""

from __future__ import annotations

import difflib
import re
import tomllib
from collections.abc import Mapping, Sequence
from importlib import resources
from pathlib import Path
from typing import Any

from comms.loss import JITTER_DISTS, LinkSpec
from comms.loss import MODELS as LINK_MODELS
from world.kidnap import EkfSpec, EventSpec
from world.overrides import apply_overrides, assignment, parse_path, path_text
from world.sensors import SensorNoise
from world.spec import (
    ANY_AGENT,
    DEFAULT_PLANNER,
    LOCALIZATIONS,
    MAPS,
    SHAPES,
    TOPICS,
    AgentDefaults,
    AgentSpec,
    CommsSpec,
    LinkOverride,
    MoverSpec,
    ObstacleSpec,
    PerturbSpec,
    Scenario,
    SensorSpec,
    TopicSpec,
    WorldSpec,
)
from world.spec_base import FrozenMap, ScenarioError
from world.strict import build, plain

__all__ = [
    "ANY_AGENT",
    "DEFAULT_PLANNER",
    "JITTER_DISTS",
    "LINK_MODELS",
    "LOCALIZATIONS",
    "MAPS",
    "SHAPES",
    "TOPICS",
    "AgentDefaults",
    "AgentSpec",
    "CommsSpec",
    "EkfSpec",
    "EventSpec",
    "FrozenMap",
    "LinkOverride",
    "LinkSpec",
    "MoverSpec",
    "ObstacleSpec",
    "PerturbSpec",
    "Scenario",
    "ScenarioError",
    "SensorNoise",
    "SensorSpec",
    "TopicSpec",
    "WorldSpec",
    "agent_config",
    "apply_overrides",
    "build",
    "builtin_description",
    "builtin_names",
    "builtin_text",
    "load_scenario",
    "parse_toml",
    "scenario_from_dict",
    "scenario_to_dict",
]

# ---------------------------------------------------------------------------------------- loading


def parse_toml(text: str, file: str) -> dict[str, Any]:
    """tomllib.loads with a one-line ScenarioError naming the file and the line."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        message = str(exc)
        m = re.search(r"\s*\(at (line \d+, column \d+|end of document)\)", message)
        where = m.group(1) if m else "somewhere"
        what = message[: m.start()] if m else message
        raise ScenarioError(file, where, f"invalid TOML: {what}", "fix the syntax there") from None


def scenario_from_dict(data: Mapping[str, Any], file: str = "<dict>") -> Scenario:
    """Build a Scenario from a TOML-shaped tree (a parsed file, or `scenario_to_dict` output)."""
    return build(Scenario, data, "", file)


def _is_path(source: str | Path) -> bool:
    text = str(source)
    return (
        isinstance(source, Path)
        or text.endswith(".toml")
        or "/" in text
        or "\\" in text
        or Path(text).is_file()
    )


def load_scenario(source: str | Path, overrides: Sequence[str] = ()) -> Scenario:
    """Load a scenario from a .toml path or a built-in name, then apply `--set` overrides."""
    if _is_path(source):
        file = str(source)
        try:
            text = Path(source).read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            raise ScenarioError(file, "", f"cannot read: {exc}", "check the path") from None
    else:
        file = f"{source}.toml"
        text = builtin_text(str(source))
    raw = apply_overrides(parse_toml(text, file), overrides, file)
    try:
        scenario = scenario_from_dict(raw, file)
    except ScenarioError as exc:
        for text_ in overrides:
            parts = parse_path(pair[0]) if (pair := assignment(text_)) else None
            set_path = path_text(parts) if parts else ""
            if set_path and (
                exc.path == set_path
                or exc.path.startswith((set_path + ".", set_path + "["))
                or set_path.startswith((exc.path + ".", exc.path + "["))
            ):
                raise ScenarioError(file, f"{exc.path} (from --set {text_})", exc.problem, exc.fix) from None
        raise
    if not scenario.perturb.active:
        return scenario
    from world.perturb import perturbed

    return perturbed(scenario, file)


def _builtin_dir() -> Any:
    return resources.files("world.scenarios")


def builtin_names() -> list[str]:
    """Names of the built-in scenarios (files world/scenarios/<name>.toml)."""
    return sorted(p.name.removesuffix(".toml") for p in _builtin_dir().iterdir() if p.name.endswith(".toml"))


def builtin_text(name: str) -> str:
    """The TOML text of a built-in scenario."""
    names = builtin_names()
    if name not in names:
        close = difflib.get_close_matches(name, names, n=3, cutoff=0.5)
        hint = (
            f"did you mean {' or '.join(repr(c) for c in close)}?"
            if close
            else f"built-ins: {', '.join(names)}"
            if names
            else "no built-in scenarios are installed"
        )
        raise ScenarioError(name, "", "not a built-in scenario or a .toml file", hint)
    return (_builtin_dir() / f"{name}.toml").read_text(encoding="utf-8")


def builtin_description(name: str) -> str:
    """The `description` line of a built-in scenario ("" if it has none)."""
    description = parse_toml(builtin_text(name), f"{name}.toml").get("description", "")
    return " ".join(str(description).split())


# --------------------------------------------------------------------------------------- exporting


def scenario_to_dict(s: Scenario) -> dict[str, Any]:
    """The scenario as a plain TOML-shaped tree (JSON/msgpack-able; inf as None, None kept)."""
    return plain(s)


def agent_config(s: Scenario, agent_id: str) -> dict[str, Any]:
    """What one agent process needs: its resolved spec, the clock, its peers and the links it hears
    each peer through (`receive[peer][topic]`, a LinkSpec dict), plus the publish rates."""
    agent = s.agent(agent_id)
    peers = [a.id for a in s.agents if a.id != agent_id]
    return {
        "scenario": s.name,
        "seed": s.seed,
        "dt": s.world.dt,  # [s]
        "duration": s.duration,  # [s]
        "agent": plain(agent),
        "peers": peers,
        "rates": {"pose": s.comms.pose.rate, "obstacle": s.comms.obstacle.rate},  # [Hz]
        "receive": {
            peer: {topic: plain(s.comms.link_for(peer, agent_id, topic)) for topic in ("pose", "obstacle")}
            for peer in peers
        },
    }
