"""What an agent accepts from the network beyond strict decoding (docs/security.md, "What each
process accepts").

Decoding (``comms.messages``) refuses garbage. This module refuses messages that decode but
cannot be real: a ``Sense`` for a tick already handled or far ahead, with a depth image of the
wrong width or absurd readings; a peer's pose or obstacle outside the map (plus a margin), with
an absurd speed or size, or stamped at a time the run does not have. Sequence numbers far ahead
of a peer's watermark are refused by the inbox (``agents.inbox.Inbox``). Every refusal has a
reason, counted by :class:`Rejections` and reported in each ``Command`` (``rejected``), so it ends
up in telemetry and in ``result.json`` ``agents.<id>.rejected``.

A message that passes is used: on an open run another process could still send a well-formed,
plausible one on an agent's keys; ``run --secure`` (Zenoh access control) is what stops that.
"""

from __future__ import annotations

import math
import struct
import threading

import numpy as np

from agents.config import AgentConfig
from comms import messages

MAP_MARGIN = 5.0  # [m] how far outside the free-space bounds a peer's estimate or point may be
FIX_MARGIN = 10.0  # [m] the same for a position fix (outliers are offset by up to 2 m by default)
SENSE_JUMP = 50  # [ticks] how far past the last Sense a new one may be (the world sends every tick)
MAX_POINTS = 256  # obstacle points in one message
FEW_POINTS = 32  # up to this many, an Obstacle's points are checked without numpy
PEER_V_MAX = 5.0  # [m/s] no rasteirinho is that fast
PEER_W_MAX = 20.0  # [rad/s]
PEER_R_MAX = 2.0  # [m] body radius
GYRO_MAX = 100.0  # [rad/s]
ODO_MAX = 10.0  # [m] wheel travel in one tick
ANGLE_MAX = 100.0  # [rad] compass and headings: any real reading is far below
DEPTH_MAX = 100.0  # [m]


class Rejections:
    """Counts by reason, safe to bump from Zenoh threads and read from the loop."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._counts: dict[str, int] = {}

    def add(self, reason: str) -> None:
        with self._lock:
            self._counts[reason] = self._counts.get(reason, 0) + 1

    def snapshot(self, prefix: str = "") -> dict[str, int]:
        with self._lock:
            return {f"{prefix}{k}": v for k, v in sorted(self._counts.items())}


def float32(values: tuple[float, ...]) -> tuple[float, ...]:
    """Each value rounded to the nearest float32, as numpy rounds a Python float it compares
    with a float32 array."""
    return struct.unpack(f"<{len(values)}f", struct.pack(f"<{len(values)}f", *values))


class Guard:
    """Plausibility checks for one agent, from its configuration."""

    def __init__(self, config: AgentConfig) -> None:
        x0, y0, x1, y1 = config.known_map.bounds
        m, f = MAP_MARGIN, FIX_MARGIN
        self.box = (x0 - m, y0 - m, x1 + m, y1 + m)
        self.fix_box = (x0 - f, y0 - f, x1 + f, y1 + f)
        self._box32 = float32(self.box)  # as numpy compares float32 points with it (NEP 50)
        self.dt = config.dt
        self.n_ticks = round(config.duration / config.dt)
        self.columns = len(config.angles)
        self.t_max = config.duration + config.dt  # [s]

    def inside(self, x: float, y: float, box: tuple[float, float, float, float] | None = None) -> bool:
        x0, y0, x1, y1 = self.box if box is None else box
        return x0 <= x <= x1 and y0 <= y <= y1

    def sense(self, s: messages.Sense, last_tick: int) -> str | None:
        """Why ``s`` cannot be the world's next Sense after ``last_tick`` (-1: none yet), or None."""
        if s.tick <= last_tick:
            return "stale-tick"
        if s.tick < 0 or s.tick >= self.n_ticks:
            return "implausible-tick"
        if last_tick >= 0 and s.tick > last_tick + SENSE_JUMP:
            return "tick-jump"
        if abs(s.t - s.tick * self.dt) > 1e-6 * max(1.0, abs(s.t)):
            return "implausible-time"
        if abs(s.gyro) > GYRO_MAX or max(abs(s.odo_left), abs(s.odo_right)) > ODO_MAX:
            return "implausible-sense"
        if s.compass is not None and abs(s.compass) > ANGLE_MAX:
            return "implausible-sense"
        if s.fix is not None and (len(s.fix) != 2 or not self.inside(s.fix[0], s.fix[1], self.fix_box)):
            return "implausible-fix"
        if s.true_pose is not None and (
            len(s.true_pose) != 3 or not self.inside(s.true_pose[0], s.true_pose[1], self.fix_box)
        ):
            return "implausible-fix"
        if len(s.depth) != 4 * self.columns:
            return "bad-depth"
        depth = np.frombuffer(s.depth, dtype="<f4")
        if not (np.isfinite(depth).all() and (depth >= 0).all() and (depth <= DEPTH_MAX).all()):
            return "bad-depth"
        if any(w < -1 for w in s.watermarks.values()) or any(r < 0 for r in s.ranges.values()):
            return "implausible-watermark"
        return None

    def peer(self, msg: messages.Pose | messages.Obstacle) -> str | None:
        """Why a peer's message cannot be real, or None."""
        if not 0.0 <= msg.t <= self.t_max:
            return "implausible-time"
        if isinstance(msg, messages.Pose):
            if not self.inside(msg.x, msg.y) or abs(msg.theta) > ANGLE_MAX:
                return "implausible-pose"
            if abs(msg.v) > PEER_V_MAX or abs(msg.w) > PEER_W_MAX or not 0.0 < msg.radius <= PEER_R_MAX:
                return "implausible-pose"
            return None
        if len(msg.points) % 8 or len(msg.points) // 8 > MAX_POINTS:
            return "bad-points"
        if len(msg.points) <= 8 * FEW_POINTS:  # a face's few points: numpy's calls cost more
            return self._few_points(msg.points)
        return self._points(msg.points)

    def _points(self, points: bytes) -> str | None:
        pts = np.frombuffer(points, dtype="<f4").reshape(-1, 2)
        if not np.isfinite(pts).all():
            return "non-finite"
        x0, y0, x1, y1 = self.box
        if ((pts[:, 0] < x0) | (pts[:, 0] > x1) | (pts[:, 1] < y0) | (pts[:, 1] > y1)).any():
            return "implausible-points"
        return None

    def _few_points(self, points: bytes) -> str | None:
        """``peer``'s point checks, the same verdicts, without numpy: float32 widens exactly,
        and the box is compared rounded to float32, as numpy compares it."""
        values = struct.unpack(f"<{len(points) // 4}f", points)
        if not all(map(math.isfinite, values)):
            return "non-finite"
        x0, y0, x1, y1 = self._box32
        xs, ys = values[0::2], values[1::2]
        if xs and (min(xs) < x0 or max(xs) > x1 or min(ys) < y0 or max(ys) > y1):
            return "implausible-points"
        return None
