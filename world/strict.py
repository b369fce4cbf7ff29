"""The strict builder: a TOML-shaped tree to the frozen specs of ``world.spec``, and back.

`build` walks a dataclass's fields with their type hints and refuses, in one `ScenarioError` line
with the key path, every unknown key (with a did-you-mean), missing key, value of the wrong type
and non-finite number; then the dataclass's own checks run, their `FieldError`s placed at the
same path. `plain` is the inverse: ``build(Scenario, plain(s), "", file) == s``.

Why not a conversion library: ``msgspec.convert`` (0.23) ignores unknown keys of a dataclass (only a
``msgspec.Struct`` can forbid them) and reports every failure as a text ``... - at `$.world.dt```,
so the key path and the did-you-mean would have to be parsed back out of its message, and it accepts
``inf``. pydantic 2.14 (``TypeAdapter`` on these dataclasses) was built in full: it met the error
contract (every bad-input test, and the same line as this walk for 20,000 single-key mutations of
the built-ins) but was not smaller: 296 lines of code (no comments, docstrings or blank lines) to
284. Its config cannot be given to a dataclass's adapter and its strict mode refuses a dict for a
dataclass and a list for a tuple, so its core schema had to be rewritten (int, float, str and bool
strict, unknown keys refused, ``None`` and ``inf`` for the fields whose default is ``inf``,
parameter tables to FrozenMap, an override's partial link); its errors name fields, not TOML keys,
have no did-you-mean, list an unknown key after the other errors and show a short array as a missing
element, so a resolver from its ``loc`` to the type hint and a translator took the walk's place; and
the TOML shapes (the agent merge, the flat link tables, ``from``) still needed steps of their own.
It also cost every process that loads a scenario about 150 ms (its import, 50 to 200 ms, and the
schema build, about 60 ms), against warm loads of the built-ins about twice as fast.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from comms.loss import JITTER_DISTS, LinkSpec
from comms.loss import MODELS as LINK_MODELS
from world.spec import AgentDefaults, AgentSpec, LinkOverride, Scenario, TopicSpec
from world.spec_base import FieldError, FrozenMap, ScenarioError, key_path, suggest

# dataclass field -> TOML key where they differ
_TOML_KEYS: Mapping[tuple[type, str], str] = {(LinkOverride, "from_"): "from"}


def toml_key(cls: type, name: str) -> str:
    return _TOML_KEYS.get((cls, name), name)


def type_name(value: object) -> str:
    names = {
        bool: "boolean",
        int: "integer",
        float: "float",
        str: "string",
        list: "array",
        tuple: "array",
        dict: "table",
    }
    kind = names.get(type(value), "table" if isinstance(value, Mapping) else type(value).__name__)
    text = ("true" if value else "false") if isinstance(value, bool) else repr(value)
    if len(text) > 40:
        text = text[:37] + "..."
    return f"{kind} {text}"


def _expected(tp: Any) -> str:
    """How a type hint reads in an error message."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if tp is float:
        return "a number"
    if tp is int:
        return "an integer"
    if tp is str:
        return "a string"
    if tp is bool:
        return "true or false"
    if origin in (types.UnionType, typing.Union):
        return " or ".join(_expected(a) for a in args if a is not type(None))
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            if dataclasses.is_dataclass(args[0]):
                return "an array of tables"
            return f"an array of {_expected(args[0]).removeprefix('a ').removeprefix('an ')}s"
        if all(a is float for a in args):
            return f"an array of {len(args)} numbers"
        return f"an array of {len(args)} values"
    if origin is Mapping or dataclasses.is_dataclass(tp):
        return "a table"
    return str(tp)


def _type_error(file: str, path: str, tp: Any, value: object) -> ScenarioError:
    return ScenarioError(
        file, path, f"expected {_expected(tp)}, got {type_name(value)}", f"write e.g. {_sample(tp)}"
    )


