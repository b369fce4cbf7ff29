"""What the scenario specs (``world.spec``) share: the one-line error, the field checks, FrozenMap.

Every problem is one `ScenarioError` line, `<file>: <key.path>: <what is wrong>; <fix>`. A spec's
own check raises `FieldError` (``comms.errors``) with the key relative to its table; the builder
(``world.strict``) joins that key to the table's path.
"""

from __future__ import annotations

import difflib
from collections.abc import Iterator, Mapping, Sequence

from comms.errors import FieldError

__all__ = ["FieldError", "FrozenMap", "ScenarioError", "check", "check_choice", "key_path", "suggest"]


class ScenarioError(ValueError):
    """One line: `<file>: <key.path>: <what is wrong>; <fix>`."""

    def __init__(self, file: str, path: str, problem: str, fix: str = "") -> None:
        self.file = file
        self.path = path
        self.problem = problem
        self.fix = fix
        parts = [p for p in (file, path, problem) if p]
        text = ": ".join(parts) + (f"; {fix}" if fix else "")
        super().__init__(" ".join(text.split()))  # never more than one line

    def __reduce__(self) -> tuple[type, tuple[str, str, str, str]]:  # picklable across processes
        return (type(self), (self.file, self.path, self.problem, self.fix))

    @classmethod
    def at(cls, file: str, path: str, exc: FieldError) -> ScenarioError:
        """`exc`, raised by the checks of the table at `path`, with its key joined to the path; a
        check of a class outside the scenario specs (``LinkSpec``) that gives no fix points at it."""
        fix = exc.fix or (f"see {exc.owner.__module__}.{exc.owner.__qualname__}" if exc.owner else "")
        return cls(file, key_path(path, exc.key), exc.problem, fix)


def key_path(path: str, key: str | int) -> str:
    """`agents` + 1 -> `agents[1]`; `agents[1]` + `goal` -> `agents[1].goal`."""
    if isinstance(key, int):
        return f"{path}[{key}]"
    if not path or not key:
        return path or key
    return path + key if key.startswith("[") else f"{path}.{key}"


def suggest(word: str, options: Sequence[str], what: str = "valid keys") -> str:
    """The fix for an unknown `word`: the closest of `options`, else the list of them."""
    close = difflib.get_close_matches(word, list(options), n=1, cutoff=0.6)
    if close:
        return f"did you mean {close[0]!r}?"
    return f"{what}: {', '.join(options)}" if options else f"there are no {what}"


def check_choice(key: str, value: str, options: Sequence[str]) -> None:
    """FieldError at `key` unless `value` is one of `options`."""
    if value not in options:
        raise FieldError(key, f"unknown value {value!r}", suggest(value, options, "valid values"))


def check(ok: bool, key: str, problem: str, fix: str) -> None:
    """FieldError at `key` unless `ok`."""
    if not ok:
        raise FieldError(key, problem, fix)


class FrozenMap(Mapping[str, object]):
    """An immutable, hashable dict of TOML primitives (planner and controller parameters)."""

    __slots__ = ("_data",)

    def __init__(self, data: Mapping[str, object] | None = None) -> None:
        self._data = dict(data or {})

    def __getitem__(self, key: str) -> object:
        return self._data[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self._data)

    def __len__(self) -> int:
        return len(self._data)

    def __hash__(self) -> int:
        return hash(frozenset(self._data.items()))

    def __repr__(self) -> str:
        return f"FrozenMap({self._data!r})"
