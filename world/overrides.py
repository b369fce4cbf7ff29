"""``--set KEY=VALUE`` overrides on the raw TOML tree, checked against the scenario schema.

Also the one parser of ``KEY=VALUE`` texts (`assignment`, `parse_value`) that the sweep's grid
(``experiments.grid``, ``--set KEY=V1,V2,...``) uses too.
"""

from __future__ import annotations

import copy
import dataclasses
import re
import tomllib
import types
import typing
from collections.abc import Mapping, Sequence
from typing import Any

from comms.loss import LinkSpec
from world.spec import AgentSpec, LinkOverride, Scenario, TopicSpec
from world.spec_base import ScenarioError, key_path, suggest
from world.strict import toml_key, type_name


def assignment(text: str) -> tuple[str, str] | None:
    """``" key = value "`` -> ``("key", "value")``, both stripped; None without a key or an ``=``."""
    key, sep, value = text.partition("=")
    key = key.strip()
    return (key, value.strip()) if sep and key else None


def parse_value(text: str) -> Any:
    """A value given on the command line: the TOML value it spells, else the text as a string."""
    try:
        parsed = tomllib.loads("v = " + text)
    except tomllib.TOMLDecodeError:
        return text
    return parsed["v"] if list(parsed) == ["v"] else text


_SEGMENT = re.compile(r"\[(\d+)\]|(^|\.)([A-Za-z0-9_-]+)")


def parse_path(text: str) -> list[str | int] | None:
    """`agents[0].goal` or `agents.0.goal` -> ["agents", 0, "goal"]; None if malformed."""
    parts: list[str | int] = []
    pos = 0
    while pos < len(text):
        m = _SEGMENT.match(text, pos)
        if m is None:
            return None
        index, _, name = m.groups()
        parts.append(int(index) if index is not None else int(name) if name.isdigit() and parts else name)
        pos = m.end()
    return parts if parts and isinstance(parts[0], str) else None


def path_text(parts: Sequence[str | int]) -> str:
    text = ""
    for part in parts:
        text = key_path(text, part)
    return text


def _schema(tp: Any) -> tuple[str, Any]:
    """How the level below a node of type hint `tp` is addressed: ("table", {key: hint}),
    ("free", None) for parameter tables, ("array", element hint or list of hints), ("leaf", None)."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin in (types.UnionType, typing.Union):
        return _schema(next(a for a in args if a is not type(None)))
    if origin is Mapping:
        return "free", None
    if origin is tuple:
        return "array", (args[0] if len(args) == 2 and args[1] is Ellipsis else list(args))
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        hints = typing.get_type_hints(tp)
        keys = {toml_key(tp, f.name): hints[f.name] for f in dataclasses.fields(tp)}
        if tp in (TopicSpec, LinkOverride):
            keys.pop("link")
            keys.update(typing.get_type_hints(LinkSpec))
        if tp is AgentSpec:
            keys["goal"] = tuple[float, ...]  # an [[agents]] table's goal may hold a third value, the heading
        return "table", keys
    return "leaf", None


def apply_overrides(raw: Mapping[str, Any], overrides: Sequence[str], file: str) -> dict[str, Any]:
    """A copy of the raw TOML tree with each `KEY=VALUE` applied (VALUE parsed as a TOML value,
    else taken as a string). Paths are checked against the scenario schema; new keys may be created
    inside planner and controller tables only. The result still goes through `build`."""
    tree: dict[str, Any] = copy.deepcopy(dict(raw))
    for text in overrides:
        pair = assignment(text)
        if pair is None:
            raise ScenarioError(file, f"--set {text}", "expected KEY=VALUE", "e.g. --set world.dt=0.05")
        key, value_text = pair
        parts = parse_path(key)
        if parts is None:
            raise ScenarioError(
                file, f"--set {key}", "malformed key path", "write it like agents[0].goal or comms.pose.loss"
            )
        _set(tree, parts, parse_value(value_text), file)
    return tree


def _set(tree: dict[str, Any], parts: list[str | int], value: Any, file: str) -> None:
    node: Any = tree
    tp: Any = Scenario
    for depth, part in enumerate(parts):
        here = "--set " + path_text(parts[: depth + 1])
        kind, spec = _schema(tp)
        last = depth == len(parts) - 1
        if kind == "array":
            if not isinstance(part, int):
                raise ScenarioError(file, here, "expected an index", f"write {path_text(parts[:depth])}[0]")
            size = len(node) if isinstance(node, list) else 0
            if part >= size:
                raise ScenarioError(
                    file,
                    here,
                    f"index out of range ({size} element(s))",
                    f"use an index below {size}" if size else "the array is empty",
                )
            tp = spec[part] if isinstance(spec, list) else spec
        elif kind in ("table", "free"):
            if isinstance(part, int):
                raise ScenarioError(file, here, "not an array", "use a key name, not an index")
            if kind == "table" and part not in spec:
                raise ScenarioError(file, here, "unknown key", suggest(part, list(spec)))
            tp = spec[part] if kind == "table" else object
            if not isinstance(node, dict):
                raise ScenarioError(file, here, f"cannot set inside {type_name(node)}", "set the whole value")
        else:
            raise ScenarioError(
                file, here, f"{path_text(parts[:depth])} is a single value", "set it directly"
            )
        if last:
            node[part] = value
        elif isinstance(node, dict):
            if part not in node:
                node[part] = {}
            node = node[part]
        else:
            node = node[part]
