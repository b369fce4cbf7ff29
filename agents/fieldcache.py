"""The known map's precomputed fields (``agents.planning.grid.KnownMap``), built once per map and
machine: every agent of a run (and every run of a sweep) loads them from a file instead of
importing scipy and rebuilding them.

The file is ``<cache>/knownmap-<key>.npz``, ``key`` the SHA-256 of this format's version, the
source of ``agents/planning/grid.py`` (a changed algorithm never meets a stale file), the cell
size and the known map as the world sends it. ``<cache>`` is ``$RASTEIRINHO_CACHE``, else
``$XDG_CACHE_HOME/rasteirinho``, else ``~/.cache/rasteirinho``; a directory that is not the
user's own or that others may write to is not used (then every agent builds its fields, as
before). Files are written to a temporary name and renamed, so a reader sees a whole file or
none; one that does not load is rebuilt. Loading gives the very arrays building gives
(tests/test_scale.py compares them), so runs are unchanged. The world builds the file in the
background as it starts (``prepare``), before its agents ask for their configuration.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import stat
import threading
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

FORMAT = 1  # bump when the file's layout changes
CELL = 0.1  # [m] the agents' grid cell (KnownMap.from_dict's default)
_GRID_SOURCE = Path(__file__).resolve().parent / "planning" / "grid.py"
_ARRAYS = ("occupancy", "labels", "distance", "nearest_flat", "free_flat")
_COMPONENT = ("xy", "rim", "center", "border", "nearest_flat")


def cache_dir() -> Path | None:
    """The cache directory (created private if absent), or None when it is not safe to use."""
    given = os.environ.get("RASTEIRINHO_CACHE")
    if given == "":
        return None  # set but empty: no cache
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    d = Path(given) if given else Path(base) / "rasteirinho"
    try:
        d.mkdir(mode=0o700, parents=True, exist_ok=True)
        st = d.stat()
    except OSError:
        return None
    if st.st_uid != os.getuid() or st.st_mode & (stat.S_IWGRP | stat.S_IWOTH):
        return None
    return d


def key(known: Mapping[str, Any], cell: float = CELL) -> str:
    h = hashlib.sha256()
    h.update(f"knownmap {FORMAT} {cell!r}\n".encode())
    h.update(_GRID_SOURCE.read_bytes())
    h.update(json.dumps(known, sort_keys=True).encode())
    return h.hexdigest()[:32]


def _path(known: Mapping[str, Any], cell: float) -> Path | None:
    d = cache_dir()
    return None if d is None else d / f"knownmap-{key(known, cell)}.npz"


def _save(km: Any, path: Path) -> None:
    arrays: dict[str, Any] = {name: getattr(km, name) for name in _ARRAYS}
    arrays["meta"] = np.array([*km.origin, km.cell, *km.bounds], dtype=np.float64)
    for c in km.components:
        arrays[f"c{c.index}_xy"] = c.xy
        arrays[f"c{c.index}_rim"] = c.rim
        arrays[f"c{c.index}_center"] = np.array(c.center, dtype=np.float64)
        arrays[f"c{c.index}_border"] = np.array(c.border)
        arrays[f"c{c.index}_nearest_flat"] = c.nearest_flat
    import tempfile  # here: only writing needs it, and agents mostly read what the world wrote

    fd, tmp = tempfile.mkstemp(prefix=".knownmap-", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            np.savez(f, **arrays)
        os.replace(tmp, path)
    except OSError:
        with contextlib.suppress(OSError):
            os.unlink(tmp)


def _load(path: Path) -> Any:
    from agents.planning.grid import Component, KnownMap

    with np.load(path, allow_pickle=False) as z:
        a = {name: z[name] for name in z.files}
    meta = a["meta"].tolist()
    n = sum(1 for name in a if name.endswith("_center"))
    comps = tuple(
        Component(
            index=k,
            xy=a[f"c{k}_xy"],
            rim=a[f"c{k}_rim"],
            center=(float(a[f"c{k}_center"][0]), float(a[f"c{k}_center"][1])),
            border=bool(a[f"c{k}_border"]),
            nearest_flat=a[f"c{k}_nearest_flat"],
        )
        for k in range(n)
    )
    for name in ("occupancy", "labels"):
        a[name].setflags(write=False)  # as KnownMap.from_occupancy leaves them
    return KnownMap(
        origin=(meta[0], meta[1]),
        cell=meta[2],
        bounds=(meta[3], meta[4], meta[5], meta[6]),
        occupancy=a["occupancy"],
        labels=a["labels"],
        distance=a["distance"],
        components=comps,
        nearest_flat=a["nearest_flat"],
        free_flat=a["free_flat"],
    )


def known_map(known: Mapping[str, Any], cell: float = CELL) -> Any:
    """The ``KnownMap`` of ``known`` (``MapGeometry.known``): from the cache when it is there,
    else built (importing scipy) and put there. Raises ValueError as ``KnownMap.from_dict``."""
    path = _path(known, cell)
    if path is not None and path.exists():
        try:
            return _load(path)
        except (OSError, ValueError, KeyError, IndexError, TypeError):
            pass  # unreadable or foreign: rebuild it below
    from agents.planning.grid import KnownMap

    km = KnownMap.from_dict(known, cell)
    if path is not None:
        _save(km, path)
    return km


def prepare(known: Mapping[str, Any]) -> threading.Thread:
    """Build the cache file for ``known`` in a daemon thread (the world, as it starts)."""

    def build() -> None:
        with contextlib.suppress(Exception):  # best effort: agents build it themselves otherwise
            path = _path(known, CELL)
            if path is not None and not path.exists():
                known_map(known)

    t = threading.Thread(target=build, name="fieldcache", daemon=True)
    t.start()
    return t