def _sample(tp: Any) -> str:
    """A TOML literal of type hint `tp`, for the fix part of a message."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    samples = {float: "1.0", int: "1", str: '"name"', bool: "true"}
    if tp in samples:
        return samples[tp]
    if origin in (types.UnionType, typing.Union):
        return _sample(next(a for a in args if a is not type(None)))
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            if dataclasses.is_dataclass(args[0]):
                return "[{ key = value }, ...] or [[tables]]"
            return f"[{_sample(args[0])}, {_sample(args[0])}]"
        return "[" + ", ".join(_sample(a) for a in args) + "]"
    return "{ key = value, ... }"


_NO_DEFAULT = dataclasses.MISSING


def _convert(tp: Any, value: Any, path: str, file: str, default: Any = _NO_DEFAULT) -> Any:
    """Check `value` (from TOML or a plain dict) against the type hint `tp`; return the typed value."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if tp is float:
        if value is None and default == math.inf:  # scenario_to_dict writes inf as None
            return math.inf
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise _type_error(file, path, tp, value)
        try:
            number = float(value)
        except OverflowError:
            raise ScenarioError(file, path, "number too large", "use a smaller number") from None
        if math.isnan(number) or (math.isinf(number) and not (default == math.inf and number > 0)):
            raise ScenarioError(file, path, f"{number} is not finite", "use a finite number")
        return number
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise _type_error(file, path, tp, value)
        return value
    if tp is str or tp is bool:
        if not isinstance(value, tp):
            raise _type_error(file, path, tp, value)
        return value
    if origin in (types.UnionType, typing.Union):
        if value is None and type(None) in args:
            return None
        rest = [a for a in args if a is not type(None)]
        if len(rest) != 1:
            raise TypeError(f"unsupported union {tp}")
        return _convert(rest[0], value, path, file)
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise _type_error(file, path, tp, value)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(args[0], v, key_path(path, i), file) for i, v in enumerate(value))
        if len(value) != len(args):
            raise ScenarioError(
                file,
                path,
                f"expected {_expected(tp)}, got {len(value)} value(s)",
                f"write e.g. {_sample(tp)}",
            )
        return tuple(
            _convert(a, v, key_path(path, i), file) for i, (a, v) in enumerate(zip(args, value, strict=True))
        )
    if origin is Mapping:
        if not isinstance(value, Mapping):
            raise _type_error(file, path, tp, value)
        return FrozenMap(
            {_key(k, path, file): _primitive(v, key_path(path, k), file) for k, v in value.items()}
        )
    if isinstance(tp, type) and dataclasses.is_dataclass(tp):
        if isinstance(value, tp):
            return value
        if not isinstance(value, Mapping):
            raise _type_error(file, path, tp, value)
        return build(tp, value, path, file)
    raise TypeError(f"unsupported type hint {tp}")


def _key(key: object, path: str, file: str) -> str:
    if not isinstance(key, str):
        raise ScenarioError(file, path, f"key {key!r} is not a string", "use string keys")
    return key


def _primitive(value: Any, path: str, file: str) -> object:
    """A parameter value: string, integer, finite float, boolean, or an array of those."""
    if isinstance(value, bool | int | str):
        return value
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ScenarioError(file, path, f"{value} is not finite", "use a finite number")
        return value
    if isinstance(value, list | tuple):
        return tuple(_primitive(v, key_path(path, i), file) for i, v in enumerate(value))
    raise ScenarioError(
        file,
        path,
        f"expected a number, string, boolean or array, got {type_name(value)}",
        "parameters are plain values",
    )


def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _check_keys(data: Mapping[str, Any], valid: Sequence[str], path: str, file: str) -> None:
    for key in data:
        name = _key(key, path, file)
        if name not in valid:
            raise ScenarioError(file, key_path(path, name), "unknown key", suggest(name, valid))


