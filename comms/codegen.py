"""Decoders generated per message class, each as one function (as ``dataclasses`` generates
``__init__``), for the common case of a well-formed message; ``comms.messages`` decides what
each field's check is and takes every other case down its general path.

- ``dict_decoder``: from an unpacked msgpack map with exactly the class's fields;
- ``wire_decoder``: from msgpack bytes (or a ``msgspec.Raw``), by a msgspec struct.

Both return None where the general path must decide, never a message it would not give.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, Literal

import msgspec

INLINE = ("int", "float", "str", "bool", "bytes")  # the field types checked inline, by name
Field = tuple[str, str | Callable[[Any, str], Any]]  # a name, and its type's name or its check


def _build(
    cls: type, names: Sequence[str], head: list[str], body: list[str], env: dict[str, Any], what: str
) -> Callable[[Any], Any]:
    """Compile ``def decode(<head>)``: ``body`` leaves each field in ``v0, v1, ...``, and the
    message is made from them. A slots class without ``__post_init__`` is filled through its
    slots (``__init__`` would set the same fields, at a call per field through ``object``)."""
    env.update(_cls=cls, _new=object.__new__)
    if "__slots__" in cls.__dict__ and not hasattr(cls, "__post_init__"):
        body.append("o = _new(_cls)")
        for i, name in enumerate(names):
            env[f"_s{i}"] = getattr(cls, name).__set__  # the slot's descriptor
            body.append(f"_s{i}(o, v{i})")
        body.append("return o")
    else:
        body.append(f"return _cls({', '.join(f'v{i}' for i in range(len(names)))})")
    src = f"def decode({', '.join(head)}):\n" + "".join(f"    {line}\n" for line in body)
    exec(compile(src, f"<comms.codegen {what} of {cls.__name__}>", "exec"), env)
    decode: Callable[[Any], Any] = env["decode"]
    return decode


def dict_decoder(cls: type, fields: Sequence[Field]) -> Callable[[Any], Any]:
    """The decoder of a map with exactly ``cls``'s fields: each (name, its type's name in
    ``INLINE``, or its check, called as ``check(value, name)``). None as soon as an inline field
    is not of its type, or a float is not finite; an int is taken for a float, as a float."""
    env: dict[str, Any] = {}
    body = []
    for i, (name, kind) in enumerate(fields):
        v = f"v{i}"
        body.append(f"{v} = b[{name!r}]")
        if kind == "float":  # v - v is 0.0 for every finite float, NaN otherwise
            body.append(f"if type({v}) is not float:")
            body.append(f"    if type({v}) is not int: return None")
            body.append(f"    {v} = float({v})")
            body.append(f"elif {v} - {v} != 0.0: return None")
        elif kind in INLINE:
            body.append(f"if type({v}) is not {kind}: return None")
        else:
            env[f"_c{i}"] = kind
            body.append(f"{v} = _c{i}({v}, {name!r})")
    return _build(cls, [n for n, _ in fields], ["b"], body, env, "map decoder")


def wire_decoder(cls: Any, fields: Sequence[tuple[str, type]]) -> Callable[[Any], Any]:
    """The decoder of one msgpack map of ``cls`` (its ``kind`` and ``version``, then exactly
    ``fields``: each a required str, int, float or bytes) by a msgspec struct. msgspec is as
    strict on those as ``comms.messages`` is (no bool for an int, no float for an int or a str,
    no str for bytes, no unknown or missing field, the last of repeated keys) but lets NaN and
    infinity through: those are None here too."""
    tags: list[tuple[str, Any]] = [("kind", Literal[cls.KIND]), ("version", Literal[cls.VERSION])]
    wire = msgspec.defstruct(f"_{cls.__name__}Wire", [*tags, *fields], forbid_unknown_fields=True)
    env: dict[str, Any] = {"_dec": msgspec.msgpack.Decoder(wire).decode, "_err": msgspec.MsgspecError}
    body = ["try:", "    w = _dec(raw)", "except _err:", "    return None"]
    for i, (name, t) in enumerate(fields):
        body.append(f"v{i} = w.{name}")
        if t is float:
            body.append(f"if v{i} - v{i} != 0.0: return None")
    return _build(cls, [n for n, _ in fields], ["raw"], body, env, "wire decoder")
