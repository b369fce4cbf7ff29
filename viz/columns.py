"""Columnar logging helpers and tolerant readers of the free-form telemetry values.

Rerun's Python logging costs 100-300 µs per call here, whatever the call holds, so the painters
never log per message: each entity gets one ``send_columns`` call per pass, holding every tick that
arrived since the previous pass (``partition`` splits the instances into per-tick rows).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import Any, TypeGuard

import numpy as np
import numpy.typing as npt
import rerun as rr


def index(ticks: npt.ArrayLike, times: npt.ArrayLike) -> list[rr.TimeColumn]:
    """The two timelines of every temporal row: ``tick`` and ``sim_time`` [s]."""
    return [
        rr.TimeColumn("tick", sequence=np.asarray(ticks, dtype=np.int64)),
        rr.TimeColumn("sim_time", duration=np.asarray(times, dtype=np.float64)),
    ]


def scalars(
    rec: rr.RecordingStream, path: str, ticks: npt.ArrayLike, times: npt.ArrayLike, values: npt.ArrayLike
) -> None:
    rec.send_columns(
        path, index(ticks, times), rr.Scalars.columns(scalars=np.asarray(values, dtype=np.float64))
    )


def xy(points: Iterable[Sequence[float]]) -> np.ndarray:
    """(N, 2) float64 from any sequence of points (extra coordinates dropped)."""
    return np.asarray([p[:2] for p in points], dtype=np.float64).reshape(-1, 2)


def num(v: Any) -> float:
    """A finite-or-nan float from a telemetry value (bools and non-numbers are nan)."""
    return float(v) if isinstance(v, int | float) and not isinstance(v, bool) else math.nan


def is_int(v: Any) -> TypeGuard[int]:
    return isinstance(v, int) and not isinstance(v, bool)


def count(c: Any, key: str) -> int:
    """An integer counter ``c[key]`` of a ledger entry, 0 when absent."""
    v = c.get(key) if isinstance(c, dict) else None
    return v if is_int(v) else 0


NAN2 = (math.nan, math.nan)


def pair(v: Any) -> tuple[float, float]:
    """``(x, y)`` from ``[x, y]``; nan when absent or malformed (plain floats: this is per value)."""
    if isinstance(v, list | tuple) and len(v) >= 2:
        return (num(v[0]), num(v[1]))
    return NAN2


def finite_pair(p: tuple[float, float]) -> bool:
    return math.isfinite(p[0]) and math.isfinite(p[1])


def pose(v: Any) -> tuple[float, float, float]:
    """``(x, y, heading)`` from ``[x, y, heading]``; nan when absent or malformed."""
    if isinstance(v, list | tuple) and len(v) >= 3:
        return (num(v[0]), num(v[1]), num(v[2]))
    return (math.nan, math.nan, math.nan)