def _fields(cls: type, data: Mapping[str, Any], path: str, file: str) -> dict[str, Any]:
    """Typed constructor arguments of dataclass `cls` from the table `data`, refusing unknown keys
    and reporting missing required ones."""
    hints = _hints(cls)
    fields = [f for f in dataclasses.fields(cls) if f.init]
    keys = [toml_key(cls, f.name) for f in fields]
    _check_keys(data, keys, path, file)
    kwargs: dict[str, Any] = {}
    for f, key in zip(fields, keys, strict=True):
        if key in data:
            kwargs[f.name] = _convert(hints[f.name], data[key], key_path(path, key), file, f.default)
        elif f.default is _NO_DEFAULT and f.default_factory is _NO_DEFAULT:
            raise ScenarioError(
                file, key_path(path, key), "missing required key", f"add {key} = {_sample(hints[f.name])}"
            )
    return kwargs


def _construct(cls: type, kwargs: Mapping[str, Any], path: str, file: str) -> Any:
    """`cls(**kwargs)`, with its checks' errors carrying the key path."""
    try:
        return cls(**kwargs)
    except FieldError as exc:
        raise ScenarioError.at(file, path, exc) from None
    except ValueError as exc:  # a check that raises no FieldError (world.kidnap's): at the table
        raise ScenarioError(file, path, str(exc).removeprefix(f"{cls.__name__}.")) from None


def build(cls: type, data: Mapping[str, Any], path: str, file: str) -> Any:
    """Build dataclass `cls` strictly from the table `data` found at key `path` in `file`.

    Walks the fields with their type hints: float (int or float, not bool), int, str, bool,
    `X | None`, tuple[X, ...] and fixed-length tuples (from arrays), nested dataclasses (tables),
    tuple[Dataclass, ...] (arrays of tables), Mapping[str, object] (a FrozenMap of primitives).
    """
    if not isinstance(data, Mapping):
        raise _type_error(file, path, cls, data)
    special = _BUILDERS.get(cls)
    if special is not None:
        return special(data, path, file)
    return _construct(cls, _fields(cls, data, path, file), path, file)


def _link_fields(data: Mapping[str, Any], path: str, file: str) -> dict[str, Any]:
    """The LinkSpec fields present in the flat table `data`, typed (LinkSpec checks the values)."""
    hints = _hints(LinkSpec)
    kwargs = {
        f.name: _convert(hints[f.name], data[f.name], key_path(path, f.name), file, f.default)
        for f in dataclasses.fields(LinkSpec)
        if f.name in data
    }
    for name, options in (("model", LINK_MODELS), ("jitter_dist", JITTER_DISTS)):
        if name in kwargs and kwargs[name] not in options:  # before LinkSpec, for the did-you-mean
            raise ScenarioError(
                file,
                key_path(path, name),
                f"unknown value {kwargs[name]!r}",
                suggest(kwargs[name], options, "valid values"),
            )
    return kwargs


_LINK_KEYS = tuple(f.name for f in dataclasses.fields(LinkSpec))


def _build_topic(data: Mapping[str, Any], path: str, file: str) -> TopicSpec:
    if "link" in data:  # "link" is the dataclass field, not a TOML key: the table is flat
        raise ScenarioError(
            file, key_path(path, "link"), "unknown key", f"write the link fields in {path} itself"
        )
    _check_keys(data, ["rate", *_LINK_KEYS], path, file)  # not "link": the table is flat
    kwargs = _fields(TopicSpec, {k: v for k, v in data.items() if k not in _LINK_KEYS}, path, file)
    kwargs["link"] = _construct(LinkSpec, _link_fields(data, path, file), path, file)
    return _construct(TopicSpec, kwargs, path, file)


def _build_override(data: Mapping[str, Any], path: str, file: str) -> LinkOverride:
    own = ("from", "to", "topic")
    _check_keys(data, [*own, *_LINK_KEYS], path, file)
    kwargs = _fields(LinkOverride, {k: v for k, v in data.items() if k in own}, path, file)
    kwargs["link"] = FrozenMap(_link_fields(data, path, file))
    return _construct(LinkOverride, kwargs, path, file)


