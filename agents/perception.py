"""Perception: the nearest obstacle point from the depth columns, held in memory (docs/algorithms.md §3).

The paper's perception [paper]: keep the depth columns inside the usable range (zero means "no
reading"; readings past 2.7 m are dropped), turn each column into a point in the robot frame,
reduce them to the single point nearest the robot centre, and hold that point, in world
coordinates (transformed with the *estimated* pose), until a closer point is seen or for a hold
time after it leaves the view. Without the hold the robot oscillates: the obstacle leaves the
narrow 57° view as the robot turns away from it and re-enters it as the robot turns back.

Each column already is the minimum depth over the image rows: the world renders a planar image,
one first-hit per column (``world/camera.py``). The camera sits at the robot centre, looking along
the heading.

Hold rule (the paper leaves the details open; this is the choice made here):

- a point held longer than ``hold_time`` after it was last seen is dropped first;
- when something is in view, its nearest point replaces the held one if it is at least as close
  to the robot (distance from the current estimated position) or if nothing is held;
- otherwise the held point is kept, and while anything is in view its time stamp is refreshed:
  a closer obstacle seen a moment ago is still the one to avoid while the view shows only farther
  things. The held point therefore expires only after ``hold_time`` with nothing in view (or is
  superseded as soon as the robot, moving away from it, sees something closer);
- ``hold_time = 0`` disables the hold: only the current nearest point is returned.
- ``track = True`` (our option, off by default; the dissertation holds a fixed point): the held
  point moves on at the velocity estimated from its successive sightings, so a person who leaves
  the narrow view while walking past is avoided where they are, not where they were last seen.
  A sighting within ``same_obstacle`` of the predicted point is the same obstacle; its velocity
  is the sighting-to-sighting velocity, averaged with the previous estimate from the third
  sighting on, capped at ``track_speed``; such a sighting always updates the track. Anything
  else seen starts a new track at rest.

What the robot avoids is that nearest point; what it shares is more: the obstacle's visible face
(the nearest point's surface in the range image, ``nearest_face``), held with it. A receiver on
the far side of the obstacle needs the extent, not the sender's nearest point, which lies on the
side facing the sender.

Pure functions of values; no world import (agents read only ``comms`` and numpy).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np


@dataclass(frozen=True)
class PerceptionParams:
    max_range: float = 2.7  # readings past this are dropped [paper] [m]
    min_range: float = 0.5  # nearer readings are not trusted (Kinect near limit) [m]
    hold_time: float = 1.0  # memory of the nearest point after it is last seen; 0 disables [s]
    same_obstacle: float = 0.3  # a seen point this close to the held one means it is still in view [m]
    map_margin: float = 0.25  # points this close to the known map are the map itself, not obstacles [m]
    face_points: int = 8  # most points of the nearest obstacle's visible face kept for sharing [-]
    face_gap: float = 0.15  # neighbouring columns farther apart than this belong to different things [m]
    track: bool = False  # the held point moves at its estimated velocity (our option) [-]
    track_speed: float = 1.5  # the fastest a tracked obstacle is believed to move [m/s]

    def __post_init__(self) -> None:
        if not (0.0 <= self.min_range < self.max_range):
            raise ValueError(
                "PerceptionParams needs 0 <= min_range < max_range, "
                f"got min_range={self.min_range!r}, max_range={self.max_range!r}"
            )
        if not self.hold_time >= 0.0:
            raise ValueError(f"PerceptionParams.hold_time must be >= 0 (0 disables), got {self.hold_time!r}")
        if self.face_points < 1:
            raise ValueError(f"PerceptionParams.face_points must be >= 1, got {self.face_points!r}")
        if not self.track_speed > 0.0:
            raise ValueError(f"PerceptionParams.track_speed must be > 0, got {self.track_speed!r}")


@dataclass(frozen=True)
class PerceptionState:
    """The held obstacle point; the default holds nothing."""

    point: tuple[float, float] | None = None  # held point, world frame [m]
    t_seen: float = -math.inf  # sim time the held point was last seen or refreshed [s]
    face: tuple[tuple[float, float], ...] = ()  # the held point's visible face, world frame [m]
    velocity: tuple[float, float] = (0.0, 0.0)  # the held point's estimated velocity (``track``) [m/s]
    t_fix: float = -math.inf  # sim time ``point`` was last actually seen [s]
    sightings: int = 0  # sightings of the held obstacle's track so far (``track``) [-]


def _moved(state: PerceptionState, t: float) -> tuple[tuple[float, float], tuple[tuple[float, float], ...]]:
    """The held point and face where its track puts them at ``t`` (where they were when not tracking)."""
    assert state.point is not None
    dt = t - state.t_fix
    vx, vy = state.velocity
    if dt <= 0.0 or (vx == 0.0 and vy == 0.0):
        return state.point, state.face
    dx, dy = vx * dt, vy * dt
    return (state.point[0] + dx, state.point[1] + dy), tuple((x + dx, y + dy) for x, y in state.face)


def _track(
    state: PerceptionState, seen: tuple[float, float], t: float, same: bool, params: PerceptionParams
) -> tuple[tuple[float, float], int]:
    """The track's velocity [m/s] and sightings after seeing ``seen`` at ``t``; ``same``: it lies
    within ``same_obstacle`` of where the track puts the held point. Anything else starts a new
    track at rest with one sighting."""
    if not params.track or not same or state.point is None or t <= state.t_fix:
        return (0.0, 0.0), 1
    dt = t - state.t_fix
    vx, vy = (seen[0] - state.point[0]) / dt, (seen[1] - state.point[1]) / dt
    if state.sightings > 1:  # the second sighting gives the first velocity; later ones average in
        vx, vy = 0.5 * (state.velocity[0] + vx), 0.5 * (state.velocity[1] + vy)
    speed = math.hypot(vx, vy)
    if speed > params.track_speed:
        vx, vy = vx * params.track_speed / speed, vy * params.track_speed / speed
    return (vx, vy), state.sightings + 1


@dataclass(frozen=True)
class Detection:
    """The obstacle point perception reports for this frame."""

    x: float  # world frame [m]
    y: float  # world frame [m]
    range: float  # distance from the robot's estimated position [m]
    t_seen: float  # sim time it was last seen [s]
    held: bool  # True when it is a remembered point, not this frame's nearest reading
    # its obstacle's visible face, what is shared [m]; not part of the detection's identity
    face: tuple[tuple[float, float], ...] = field(default=(), compare=False)


KnownDistance = Callable[[np.ndarray], np.ndarray]  # (N, 2) world points -> (N,) distance to the map [m]


def nearest_point(
    depth: np.ndarray,
    angles: np.ndarray,
    axial: bool,
    params: PerceptionParams,
    est_pose: tuple[float, float, float] | None = None,
    known: KnownDistance | None = None,
) -> tuple[float, float] | None:
    """Nearest valid column as a robot-frame point (x forward, y left) [m], or None."""
    seen = nearest_face(depth, angles, axial, params, est_pose, known)
    return None if seen is None else seen[0]


Local = tuple[float, float]  # robot frame, x forward, y left [m]


def nearest_face(
    depth: np.ndarray,
    angles: np.ndarray,
    axial: bool,
    params: PerceptionParams,
    est_pose: tuple[float, float, float] | None = None,
    known: KnownDistance | None = None,
) -> tuple[Local, tuple[Local, ...]] | None:
    """The nearest valid column and its obstacle's visible face, robot frame [m], or None.

    depth: (C,) float32 [m], 0 for no reading; axial depth z when ``axial``, else range.
    angles: (C,) robot-frame column angles [rad] (``comms.camera.column_angles``).
    known: with ``est_pose``, points within ``params.map_margin`` of the known map are dropped
    first: the camera reports what the map does not already hold (our choice; the map's own
    repulsion covers walls, and counting them twice would double it).

    The face is the run of neighbouring valid columns around the nearest one whose points are
    less than ``face_gap`` apart (one surface, as a range image segments), thinned to at most
    ``face_points`` points spread evenly from one end to the other, the nearest point included.
    """
    d = np.asarray(depth, dtype=np.float32)
    a = np.asarray(angles, dtype=np.float64)
    if d.shape != a.shape or d.ndim != 1:
        raise ValueError(f"depth and angles must be matching (C,) arrays, got {d.shape} and {a.shape}")
    # Compare in float32, the type the camera writes, so a reading exactly at a limit stays valid.
    valid = (d >= np.float32(params.min_range)) & (d <= np.float32(params.max_range)) & (d > 0.0)
    idx = valid.nonzero()[0]
    if idx.size == 0:
        return None
    v = d[idx].astype(np.float64)
    if axial:
        px, py = v, v * np.tan(a[idx])
    else:
        px, py = v * np.cos(a[idx]), v * np.sin(a[idx])
    if known is not None and est_pose is not None:
        ex, ey, eth = est_pose
        c, s = math.cos(eth), math.sin(eth)
        world = np.column_stack((ex + c * px - s * py, ey + s * px + c * py))
        keep = known(world) > params.map_margin
        if not keep.any():
            return None
        px, py, idx = px[keep], py[keep], idx[keep]
    k = int(np.argmin(px * px + py * py))
    # Neighbouring columns (no gap in the column index) closer than face_gap are one surface.
    joined = (np.diff(idx) == 1) & (np.hypot(np.diff(px), np.diff(py)) < params.face_gap)
    lo = k
    while lo > 0 and joined[lo - 1]:
        lo -= 1
    hi = k
    while hi < len(joined) and joined[hi]:
        hi += 1
    spread = np.linspace(lo, hi, min(params.face_points, hi - lo + 1)).round().astype(int)
    picks = sorted({*spread.tolist(), k})
    if len(picks) > params.face_points:  # the nearest point displaced one of the evenly spread ones
        picks.remove(min((p for p in picks if p != k), key=lambda p: abs(p - k)))
    face = tuple((float(px[i]), float(py[i])) for i in picks)
    return (float(px[k]), float(py[k])), face


def perceive(
    state: PerceptionState,
    depth: np.ndarray,
    angles: np.ndarray,
    axial: bool,
    est_pose: tuple[float, float, float],
    t: float,
    params: PerceptionParams,
    known: KnownDistance | None = None,
) -> tuple[PerceptionState, Detection | None]:
    """One perception step: the new state and the obstacle point to act on (None when none).

    depth: (C,) float32 [m]; angles: (C,) [rad]; axial: depth is axial z (pinhole) rather than range.
    est_pose: estimated (x [m], y [m], theta [rad]) world frame; t: sim time [s].
    """
    ex, ey, eth = (float(v) for v in est_pose)
    found = nearest_face(depth, angles, axial, params, (ex, ey, eth), known)
    seen: tuple[float, float] | None = None
    face: tuple[tuple[float, float], ...] = ()
    if found is not None:
        c, s = math.cos(eth), math.sin(eth)
        (lx, ly), local_face = found
        seen = (ex + c * lx - s * ly, ey + s * lx + c * ly)
        face = tuple((ex + c * fx - s * fy, ey + s * fx + c * fy) for fx, fy in local_face)

    if params.hold_time <= 0.0:
        if seen is None:
            return PerceptionState(), None
        seen_range = math.hypot(seen[0] - ex, seen[1] - ey)
        return PerceptionState(), Detection(seen[0], seen[1], seen_range, t, False, face)

    if state.point is not None and t - state.t_seen > params.hold_time:
        state = PerceptionState()
    held, held_face = (None, ()) if state.point is None else _moved(state, t)

    if seen is not None:
        seen_range = math.hypot(seen[0] - ex, seen[1] - ey)
        near = held is not None and math.hypot(seen[0] - held[0], seen[1] - held[1]) <= params.same_obstacle
        if held is None or seen_range <= math.hypot(held[0] - ex, held[1] - ey) or (params.track and near):
            velocity, sightings = _track(state, seen, t, near, params)
            return PerceptionState(seen, t, face, velocity, t, sightings), Detection(
                seen[0], seen[1], seen_range, t, False, face
            )
        # Something farther is in view: the closer held point is still the one to avoid. It
        # counts as still in view (refreshed) only when the point seen is near it; otherwise a
        # wall seen farther away would keep a person's old position alive for ever.
        t_held = t if near else state.t_seen
        return replace(state, t_seen=t_held), Detection(
            held[0], held[1], math.hypot(held[0] - ex, held[1] - ey), t_held, True, held_face
        )

    if held is None:
        return PerceptionState(), None
    return state, Detection(
        held[0], held[1], math.hypot(held[0] - ex, held[1] - ey), state.t_seen, True, held_face
    )
