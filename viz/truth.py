"""The world's ground truth, all agents at once: poses, headings, camera cones, trails, movers,
collisions, and the metrics that come from the truth (speed, distance to goal, clearance).

Entities: ``world/agents/poses``, ``world/agents/headings``, ``world/agents/cones`` (one batch of
all agents per tick), ``world/agents/<id>/trail``, ``world/movers``, ``world/collisions``,
``events``, ``metrics/speed/<id>``, ``metrics/distance_to_goal/<id>``, ``metrics/clearance/<id>``
(robot rim to the nearest static shape the bridge knows of).
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np
import rerun as rr

from comms import messages
from viz import columns as col
from viz.scene import DEFAULT_MOVER_RADIUS, Scene, cones
from viz.static import COLLISION_COLOR, MOVER_COLOR

TRAIL_STEP = 0.05  # [m] a trail keeps a point once the robot moved this far from the last one
TRAIL_MAX = 4000  # points kept per trail; the oldest go first (bounds the recording's growth)


class TruthPainter:
    def __init__(self, rec: rr.RecordingStream, scene: Scene) -> None:
        self.rec, self.scene = rec, scene
        self.ids = scene.agent_ids()
        self.trails: dict[str, deque[tuple[float, float]]] = {a: deque(maxlen=TRAIL_MAX) for a in self.ids}
        self.last: messages.Truth | None = None  # the newest truth painted
        self.ticks: set[int] = set()
        self._collisions: list[tuple[float, float]] = []
        self._movers: list[str] | None = None

    def paint(self, batch: list[messages.Truth]) -> None:
        """``batch``: truths in tick order, each with a pose for every agent of the scene."""
        rec, ids, agents = self.rec, self.ids, self.scene.agents
        ticks = [m.tick for m in batch]
        times = np.array([m.t for m in batch])
        self.ticks.update(ticks)
        idx = col.index(ticks, times)
        n, T = len(ids), len(batch)
        pose = np.array([[m.poses[a][:3] for a in ids] for m in batch], dtype=np.float64)  # (T, n, 3)
        xy = pose[..., :2].reshape(-1, 2)
        radius = np.array([agents[a].radius for a in ids])
        unit = np.stack([np.cos(pose[..., 2]), np.sin(pose[..., 2])], axis=-1)
        heading = (unit * (1.5 * radius)[None, :, None]).reshape(-1, 2)
        rows = [n] * T
        rec.send_columns("world/agents/poses", idx, rr.Points2D.columns(positions=xy).partition(rows))
        arrows = rr.Arrows2D.columns(origins=xy, vectors=heading).partition(rows)
        rec.send_columns("world/agents/headings", idx, arrows)
        fov = np.tile([agents[a].fov_deg for a in ids], T)
        reach = np.tile([agents[a].max_range for a in ids], T)
        outlines = list(cones(pose.reshape(-1, 3), fov, reach))
        rec.send_columns("world/agents/cones", idx, rr.LineStrips2D.columns(strips=outlines).partition(rows))
        self._movers_rows(batch, idx)
        self._trails(pose, ticks, times)
        self._metrics(batch, pose, ticks, times, radius)
        for m in batch:
            if m.collisions:
                self._collision(m)
        if self.last is None or batch[-1].tick >= self.last.tick:
            self.last = batch[-1]

    def _metrics(
        self,
        batch: list[messages.Truth],
        pose: np.ndarray,
        ticks: list[int],
        times: np.ndarray,
        radius: np.ndarray,
    ) -> None:
        ids, agents = self.ids, self.scene.agents
        speed = np.full((len(batch), len(ids)), np.nan)  # over the gap to the previous truth [m/s]
        prev = self.last
        for k, m in enumerate(batch):
            if prev is not None and m.t > prev.t:
                p0 = np.array([prev.poses[a][:2] for a in ids])
                speed[k] = np.linalg.norm(pose[k, :, :2] - p0, axis=1) / (m.t - prev.t)
            prev = m
        goal = np.array([agents[a].goal for a in ids])
        dist = np.linalg.norm(pose[..., :2] - goal[None], axis=-1)
        clear = self.scene.map.distance(pose[..., :2].reshape(-1, 2)).reshape(dist.shape) - radius[None, :]
        for i, a in enumerate(ids):
            ok = np.isfinite(speed[:, i])
            if ok.any():
                col.scalars(self.rec, f"metrics/speed/{a}", np.asarray(ticks)[ok], times[ok], speed[ok, i])
            col.scalars(self.rec, f"metrics/distance_to_goal/{a}", ticks, times, dist[:, i])
            if np.isfinite(clear[:, i]).all():
                col.scalars(self.rec, f"metrics/clearance/{a}", ticks, times, clear[:, i])

    def _movers_rows(self, batch: list[messages.Truth], idx: list[rr.TimeColumn]) -> None:
        if self._movers is None:
            self._movers = sorted(batch[0].movers)
            if self._movers:
                radii = [self.scene.mover_radius.get(m, DEFAULT_MOVER_RADIUS) for m in self._movers]
                look = rr.Points2D.from_fields(radii=radii, colors=MOVER_COLOR, labels=self._movers)
                self.rec.log("world/movers", look, static=True)
        if not self._movers:
            return
        nan = (math.nan, math.nan)
        pos = col.xy([m.movers.get(mid, nan) for m in batch for mid in self._movers])
        rows = [len(self._movers)] * len(batch)
        self.rec.send_columns("world/movers", idx, rr.Points2D.columns(positions=pos).partition(rows))

    def _trails(self, pose: np.ndarray, ticks: list[int], times: np.ndarray) -> None:
        """A row only at the ticks where a trail kept a new point; each row holds the whole trail."""
        for i, a in enumerate(self.ids):
            trail = self.trails[a]
            rows_k: list[int] = []
            strips: list[np.ndarray] = []
            for k in range(len(ticks)):
                x, y = float(pose[k, i, 0]), float(pose[k, i, 1])
                if trail and math.hypot(x - trail[-1][0], y - trail[-1][1]) < TRAIL_STEP:
                    continue
                trail.append((x, y))
                if len(trail) >= 2:
                    rows_k.append(k)
                    strips.append(np.array(trail, dtype=np.float64))
            if strips:
                self.rec.send_columns(
                    f"world/agents/{a}/trail",
                    col.index([ticks[k] for k in rows_k], times[rows_k]),
                    rr.LineStrips2D.columns(strips=strips).partition([1] * len(strips)),
                )

    def _collision(self, m: messages.Truth) -> None:
        self.rec.set_time("tick", sequence=m.tick)
        self.rec.set_time("sim_time", duration=m.t)
        for pair in m.collisions:
            where = [m.poses[p][:2] for p in pair if p in m.poses]
            if where:
                c = np.mean(np.array(where, dtype=np.float64), axis=0)
                self._collisions.append((float(c[0]), float(c[1])))
            self.rec.log("events", rr.TextLog(f"collision: {' - '.join(pair)}", level="WARN"))
        if self._collisions:  # every marker so far: where the run went wrong stays on the map
            self.rec.log(
                "world/collisions", rr.Points2D(self._collisions, colors=COLLISION_COLOR, radii=0.12)
            )