_ROBOT_KEYS = tuple(f.name for f in dataclasses.fields(AgentDefaults))
_MERGED_TABLES = ("planner", "controller", "sensor", "noise", "ekf")


def plain(value: Any) -> Any:
    """Dataclasses, FrozenMaps and tuples as plain dicts and lists; math.inf as None."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        if isinstance(value, TopicSpec):
            return {"rate": value.rate, **plain(value.link)}
        if isinstance(value, LinkOverride):
            return {"from": value.from_, "to": value.to, "topic": value.topic, **plain(value.link)}
        return {
            toml_key(type(value), f.name): plain(getattr(value, f.name)) for f in dataclasses.fields(value)
        }
    if isinstance(value, Mapping):
        return {k: plain(v) for k, v in value.items()}
    if isinstance(value, tuple | list):
        return [plain(v) for v in value]
    if isinstance(value, float) and math.isinf(value):
        return None
    return value


def _merge(base: AgentDefaults, data: Mapping[str, Any]) -> dict[str, Any]:
    """The robot fields of `base`, overridden by the table `data` key by key (tables merged too)."""
    merged: dict[str, Any] = {name: getattr(base, name) for name in _ROBOT_KEYS}
    for key, value in data.items():
        old = merged.get(key)
        if key in _MERGED_TABLES and isinstance(value, Mapping):
            inherited = plain(old)
            if key == "planner" and value.get("name", inherited.get("name")) != inherited.get("name"):
                inherited = {}  # another planner: its parameters are not this one's
            merged[key] = {**inherited, **value}
        else:
            merged[key] = value
    return merged


def _build_defaults(data: Mapping[str, Any], path: str, file: str) -> AgentDefaults:
    return _construct(
        AgentDefaults, _fields(AgentDefaults, _merge(AgentDefaults(), data), path, file), path, file
    )


def _build_agent(data: Any, defaults: AgentDefaults, path: str, file: str) -> AgentSpec:
    if not isinstance(data, Mapping):
        raise _type_error(file, path, AgentSpec, data)
    table = dict(data)
    goal = table.get("goal")
    if isinstance(goal, list | tuple) and len(goal) == 3:
        if "goal_heading" in table:
            raise ScenarioError(
                file,
                key_path(path, "goal_heading"),
                "given twice",
                "give the heading either as goal[2] or as goal_heading",
            )
        table["goal"], table["goal_heading"] = list(goal[:2]), goal[2]
    elif isinstance(goal, list | tuple) and len(goal) != 2:
        raise ScenarioError(
            file,
            key_path(path, "goal"),
            f"expected 2 or 3 numbers, got {len(goal)}",
            "write goal = [x, y] or [x, y, heading]",
        )
    merged = {
        **_merge(defaults, {k: v for k, v in table.items() if k in _ROBOT_KEYS}),
        **{k: v for k, v in table.items() if k not in _ROBOT_KEYS},
    }
    return _construct(AgentSpec, _fields(AgentSpec, merged, path, file), path, file)


def _build_scenario(data: Mapping[str, Any], path: str, file: str) -> Scenario:
    rest = {k: v for k, v in data.items() if k != "agents"}
    kwargs = _fields(Scenario, {**rest, "agents": []}, path, file)  # agents need the defaults first
    defaults = kwargs.get("agent_defaults", AgentDefaults())
    agents = data.get("agents", [])
    if not isinstance(agents, list | tuple):
        raise _type_error(file, key_path(path, "agents"), tuple[AgentSpec, ...], agents)
    kwargs["agents"] = tuple(
        _build_agent(a, defaults, key_path(key_path(path, "agents"), i), file) for i, a in enumerate(agents)
    )
    return _construct(Scenario, kwargs, path, file)


_BUILDERS: Mapping[type, Callable[[Mapping[str, Any], str, str], Any]] = types.MappingProxyType(
    {
        TopicSpec: _build_topic,
        LinkOverride: _build_override,
        AgentDefaults: _build_defaults,
        Scenario: _build_scenario,
    }
)
