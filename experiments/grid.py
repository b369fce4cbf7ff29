"""A sweep's grid: ``--set KEY=V1,V2,...`` axes, their cartesian product, and the jobs (point × seed).

Values stay TOML texts as given (``0.5``, ``[5,3]``, ``{ loss = 0.1 }``, ``"a,b"``), split on
commas outside brackets, braces and quotes; every point is validated by the sweep before anything
runs.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass

from world.overrides import assignment, parse_value
from world.scenario import ScenarioError


@dataclass(frozen=True)
class Axis:
    key: str  # dotted scenario path, as given
    values: tuple[str, ...]  # TOML value texts, as given

    def numeric(self) -> list[float] | None:
        """The values as numbers when all of them are (for a numeric plot axis)."""
        out = []
        for v in self.values:
            x = parse_value(v)
            if isinstance(x, bool) or not isinstance(x, int | float):
                return None
            out.append(float(x))
        return out


@dataclass(frozen=True)
class Point:
    id: str  # p00, p01, ... in grid order
    values: tuple[str, ...]  # one per axis

    def overrides(self, axes: Sequence[Axis]) -> tuple[str, ...]:
        return tuple(f"{a.key}={v}" for a, v in zip(axes, self.values, strict=True))


@dataclass(frozen=True)
class Job:
    point: Point
    seed: int

    @property
    def name(self) -> str:
        return f"{self.point.id}-s{self.seed}"


def split_values(text: str) -> list[str]:
    """Split on commas outside brackets, braces and quotes: ``0,[5,3],"a,b"`` -> 3 values."""
    values, depth, quote, start, i = [], 0, "", 0, 0
    while i < len(text):
        c = text[i]
        if quote:
            if c == "\\" and quote == '"':
                i += 1
            elif c == quote:
                quote = ""
        elif c in "\"'":
            quote = c
        elif c in "[{":
            depth += 1
        elif c in "]}":
            depth -= 1
            if depth < 0:
                raise ValueError(f"unbalanced {c!r} at character {i + 1}")
        elif c == "," and depth == 0:
            values.append(text[start:i].strip())
            start = i + 1
        i += 1
    if quote or depth:
        raise ValueError("unclosed " + (f"quote {quote}" if quote else "bracket"))
    values.append(text[start:].strip())
    if any(not v for v in values):
        raise ValueError("empty value in the list")
    return values


def parse_axes(sets: Sequence[str], file: str) -> list[Axis]:
    """``KEY=V1,V2,...`` texts -> axes; ScenarioError (one line) for malformed ones."""
    axes: list[Axis] = []
    for text in sets:
        where = f"--set {text}"
        pair = assignment(text)
        if pair is None:
            raise ScenarioError(file, where, "expected KEY=V1,V2,...", "e.g. --set comms.pose.loss=0,0.5")
        key, rest = pair
        if key == "seed":
            raise ScenarioError(file, where, "seeds are swept by --seeds", "use --seeds N --seed-base S")
        if any(a.key == key for a in axes):
            raise ScenarioError(file, where, "key given twice", "list all its values in one --set")
        try:
            values = split_values(rest)
        except ValueError as e:
            raise ScenarioError(file, where, str(e), "separate values by commas, e.g. [1,2],[3,4]") from None
        if len(set(values)) != len(values):
            raise ScenarioError(file, where, "a value is repeated", "list each value once")
        axes.append(Axis(key, tuple(values)))
    return axes


def expand(axes: Sequence[Axis]) -> list[Point]:
    """The cartesian product of the axes' values, the last axis varying fastest."""
    combos = list(itertools.product(*(a.values for a in axes)))
    width = max(2, len(str(len(combos) - 1)))
    return [Point(f"p{i:0{width}d}", tuple(c)) for i, c in enumerate(combos)]


def jobs(points: Sequence[Point], seeds: int, seed_base: int) -> list[Job]:
    """Seed-major order, so an early stop still covers every point."""
    return [Job(p, s) for s in range(seed_base, seed_base + seeds) for p in points]
