"""Perception: nearest point, world transform, and the hold (agents/perception.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agents.perception import (
    Detection,
    PerceptionParams,
    PerceptionState,
    nearest_point,
    perceive,
)
from comms.camera import column_angles, depth_is_axial
from world.camera import CameraSpec, render_depth

ANGLES = column_angles(57.0, 640)
P = PerceptionParams()
ORIGIN = (0.0, 0.0, 0.0)


def _depth(**columns: float) -> np.ndarray:
    """A frame of zeros with the given columns set: _depth(c320=1.0)."""
    d = np.zeros(640, dtype=np.float32)
    for key, value in columns.items():
        d[int(key[1:])] = value
    return d


def _centre(z: float) -> np.ndarray:
    """A frame whose only reading is z [m] in the two columns either side of the optical axis."""
    return _depth(c319=z, c320=z)


def test_nearest_is_by_distance_not_by_axial_depth() -> None:
    edge = 20  # about 26.7° off axis: z = 0.95 is 1.06 m away, farther than the 1.0 m ahead
    d = _depth(c320=1.0, **{f"c{edge}": 0.95})
    x, y = nearest_point(d, ANGLES, True, P)
    assert x == pytest.approx(1.0, rel=1e-6)
    assert y == pytest.approx(1.0 * math.tan(ANGLES[320]), rel=1e-6)


def test_axial_and_range_conversions() -> None:
    a = ANGLES[100]
    x, y = nearest_point(_depth(c100=2.0), ANGLES, True, P)
    assert (x, y) == pytest.approx((2.0, 2.0 * math.tan(a)))
    x, y = nearest_point(_depth(c100=2.0), ANGLES, False, P)
    assert (x, y) == pytest.approx((2.0 * math.cos(a), 2.0 * math.sin(a)))


def test_zero_and_out_of_range_columns_are_dropped() -> None:
    assert nearest_point(np.zeros(640, dtype=np.float32), ANGLES, True, P) is None
    assert nearest_point(_depth(c10=3.0, c20=0.3, c30=-1.0), ANGLES, True, P) is None
    # A float32 reading exactly at the limit is valid.
    assert nearest_point(_depth(c320=2.7), ANGLES, True, P) is not None
    state, det = perceive(PerceptionState(), np.zeros(640, np.float32), ANGLES, True, ORIGIN, 0.0, P)
    assert det is None and state.point is None


def test_world_transform_uses_estimated_pose() -> None:
    pose = (1.0, 2.0, math.pi / 2)
    _, det = perceive(PerceptionState(), _centre(1.5), ANGLES, True, pose, 3.0, P)
    assert det is not None and not det.held
    assert det.x == pytest.approx(1.0, abs=0.01)
    assert det.y == pytest.approx(3.5, abs=1e-6)
    assert det.range == pytest.approx(1.5, abs=1e-5)
    assert det.t_seen == 3.0


def test_hold_for_hold_time_then_drop() -> None:
    state, det = perceive(PerceptionState(), _centre(1.0), ANGLES, True, ORIGIN, 0.0, P)
    assert det is not None
    empty = np.zeros(640, dtype=np.float32)
    for t in (0.1, 0.5, 1.0):
        state, held = perceive(state, empty, ANGLES, True, (0.2, 0.0, 0.0), t, P)
        assert held == Detection(det.x, det.y, pytest.approx(0.8, abs=1e-5), 0.0, held=True)
    state, gone = perceive(state, empty, ANGLES, True, (0.2, 0.0, 0.0), 1.01, P)
    assert gone is None and state.point is None


def test_closer_point_replaces_held_one() -> None:
    state, _ = perceive(PerceptionState(), _centre(1.5), ANGLES, True, ORIGIN, 0.0, P)
    state, det = perceive(state, _centre(1.0), ANGLES, True, ORIGIN, 0.1, P)
    assert det is not None and not det.held
    assert det.x == pytest.approx(1.0) and det.t_seen == 0.1
    assert state.point == (det.x, det.y)


def test_farther_point_keeps_held_one_until_hold_time() -> None:
    state, first = perceive(PerceptionState(), _centre(1.0), ANGLES, True, ORIGIN, 0.0, P)
    far = _centre(2.0)  # something else, farther away: the held point is not refreshed by it
    for t in (0.5, 1.0):
        state, det = perceive(state, far, ANGLES, True, ORIGIN, t, P)
        assert det is not None and det.held
        assert (det.x, det.y) == (first.x, first.y) and det.t_seen == 0.0
    state, det = perceive(state, far, ANGLES, True, ORIGIN, 1.5, P)  # past hold_time: the far one
    assert det is not None and not det.held and det.x == pytest.approx(2.0, abs=0.05)


def test_point_near_the_held_one_keeps_it_in_view() -> None:
    state, first = perceive(PerceptionState(), _centre(1.0), ANGLES, True, ORIGIN, 0.0, P)
    for t in (0.5, 1.0, 1.5, 2.0):  # longer than hold_time: the same obstacle is still in view
        state, det = perceive(state, _centre(1.1), ANGLES, True, ORIGIN, t, P)
        assert det is not None and det.held and det.t_seen == t
        assert (det.x, det.y) == (first.x, first.y)


def test_held_point_compared_from_current_position() -> None:
    # Held 1.0 m ahead of the start; after backing off 1.0 m it is 2.0 m away, and a point 1.5 m
    # ahead of the new position (0.5 m beyond the held one) is now the nearer one.
    state, _ = perceive(PerceptionState(), _centre(1.0), ANGLES, True, ORIGIN, 0.0, P)
    state, det = perceive(state, _centre(2.5), ANGLES, True, (-1.0, 0.0, 0.0), 0.2, P)
    assert det is not None and det.held  # 2.5 m ahead is farther than 2.0 m
    state, det = perceive(state, _centre(1.5), ANGLES, True, (-1.0, 0.0, 0.0), 0.3, P)
    assert det is not None and not det.held and det.x == pytest.approx(0.5)


def test_hold_time_zero_disables_hold() -> None:
    p = PerceptionParams(hold_time=0.0)
    state, _ = perceive(PerceptionState(), _centre(1.0), ANGLES, True, ORIGIN, 0.0, p)
    state, det = perceive(state, _centre(2.0), ANGLES, True, ORIGIN, 0.1, p)
    assert det is not None and not det.held and det.x == pytest.approx(2.0)
    state, det = perceive(state, np.zeros(640, np.float32), ANGLES, True, ORIGIN, 0.1, p)
    assert det is None


def test_sees_the_nearest_point_of_a_rendered_obstacle() -> None:
    spec = CameraSpec(noise_coeff=0.0, dropout=0.0)
    pose = (1.0, 1.0, math.pi / 4)
    centre = (1.0 + 2.0 * math.cos(math.pi / 4), 1.0 + 2.0 * math.sin(math.pi / 4))
    depth = render_depth(pose, spec, None, np.array([[*centre, 0.3]]), None)
    _, det = perceive(PerceptionState(), depth, ANGLES, depth_is_axial(spec.fov_deg), pose, 0.0, P)
    assert det is not None
    assert det.range == pytest.approx(1.7, abs=1e-3)
    assert math.hypot(det.x - centre[0], det.y - centre[1]) == pytest.approx(0.3, abs=1e-3)


def test_bad_inputs_are_rejected() -> None:
    with pytest.raises(ValueError, match="hold_time"):
        PerceptionParams(hold_time=-1.0)
    with pytest.raises(ValueError, match="min_range"):
        PerceptionParams(min_range=3.0)
    with pytest.raises(ValueError, match="matching"):
        nearest_point(np.zeros(10, np.float32), ANGLES, True, P)


def _approach(params: PerceptionParams) -> tuple[PerceptionState, float]:
    """An obstacle seen dead ahead at 2.0, 1.9, 1.8, 1.7 m over 0.3 s (0.1 s apart), then gone."""
    state = PerceptionState()
    for i, z in enumerate((2.0, 1.9, 1.8, 1.7)):
        state, det = perceive(state, _centre(z), ANGLES, True, ORIGIN, 0.1 * i, params)
        assert det is not None and not det.held
    return state, 0.3


def test_tracked_point_moves_on_at_its_sighted_velocity() -> None:
    p = PerceptionParams(track=True)
    state, t = _approach(p)
    vx, vy = state.velocity
    assert vx == pytest.approx(-1.0, abs=0.15) and vy == pytest.approx(0.0, abs=0.05)  # 0.1 m per 0.1 s
    state, det = perceive(state, np.zeros(640, np.float32), ANGLES, True, ORIGIN, t + 0.5, p)
    assert det is not None and det.held
    assert det.x == pytest.approx(1.7 + 0.5 * vx) and det.range == pytest.approx(abs(det.x))
    assert all(fx == pytest.approx(det.x) for fx, _ in det.face)  # the face moves with it


def test_untracked_point_stays_where_it_was_seen() -> None:
    state, t = _approach(P)  # the dissertation's hold (the default): a fixed point
    assert state.velocity == (0.0, 0.0)
    _, det = perceive(state, np.zeros(640, np.float32), ANGLES, True, ORIGIN, t + 0.5, P)
    assert det is not None and det.held and det.x == pytest.approx(1.7)


def test_a_sighting_far_from_the_prediction_starts_a_new_track_at_rest() -> None:
    p = PerceptionParams(track=True)
    state, t = _approach(p)
    # Something 1.0 m ahead (0.6 m from where the track says the obstacle is now): another obstacle.
    state, det = perceive(state, _centre(1.0), ANGLES, True, ORIGIN, t + 0.1, p)
    assert det is not None and not det.held and state.velocity == (0.0, 0.0)


def test_tracked_speed_is_capped() -> None:
    p = PerceptionParams(track=True, track_speed=0.5, same_obstacle=0.5)
    state, _ = _approach(p)
    assert math.hypot(*state.velocity) == pytest.approx(0.5)
    with pytest.raises(ValueError, match="track_speed"):
        PerceptionParams(track_speed=0.0)
