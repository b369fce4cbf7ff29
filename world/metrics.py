"""Run metrics from ground truth (docs/design.md "The world"; the sources' metrics: time, path length,
clearance, success, IAE, average speed), plus the trajectory hash that pins determinism.
"""

from __future__ import annotations

import hashlib
import math
import struct
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from comms.loss import expand

ARRIVE_RADIUS = 0.2  # [m] true distance to the goal that counts as arrived [choice]
TURN_DEADBAND = 0.05  # [rad/s] heading rates below this do not count as turning either way
LOC_TOLERANCE = 0.1  # [m] an estimate farther than this from the truth counts as lost [choice]
# Chattering, from the commands: a speed reversal is a change of sign between two successive
# per-tick speed changes dv = v_k - v_(k-1) larger than DV_DEADBAND (speeding up, then slowing
# down: 0 -> 0.15 -> 0 m/s is one); a turn reversal is a change of sign between two successive
# turn-rate commands larger than TURN_DEADBAND. Both per metre driven (true path) [choice].
DV_DEADBAND = 0.01  # [m/s per tick] = 0.1 m/s^2 at dt = 0.1 s: the controller's smooth ramps stay under
# Progress, not arrival, tells a stall: the robot has come no closer to its goal than its best by
# STALL_PROGRESS for STALL_WINDOW of sim time [choice]. ``stalled``: still so at the end of the run
# (a deadlock, a local minimum); ``longest_stall``: the longest such interval before arrival [s].
STALL_PROGRESS = 0.1  # [m]
STALL_WINDOW = 30.0  # [s]
PAIR_SCAN = 8  # [agents] above this many, numpy picks the pairs that could set a new closest approach
PAIR_SLACK = 1e-6  # [m] added to each closest approach so far when picking those pairs


@dataclass
class AgentTrack:
    """Accumulators for one agent (mutable: owned by the world's metrics)."""

    goal: tuple[float, float]
    time_to_goal: float | None = None
    path_length: float = 0.0  # [m]
    min_clearance: float = math.inf  # rim to nearest static shape [m]
    min_agent_distance: float = math.inf  # centre to centre [m]
    collisions: int = 0
    iae: float = 0.0  # integral of distance to goal [m s]
    moving_time: float = 0.0  # sim time until arrival or the end [s]
    loc_sq: float = 0.0  # sum of squared position errors [m^2]
    loc_n: int = 0
    heading_sq: float = 0.0  # sum of squared heading errors [rad^2]
    net: dict[str, int] = field(default_factory=lambda: {"sent": 0, "received": 0, "dropped": 0})
    links: dict[str, tuple[int, ...]] = field(default_factory=dict)  # ledger counts per sender/topic
    transport: dict[str, Any] | None = None  # realtime: the peer links in use, messages lost on the way
    crashed_at: int | None = None
    rejected: dict[str, int] = field(default_factory=dict)  # messages the agent refused, by reason
    fixes: dict[str, int] = field(default_factory=dict)  # the agent's fix counters (Stats.fixes)
    plan: tuple[int, float, float] = (0, 0.0, 0.0)  # planner calls, their total and longest [µs] (Stats)
    cpu: dict[str, float] = field(default_factory=dict)  # the agent's CPU per phase [µs] (Stats.cpu_us)
    loc_lost_time: float = 0.0  # sim time the position estimate was off by more than LOC_TOLERANCE [s]
    false_done: bool = False  # declared itself done while truly farther than ARRIVE_RADIUS from the goal
    v_cmd: float | None = None  # last commanded speed [m/s]
    dv_sign: int = 0  # sign of the last speed change above DV_DEADBAND
    speed_reversals: int = 0
    w_sign: int = 0  # sign of the last turn-rate command above TURN_DEADBAND
    w_reversals: int = 0
    collided_with: dict[str, int] = field(default_factory=dict)  # contacts begun, per other body
    last: tuple[float, float, float] | None = None
    turn_sign: int = 0  # sign of the last heading rate above the dead band
    turn_reversals: int = 0  # times the heading rate changed sign (oscillation)
    best_distance: float = math.inf  # closest to the goal so far, in steps of STALL_PROGRESS [m]
    best_at: float = 0.0  # sim time of the last such step [s]
    longest_stall: float = 0.0  # [s]
    t_end: float = 0.0  # sim time of the last tick recorded [s]


