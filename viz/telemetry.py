"""One agent's telemetry: what it believes and plans (``agents.pipeline.telemetry``).

Entities, per agent: ``world/agents/<id>/est`` and ``.../est/heading`` (the estimate, a ghost),
``.../forces`` (each VFF component and the resultant, drawn from the estimate, ``force_scale`` m
per unit), ``.../subgoal``, ``.../held`` (empty rows when nothing is held), ``.../depth`` (only
when telemetry carries the raw ``depth`` columns), ``.../links`` (to where it believes each peer
is, coloured by the link's recent delivery ratio, when telemetry carries ``ledger`` or ``links``), and the
series ``metrics/V/<id>``, ``metrics/delivery/<id>/<peer>``, ``metrics/messages/<id>/sent`` and
``metrics/messages/<id>/<peer>/delivered|dropped``.

Every field is optional: the telemetry payload is free-form, so a missing or malformed value
gives an empty row, never an error.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import rerun as rr

from comms import camera, loss, messages
from viz import columns as col
from viz.scene import AgentInfo, Scene
from viz.static import FORCE_KEYS, Styles

DELIVERY_WINDOW = 2.0  # [s] the "recent" of the recent delivery ratio
DEPTH_STRIDE = 4  # draw every 4th depth column


def ratio_color(ratio: float | None) -> tuple[int, int, int, int]:
    """Red (0) through yellow (0.5) to green (1); grey when nothing was heard on the link."""
    if ratio is None or not math.isfinite(ratio):
        return (128, 128, 128, 160)
    r = min(max(ratio, 0.0), 1.0)
    return (int(255 * min(1.0, 2.0 * (1.0 - r))), int(255 * min(1.0, 2.0 * r)), 0, 220)


@dataclass
class Delivery:
    """Cumulative (t, received, delivered) samples of one link over the recent window."""

    samples: deque[tuple[float, int, int]] = field(default_factory=deque)
    ratio: float | None = None  # delivered / received over the window; None: nothing heard

    def add(self, t: float, received: int, delivered: int) -> float | None:
        s = self.samples
        if s and t <= s[-1][0]:  # a tick we already have, or an older one: keep the window
            return None
        s.append((t, received, delivered))
        while len(s) > 1 and s[1][0] <= t - DELIVERY_WINDOW:
            s.popleft()
        _, r0, d0 = s[0]
        self.ratio = (delivered - d0) / (received - r0) if received > r0 else None
        return self.ratio


def ledger_of(d: Mapping[str, Any]) -> Any:
    """The telemetry's per-link counts as ``{sender: {topic: {"received", "delivered", ...}}}``:
    its ``ledger`` (``Ledger.totals()``), or its compact ``links`` (``comms.loss.compact``)."""
    ledger = d.get("ledger")
    if ledger is None and isinstance(d.get("links"), dict):
        try:
            ledger = loss.expand(d["links"])
        except (TypeError, ValueError, AttributeError):
            return None
    return ledger


def link_counts(ledger: Any) -> dict[str, tuple[int, int, int]]:
    """``{peer: (received, delivered, dropped)}`` summed over topics, from ``ledger_of``."""
    out: dict[str, tuple[int, int, int]] = {}
    if isinstance(ledger, Mapping):
        for peer, topics in ledger.items():
            if isinstance(topics, Mapping):
                cs = list(topics.values())
                received = sum(col.count(c, "received") for c in cs)
                delivered = sum(col.count(c, "delivered") for c in cs)
                dropped = sum(col.count(c, "dropped") + col.count(c, "out_of_range") for c in cs)
                out[str(peer)] = (received, delivered, dropped)
    return out


class TelemetryPainter:
    def __init__(
        self, rec: rr.RecordingStream, scene: Scene, styles: Styles, force_scale: float = 0.5
    ) -> None:
        self.rec, self.scene, self.styles = rec, scene, styles
        self.force_scale = force_scale  # [m per force unit]
        self.delivery: dict[tuple[str, str], Delivery] = {}
        self.rejected: dict[str, int] = {}

    def paint(self, agent: AgentInfo, batch: list[messages.Telemetry]) -> None:
        """``batch``: one agent's telemetry in tick order."""
        base = f"world/agents/{agent.id}"
        ticks = [m.tick for m in batch]
        times = np.array([m.t for m in batch])
        idx = col.index(ticks, times)
        data = [m.data if isinstance(m.data, dict) else {} for m in batch]
        est = np.array([col.pose(d.get("est")) for d in data]).reshape(-1, 3)  # nan rows: no estimate
        ok = np.isfinite(est).all(axis=1)
        ones = ok.astype(int).tolist()
        pos = est[ok, :2]
        vec = np.stack([np.cos(est[ok, 2]), np.sin(est[ok, 2])], axis=1) * 1.5 * agent.radius
        self.rec.send_columns(f"{base}/est", idx, rr.Points2D.columns(positions=pos).partition(ones))
        arrows = rr.Arrows2D.columns(origins=pos, vectors=vec).partition(ones)
        self.rec.send_columns(f"{base}/est/heading", idx, arrows)
        self._forces(base, idx, data, est)
        self._points(f"{base}/subgoal", idx, [d.get("subgoal") for d in data])
        self._points(f"{base}/held", idx, [d.get("held") for d in data])
        if any("depth" in d for d in data):
            self._depth(agent, idx, data, est)
        self._links(agent, ticks, times, data, est)
        v = np.array([col.num(d.get("V")) for d in data])
        fin = np.isfinite(v)
        if fin.any():
            col.scalars(self.rec, f"metrics/V/{agent.id}", np.asarray(ticks)[fin], times[fin], v[fin])
        self._messages(agent, ticks, times, data)

    def _forces(self, base: str, idx: list[rr.TimeColumn], data: list[dict], est: np.ndarray) -> None:
        ok = np.isfinite(est).all(axis=1)
        rows: list[list[tuple[float, float]]] = []
        at: list[int] = []
        for k, d in enumerate(data):
            forces = d.get("forces")
            if isinstance(forces, dict) and ok[k]:
                rows.append([col.pair(forces.get(c)) for c in FORCE_KEYS[:-1]] + [col.pair(d.get("force"))])
                at.append(k)
        n = len(FORCE_KEYS)
        vectors = np.nan_to_num(np.array(rows, dtype=np.float64).reshape(-1, 2)) * self.force_scale
        origins = np.repeat(est[at, :2], n, axis=0) if at else np.zeros((0, 2))
        counts = np.zeros(len(data), dtype=int)
        counts[at] = n
        arrows = rr.Arrows2D.columns(origins=origins, vectors=vectors).partition(counts.tolist())
        self.rec.send_columns(f"{base}/forces", idx, arrows)

    def _points(self, path: str, idx: list[rr.TimeColumn], values: list[Any]) -> None:
        pts = [col.pair(v) for v in values]
        keep = [p for p in pts if col.finite_pair(p)]
        counts = [1 if col.finite_pair(p) else 0 for p in pts]
        self.rec.send_columns(path, idx, rr.Points2D.columns(positions=col.xy(keep)).partition(counts))

    def _depth(self, agent: AgentInfo, idx: list[rr.TimeColumn], data: list[dict], est: np.ndarray) -> None:
        """Depth columns (float32 bytes, 0 = no reading) to world points, placed with the estimate."""
        angles = camera.column_angles(agent.fov_deg, agent.columns)
        axial = camera.depth_is_axial(agent.fov_deg)
        rows: list[np.ndarray] = []
        counts: list[int] = []
        for d, e in zip(data, est, strict=True):
            raw = d.get("depth")
            z = None
            if isinstance(raw, bytes) and np.isfinite(e).all():
                try:
                    z = messages.unpack_f32(raw).astype(np.float64)
                except messages.DecodeError as err:
                    self.rejected[err.reason] = self.rejected.get(err.reason, 0) + 1
            if z is None or len(z) != len(angles):
                counts.append(0)
                continue
            z, a = z[::DEPTH_STRIDE], angles[::DEPTH_STRIDE]
            seen = z > 0.0
            rng = (z / np.cos(a) if axial else z)[seen]
            th = e[2] + a[seen]
            rows.append(np.stack([e[0] + rng * np.cos(th), e[1] + rng * np.sin(th)], axis=1))
            counts.append(int(seen.sum()))
        pos = np.vstack(rows) if rows else np.zeros((0, 2))
        cols = rr.Points2D.columns(positions=pos).partition(counts)
        self.rec.send_columns(f"world/agents/{agent.id}/depth", idx, cols)

    def _links(
        self, agent: AgentInfo, ticks: list[int], times: np.ndarray, data: list[dict], est: np.ndarray
    ) -> None:
        ok = np.isfinite(est).all(axis=1)
        strips: list[np.ndarray] = []
        colors: list[tuple[int, int, int, int]] = []
        counts: list[int] = []
        ratios: dict[str, list[tuple[int, float, float]]] = {}
        for k, (d, e) in enumerate(zip(data, est, strict=True)):
            for peer, (received, delivered, _) in link_counts(ledger_of(d)).items():
                r = self.delivery.setdefault((agent.id, peer), Delivery()).add(
                    float(times[k]), received, delivered
                )
                if r is not None:
                    ratios.setdefault(peer, []).append((ticks[k], float(times[k]), r))
            peers = d.get("peers")
            n = 0
            if isinstance(peers, dict) and ok[k]:
                for peer, where in sorted(peers.items()):
                    p = col.pair(where)
                    if col.finite_pair(p):
                        strips.append(np.array([(e[0], e[1]), p]))
                        window = self.delivery.get((agent.id, peer))
                        colors.append(ratio_color(window.ratio if window else None))
                        n += 1
            counts.append(n)
        lines = rr.LineStrips2D.columns(strips=strips, colors=colors).partition(counts)
        self.rec.send_columns(f"world/agents/{agent.id}/links", col.index(ticks, times), lines)
        for peer, rows in ratios.items():
            path = f"metrics/delivery/{agent.id}/{peer}"
            other = self.scene.agents.get(peer)
            self.styles.series(path, f"{peer} -> {agent.id}", other.color if other else None)
            tk, ts, vs = zip(*rows, strict=True)
            col.scalars(self.rec, path, tk, ts, vs)

    def _messages(self, agent: AgentInfo, ticks: list[int], times: np.ndarray, data: list[dict]) -> None:
        """Cumulative counts: sent by this agent; delivered and dropped per peer it hears."""
        sent = [
            (ticks[k], float(times[k]), d["sent"]) for k, d in enumerate(data) if col.is_int(d.get("sent"))
        ]
        if sent:
            path = f"metrics/messages/{agent.id}/sent"
            self.styles.series(path, f"{agent.id} sent", agent.color)
            tk, ts, vs = zip(*sent, strict=True)
            col.scalars(self.rec, path, tk, ts, vs)
        per: dict[str, list[tuple[int, float, int, int]]] = {}
        for k, d in enumerate(data):
            for peer, (_, delivered, dropped) in link_counts(ledger_of(d)).items():
                per.setdefault(peer, []).append((ticks[k], float(times[k]), delivered, dropped))
        for peer, rows in per.items():
            tk, ts, dlv, drp = zip(*rows, strict=True)
            for what, values in (("delivered", dlv), ("dropped", drp)):
                path = f"metrics/messages/{agent.id}/{peer}/{what}"
                self.styles.series(path, f"{peer} -> {agent.id} {what}")
                col.scalars(self.rec, path, tk, ts, values)
