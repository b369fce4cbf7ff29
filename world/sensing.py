"""Every agent's ``Sense`` of one tick in a few numpy passes, byte for byte what
``messages.encode(Sim.sense(a, watermarks))`` gives for each agent (tests/test_scale.py checks it).

- Cameras: the agents sharing a ``CameraSpec`` are rendered together. The shape pruning of
  ``world.camera._cast`` (reach, and the pinhole camera's wedge) runs as one (agents x shapes)
  mask, the ray casts only for the (agent, shape) pairs it keeps, and a per-agent minimum
  reduces them: the same IEEE operations on the same operands as one ``render_depth`` per agent,
  so the same depths exactly. Trigonometry stays in ``math`` (numpy's may round differently).
- On-board sensors: each robot's own noise stream, read as before (``world.sensors``).
- Packing: the msgpack map is spliced from pieces. The peers' watermark entries are packed once
  per tick and each agent's map is that run of bytes without its own entry; the true ranges are
  one (N, N) matrix of ``math.hypot`` values (each pair once: hypot is symmetric), packed into a
  per-row byte template with numpy. No per-agent dictionaries, no ``Sense`` objects.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import msgpack
import numpy as np

from comms import messages
from world import maps
from world.camera import CameraSpec, _frame

if TYPE_CHECKING:
    from world.sim import Sim

_FIELDS = messages._SCHEMAS[messages.Sense.KIND].fields
_READINGS = ("gyro", "compass", "odo_left", "odo_right", "fix", "depth")
# the map is spliced in this order: the readings, then the peers' entries, then the truth
if (*_FIELDS,) != ("tick", "t", *_READINGS, "watermarks", "ranges", "true_pose"):
    raise ImportError(f"world.sensing packs the Sense fields in another order than {_FIELDS}")
_F64 = 0xCB  # msgpack float 64 marker, then 8 big-endian bytes


def _packb(value: object) -> bytes:
    return msgpack.packb(value, use_bin_type=True)


def _map_header(n: int) -> bytes:
    if n <= 15:
        return bytes([0x80 | n])
    return (b"\xde" + n.to_bytes(2, "big")) if n < 1 << 16 else (b"\xdf" + n.to_bytes(4, "big"))


def _entries(*kv: object) -> bytes:
    """A flat [k0, v0, k1, v1, ...] packed as an array, without its header: a map's entries."""
    b = _packb(list(kv))
    n = len(kv)
    return b[1 if n <= 15 else 3 if n < 1 << 16 else 5 :]


@dataclass(frozen=True)
class _Group:
    """Agents with one camera spec: rows into the sim's agent order, what each may see."""

    spec: CameraSpec
    rows: np.ndarray  # (G,) int agent indices
    seg_visible: np.ndarray  # (G, M) bool: segment m is in this agent's world
    circle_mask: np.ndarray  # (G, N + movers + static) bool: circle k counts for this agent


