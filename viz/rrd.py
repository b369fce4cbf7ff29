"""Read a saved ``.rrd`` recording back, entity by entity (tests, benchmarks, ``view`` checks).

Uses ``rerun.chunk.RrdReader`` (rerun-sdk 0.41, no extra needed) and pyarrow: every chunk of an
entity is concatenated into one table of temporal rows sorted by ``tick``; static components are
kept apart (their newest value).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
from rerun.chunk import RrdReader

_SKIP = ("rerun.controls.RowId", "log_time", "log_tick")


@dataclass(frozen=True)
class Entity:
    path: str  # without the leading "/"
    rows: pa.Table | None  # temporal rows sorted by tick; None when the entity is static only
    static: dict[str, Any] = field(default_factory=dict)  # component -> its static value

    def __len__(self) -> int:
        return 0 if self.rows is None else self.rows.num_rows

    def column(self, component: str) -> list[Any]:
        """One component's values, row by row (each a list of instances), e.g. ``"Points2D:positions"``."""
        if self.rows is None or component not in self.rows.column_names:
            return []
        return self.rows.column(component).to_pylist()

    def ticks(self) -> np.ndarray:
        return np.asarray(self.column("tick"), dtype=np.int64)

    def sim_time(self) -> np.ndarray:
        """[s] of every row."""
        if self.rows is None or "sim_time" not in self.rows.column_names:
            return np.zeros(0)
        ns = self.rows.column("sim_time").cast(pa.int64()).to_numpy(zero_copy_only=False)
        return ns.astype(np.float64) / 1e9


@dataclass(frozen=True)
class Recording:
    entities: dict[str, Entity]
    application_id: str
    recording_id: str
    blueprints: int  # blueprint stores in the file (a default blueprint makes one)

    def __getitem__(self, path: str) -> Entity:
        return self.entities[path]

    def __contains__(self, path: object) -> bool:
        return path in self.entities

    def __iter__(self) -> Iterator[str]:
        return iter(self.entities)


def read(path: str | Path) -> Recording:
    reader = RrdReader(str(path))
    recordings = reader.recordings()
    if not recordings:
        raise ValueError(f"{path}: no recording in this file")
    temporal: dict[str, list[pa.Table]] = {}
    static: dict[str, dict[str, Any]] = {}
    for chunk in reader.stream(store=recordings[0]):
        entity = chunk.entity_path.lstrip("/")
        rb = chunk.to_record_batch()
        names = [n for n in rb.schema.names if n not in _SKIP]
        if chunk.is_static:
            values = static.setdefault(entity, {})
            for n in names:
                values[n] = rb.column(n)[rb.num_rows - 1].as_py()
        elif rb.num_rows:
            temporal.setdefault(entity, []).append(pa.Table.from_batches([rb.select(names)]))
    entities: dict[str, Entity] = {}
    for entity in sorted(set(temporal) | set(static)):
        rows = None
        if entity in temporal:
            rows = pa.concat_tables(temporal[entity], promote_options="permissive")
            if "tick" in rows.column_names:
                rows = rows.sort_by("tick")
        entities[entity] = Entity(entity, rows, static.get(entity, {}))
    store = recordings[0]
    return Recording(entities, store.application_id, store.recording_id, len(reader.blueprints()))