class Metrics:
    def __init__(self, goals: Mapping[str, tuple[float, float]]) -> None:
        self.tracks = {aid: AgentTrack(goal=g) for aid, g in goals.items()}
        self._hash = hashlib.sha256()
        self.collisions = 0
        self.ticks = 0

    def _closest(self, ids: list[str], poses: Mapping[str, tuple[float, float, float]]) -> None:
        """Each agent's nearest approach to another so far (centre to centre [m]), by
        ``math.hypot`` of every pair that could lower either one's: a pair farther apart than
        both their closest approaches so far (by more than ``PAIR_SLACK``, far above the error
        of the squared distances that pick them) changes neither, and the mins are the same."""
        tracks = [self.tracks[a] for a in ids]
        if len(ids) <= PAIR_SCAN:
            pairs: Any = [(i, j) for i in range(len(ids)) for j in range(i + 1, len(ids))]
        else:
            xy = np.array([poses[a][:2] for a in ids])
            d2 = ((xy[:, None, :] - xy[None, :, :]) ** 2).sum(axis=2)
            m = np.array([tr.min_agent_distance for tr in tracks]) + PAIR_SLACK
            near = np.triu(d2 <= np.maximum.outer(m, m) ** 2, 1)
            pairs = zip(*np.nonzero(near), strict=True)
        for i, j in pairs:
            a, b = poses[ids[i]], poses[ids[j]]
            d = math.hypot(a[0] - b[0], a[1] - b[1])
            ta, tb = tracks[i], tracks[j]
            ta.min_agent_distance = min(ta.min_agent_distance, d)
            tb.min_agent_distance = min(tb.min_agent_distance, d)

    def record(
        self,
        t: float,
        dt: float,
        poses: Mapping[str, tuple[float, float, float]],
        clearances: Mapping[str, float],
        estimates: Mapping[str, tuple[float, ...]],
        collisions: Sequence[tuple[str, str]],
        sensed: Mapping[str, tuple[float, float, float]] | None = None,
        done: Mapping[str, bool] | None = None,
        commands: Mapping[str, tuple[float, float]] | None = None,
    ) -> None:
        """Account one tick ending at sim time ``t`` with the true poses after it. ``estimates``
        are the agents' estimates of their pose at the start of the tick, when they sensed, so
        they are scored against ``sensed``, the true poses then (default: ``poses``), and so is
        ``done``, each agent's claim in that tick to have reached its goal. ``commands``: the
        (v [m/s], w [rad/s]) each agent commanded for the tick, for the chattering counts."""
        sensed = poses if sensed is None else sensed
        self.ticks += 1
        ids = sorted(poses)
        for aid in ids:
            x, y, th = poses[aid]
            self._hash.update(struct.pack("<3q", *(round(v * 1e9) for v in (x, y, th))))
            tr = self.tracks[aid]
            if tr.last is not None:
                tr.path_length += math.hypot(x - tr.last[0], y - tr.last[1])
                rate = math.remainder(th - tr.last[2], math.tau) / dt
                if abs(rate) > TURN_DEADBAND:
                    sign = 1 if rate > 0 else -1
                    tr.turn_reversals += tr.turn_sign == -sign
                    tr.turn_sign = sign
            tr.last = (x, y, th)
            dist = math.hypot(x - tr.goal[0], y - tr.goal[1])
            tr.iae += dist * dt
            if tr.time_to_goal is None:
                tr.moving_time += dt
                if dist <= ARRIVE_RADIUS:
                    tr.time_to_goal = t
                if dist <= tr.best_distance - STALL_PROGRESS:
                    tr.best_distance, tr.best_at = dist, t
                tr.longest_stall = max(tr.longest_stall, t - tr.best_at)
            tr.t_end = t
            tr.min_clearance = min(tr.min_clearance, clearances[aid])
            if commands is not None and aid in commands:
                _chatter(tr, *commands[aid])
            if done is not None and done.get(aid):
                sx, sy, _ = sensed[aid]
                tr.false_done |= math.hypot(sx - tr.goal[0], sy - tr.goal[1]) > ARRIVE_RADIUS
            if len(estimates.get(aid, ())) >= 2:
                ex, ey = estimates[aid][0], estimates[aid][1]
                sx, sy, sth = sensed[aid]
                tr.loc_sq += (ex - sx) ** 2 + (ey - sy) ** 2
                if math.hypot(ex - sx, ey - sy) > LOC_TOLERANCE:
                    tr.loc_lost_time += dt
                if len(estimates[aid]) >= 3:
                    tr.heading_sq += math.remainder(estimates[aid][2] - sth, math.tau) ** 2
                tr.loc_n += 1
        self._closest(ids, poses)
        for pair in collisions:
            self.collisions += 1
            for name in pair:
                if name in self.tracks:
                    self.tracks[name].collisions += 1
                    (other,) = [n for n in pair if n != name] or [name]
                    with_ = self.tracks[name].collided_with
                    with_[other] = with_.get(other, 0) + 1

    @property
    def trajectory_sha256(self) -> str:
        return self._hash.hexdigest()

    def agents(self) -> dict[str, dict[str, object]]:
        out: dict[str, dict[str, object]] = {}
        for aid, tr in sorted(self.tracks.items()):
            out[aid] = {
                "arrived": tr.time_to_goal is not None,
                "time_to_goal": tr.time_to_goal,
                "path_length": tr.path_length,
                "min_clearance": _finite(tr.min_clearance),
                "min_agent_distance": _finite(tr.min_agent_distance),
                "collisions": tr.collisions,
                "iae": tr.iae,
                "avg_speed": tr.path_length / tr.moving_time if tr.moving_time > 0 else 0.0,
                # oscillation: heading-rate sign changes (beyond a dead band) per metre driven
                "oscillation": tr.turn_reversals / tr.path_length if tr.path_length > 0 else 0.0,
                "stalled": tr.time_to_goal is None and tr.t_end - tr.best_at >= STALL_WINDOW,
                "longest_stall": tr.longest_stall,
                "loc_rmse": math.sqrt(tr.loc_sq / tr.loc_n) if tr.loc_n else None,
                "heading_rmse_deg": math.degrees(math.sqrt(tr.heading_sq / tr.loc_n)) if tr.loc_n else None,
                "net": {**tr.net, "links": expand(tr.links), "transport": tr.transport},
                "crashed_at": tr.crashed_at,
                "rejected": dict(tr.rejected),
                # absolute position fixes the agent's gate let in and kept out, and how often it
                # re-initialised on the fix after a run of rejections (agents.localization)
                # the planner's wall time per call [ms], mean and longest (measured: not reproducible)
                "plan_ms": tr.plan[1] / tr.plan[0] / 1000.0 if tr.plan[0] else None,
                "plan_ms_max": tr.plan[2] / 1000.0 if tr.plan[0] else None,
                "fix_accepted": tr.fixes.get("accepted", 0),
                "fix_rejected": tr.fixes.get("rejected", 0),
                "fix_recoveries": tr.fixes.get("recovered", 0),
                "loc_lost_time": tr.loc_lost_time,
                # chattering: commanded speed-change and turn-rate sign changes per metre driven
                "chatter_v": tr.speed_reversals / tr.path_length if tr.path_length > 0 else 0.0,
                "chatter_w": tr.w_reversals / tr.path_length if tr.path_length > 0 else 0.0,
                # contacts begun with each other body: another agent, a mover (person), a wall
                "collided_with": dict(sorted(tr.collided_with.items())),
                "false_done": tr.false_done,
                "final_pose": list(tr.last) if tr.last else None,
            }
        return out


def _chatter(tr: AgentTrack, v: float, w: float) -> None:
    """Count one tick's command (v [m/s], w [rad/s]) into the reversal counters."""
    if tr.v_cmd is not None and abs(v - tr.v_cmd) > DV_DEADBAND:
        sign = 1 if v > tr.v_cmd else -1
        tr.speed_reversals += tr.dv_sign == -sign
        tr.dv_sign = sign
    tr.v_cmd = v
    if abs(w) > TURN_DEADBAND:
        sign = 1 if w > 0 else -1
        tr.w_reversals += tr.w_sign == -sign
        tr.w_sign = sign


def _finite(v: float) -> float | None:
    return v if math.isfinite(v) else None