class BatchSensing:
    """Built once per ``Sim``; ``encode(sim, watermarks)`` each tick."""

    def __init__(self, sim: Sim) -> None:
        self.ids = list(sim.agents)
        n = len(self.ids)
        geometry = sim.geometry
        polygons = [s for s in geometry.shapes if isinstance(s, maps.Polygon)]
        edges = [
            (s, (*s.points[i], *s.points[(i + 1) % len(s.points)]))
            for s in polygons
            for i in range(len(s.points))
        ]
        self.segments = np.array([e for _, e in edges], dtype=float).reshape(-1, 4)  # (M, 4) [m]
        statics = [s for s in geometry.shapes if isinstance(s, maps.Circle)]
        self.static_circles = np.array([(*s.center, s.radius) for s in statics], dtype=float).reshape(-1, 3)
        n_dyn = len(sim._circles)  # agents then movers
        groups: dict[CameraSpec, list[int]] = {}
        for i, a in enumerate(self.ids):
            groups.setdefault(sim.cameras[a], []).append(i)
        self.groups = []
        for spec, rows in groups.items():
            seg_vis = np.array([[_visible(s, self.ids[i]) for s, _ in edges] for i in rows], dtype=bool)
            mask = np.ones((len(rows), n_dyn + len(statics)), dtype=bool)
            for g, i in enumerate(rows):
                mask[g, i] = False  # its own robot
                mask[g, n_dyn:] = [_visible(s, self.ids[i]) for s in statics]
            self.groups.append(_Group(spec, np.array(rows), seg_vis.reshape(len(rows), -1), mask))
        self.keys = [_packb(a) for a in self.ids]
        # the ranges map of every agent: a template row of (key, 0xCB, 8 value bytes) per peer
        lengths = np.array([len(k) + 9 for k in self.keys])
        self._start = np.concatenate([[0], np.cumsum(lengths)])  # (N + 1,) entry offsets [bytes]
        template = np.frombuffer(b"".join(k + bytes([_F64]) + bytes(8) for k in self.keys), dtype=np.uint8)
        self._ranges = np.tile(template, (n, 1))  # (N, T)
        value_at = self._start[:-1] + lengths - 8  # first value byte of each entry
        self._value_cols = (value_at[:, None] + np.arange(8)[None, :]).reshape(-1)  # (N * 8,)
        self._upper = np.triu_indices(n, 1)
        self._head = _map_header(len(_FIELDS) + 2) + _entries(
            "kind", messages.Sense.KIND, "version", messages.Sense.VERSION
        )
        self._peers_header = _map_header(n - 1)
        self._no_ranges = _map_header(0)  # the ranges map of a run with no range limit (Sim.ranged)
        self._wm_key, self._ranges_key, self._truth_key = (
            _packb("watermarks"),
            _packb("ranges"),
            _packb("true_pose"),
        )

    # -- ranges and watermarks

    def _range_rows(self, poses: Sequence[tuple[float, float, float]]) -> np.ndarray:
        """(N, T) uint8: row a is agent a's ranges entries for every agent (its own cut later)."""
        n = len(poses)
        d = np.zeros((n, n))
        if n > 1:
            i_up, j_up = self._upper
            xy = np.array([p[:2] for p in poses], dtype=float)  # (N, 2) [m]
            ddx = (xy[i_up, 0] - xy[j_up, 0]).tolist()  # the same subtractions as Sim.distance
            ddy = (xy[i_up, 1] - xy[j_up, 1]).tolist()
            values = list(map(math.hypot, ddx, ddy))  # math's rounding, not numpy's
            d[i_up, j_up] = values
            d[j_up, i_up] = values
        rows = self._ranges
        rows[:, self._value_cols] = d.astype(">f8").view(np.uint8).reshape(n, n * 8)
        return rows

    # -- cameras

    def depths(self, sim: Sim, poses: Sequence[tuple[float, float, float]]) -> list[bytes]:
        """Every agent's depth frame as packed float32 bytes, in the sim's agent order."""
        out: list[bytes] = [b""] * len(self.ids)
        circles = np.vstack([sim._circles, self.static_circles]) if len(self.static_circles) else sim._circles
        for grp in self.groups:
            frames = self._render(grp, sim, poses, circles)
            for g, i in enumerate(grp.rows.tolist()):
                out[i] = frames[g].tobytes()
        return out

    def _render(
        self, grp: _Group, sim: Sim, poses: Sequence[tuple[float, float, float]], circles: np.ndarray
    ) -> np.ndarray:
        """(G, columns) '<f4' depth frames of one group (``world.camera.render_depth``'s maths)."""
        spec, fr = grp.spec, _frame(grp.spec)
        rows = grp.rows.tolist()
        pose = [tuple(float(v) for v in poses[i]) for i in rows]
        ox = np.array([p[0] for p in pose])[:, None]  # (G, 1) [m]
        oy = np.array([p[1] for p in pose])[:, None]
        ch = np.array([math.cos(p[2]) for p in pose])[:, None]
        sh = np.array([math.sin(p[2]) for p in pose])[:, None]
        dx = ch * fr.cos_local - sh * fr.sin_local  # (G, C) world-frame ray directions [-]
        dy = sh * fr.cos_local + ch * fr.sin_local
        max_dist = fr.reach
        r2 = max_dist * max_dist
        best = np.full(dx.shape, np.inf)
        wedge = None
        if fr.half is not None:
            half = fr.half
            wedge = tuple(
                np.array([f(p[2] + s * half) for p in pose])[:, None]
                for f, s in ((math.cos, 1.0), (math.sin, 1.0), (math.cos, -1.0), (math.sin, -1.0))
            )  # left edge (lx, ly), right edge (rx, ry)
        segs = self.segments
        if len(segs):
            ax, ay = segs[:, 0] - ox, segs[:, 1] - oy  # (G, M) endpoints relative to the origin [m]
            bx, by = segs[:, 2] - ox, segs[:, 3] - oy
            ex, ey = bx - ax, by - ay
            len2 = ex * ex + ey * ey
            cross = ax * ey - ay * ex
            proj = -(ax * ex + ay * ey)
            keep = (cross * cross <= r2 * len2) & (
                (ax * ax + ay * ay <= r2) | (bx * bx + by * by <= r2) | ((proj > 0.0) & (proj < len2))
            )
            if wedge is not None:
                lx, ly, rx, ry = wedge
                left_a = lx * ay - ly * ax > 0.0
                left_b = lx * by - ly * bx > 0.0
                right_a = rx * ay - ry * ax < 0.0
                right_b = rx * by - ry * bx < 0.0
                keep &= ~((left_a & left_b) | (right_a & right_b))
            keep &= grp.seg_visible
            gi, mi = keep.nonzero()
            if gi.size:
                pax, pay = ax[gi, mi][:, None], ay[gi, mi][:, None]
                pex, pey, pcross = ex[gi, mi][:, None], ey[gi, mi][:, None], cross[gi, mi][:, None]
                pdx, pdy = dx[gi], dy[gi]  # (P, C)
                with np.errstate(invalid="ignore", divide="ignore"):
                    inv = 1.0 / (pey * pdx - pex * pdy)
                    u = (pax * pdy - pay * pdx) * inv
                    t = pcross * inv
                hit = (t > 0.0) & (u >= 0.0) & (u <= 1.0)
                _min_into(best, gi, np.where(hit, t, np.inf))
        if len(circles):
            wx = circles[:, 0] - ox  # (G, K) centre relative to the origin [m]
            wy = circles[:, 1] - oy
            r = circles[:, 2]
            w2 = wx * wx + wy * wy
            c = w2 - r * r
            reach = max_dist + r
            keep = (c > 0.0) & (w2 <= reach * reach)
            if wedge is not None:
                lx, ly, rx, ry = wedge
                keep &= (lx * wy - ly * wx <= r) & (rx * wy - ry * wx >= -r)
            keep &= grp.circle_mask
            gi, ki = keep.nonzero()
            if gi.size:
                pwx, pwy, pc = wx[gi, ki][:, None], wy[gi, ki][:, None], c[gi, ki][:, None]
                b = pwx * dx[gi] + pwy * dy[gi]  # (P, C)
                disc = b * b - pc
                hit = (disc >= 0.0) & (b > 0.0)
                with np.errstate(invalid="ignore"):
                    t = b - np.sqrt(disc)
                _min_into(best, gi, np.where(hit, t, np.inf))
        best[best > max_dist] = np.inf
        value = best
        if fr.axial:
            value *= fr.cos_local
        cols = spec.columns
        normal = np.empty(value.shape)
        dropped = np.empty(value.shape, dtype=bool)
        for g, i in enumerate(rows):  # each camera's own stream, as render_depth draws it
            rng = sim._camera_rng[self.ids[i]]
            normal[g] = rng.standard_normal(cols)
            dropped[g] = rng.random(cols) < spec.dropout
        with np.errstate(invalid="ignore"):
            value += (spec.noise_coeff * normal) * (value * value)
        value[dropped] = np.inf
        ok = (value >= spec.min_range) & (value <= spec.max_range)
        out = np.zeros(value.shape, dtype="<f4")
        out[ok] = value[ok]
        return out

    # -- the messages

    def encode(self, sim: Sim, watermarks: Mapping[str, int]) -> list[bytes]:
        """Every agent's encoded ``Sense`` for this tick, in the sim's agent order; ``watermarks``
        holds every agent's (each gets its peers')."""
        ids = self.ids
        poses = [sim.poses[a] for a in ids]
        depths = self.depths(sim, poses)
        head = self._head + _entries("tick", sim.tick, "t", sim.t)
        wm_pairs = [k + _packb(watermarks[a]) for k, a in zip(self.keys, ids, strict=True)]
        wm_at = np.concatenate([[0], np.cumsum([len(p) for p in wm_pairs])]).tolist()
        wm_all = b"".join(wm_pairs)
        range_rows = self._range_rows(poses) if sim.ranged else None
        start = self._start.tolist()
        peers = self._peers_header
        out = []
        for i, a in enumerate(ids):
            r = sim.readings(a)
            truth = sim.poses[a] if sim.agents[a].localization == "truth" else None
            if range_rows is None:  # Sim.ranged: no distances in this run
                ranges = self._no_ranges
            else:
                ranges = b"".join(
                    (peers, range_rows[i, : start[i]].tobytes(), range_rows[i, start[i + 1] :].tobytes())
                )
            out.append(
                b"".join(
                    (
                        head,
                        _entries(
                            "gyro",
                            r.gyro,
                            "compass",
                            r.compass,
                            "odo_left",
                            r.odo_left,
                            "odo_right",
                            r.odo_right,
                            "fix",
                            r.fix,
                            "depth",
                            depths[i],
                        ),
                        self._wm_key,
                        peers,
                        wm_all[: wm_at[i]],
                        wm_all[wm_at[i + 1] :],
                        self._ranges_key,
                        ranges,
                        self._truth_key,
                        _packb(truth),
                    )
                )
            )
        return out


def _min_into(best: np.ndarray, rows: np.ndarray, values: np.ndarray) -> None:
    """best[r] = min(best[r], min of values[p] over the pairs p of row r); ``rows`` sorted."""
    starts = np.flatnonzero(np.concatenate([[True], rows[1:] != rows[:-1]]))
    which = rows[starts]
    best[which] = np.minimum(best[which], np.minimum.reduceat(values, starts, axis=0))


def _visible(s: maps.Shape, viewer: str) -> bool:
    return s.visible_to is None or viewer in s.visible_to
