"""Depth camera: column geometry (comms.camera) and ray casting / rendering (world.camera).

The ray caster is checked against pymunk's ``Space.segment_query_first`` on random worlds.
"""

from __future__ import annotations

import math

import numpy as np
import pymunk
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from comms.camera import column_angles, depth_is_axial
from world.camera import CameraSpec, cast_rays, render_depth

NOISELESS = CameraSpec(noise_coeff=0.0, dropout=0.0)


def _space(segments: np.ndarray, circles: np.ndarray) -> pymunk.Space:
    space = pymunk.Space()
    for x0, y0, x1, y1 in segments:
        space.add(pymunk.Segment(space.static_body, (x0, y0), (x1, y1), 0.0))
    for x, y, r in circles:
        body = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        body.position = (x, y)
        space.add(body, pymunk.Circle(body, r))
    return space


def _pymunk_dist(space: pymunk.Space, origin: np.ndarray, angle: float, max_dist: float) -> float:
    end = (origin[0] + max_dist * math.cos(angle), origin[1] + max_dist * math.sin(angle))
    hit = space.segment_query_first((origin[0], origin[1]), end, 0.0, pymunk.ShapeFilter())
    return math.inf if hit is None else hit.alpha * max_dist


def _world(seed: int, n_segments: int, n_circles: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Random segments and circles, a camera origin outside every circle, and an occluding robot.

    Returns origin (2,), segments (M, 4), circles (K, 3) [m]. One circle (another robot) stands
    between the camera and a wall so that it shadows part of it.
    """
    rng = np.random.default_rng(seed)
    origin = rng.uniform(-4.0, 4.0, 2)
    segments = rng.uniform(-6.0, 6.0, (n_segments, 4))
    circles = np.column_stack([rng.uniform(-6.0, 6.0, (n_circles, 2)), rng.uniform(0.1, 0.8, n_circles)])
    bearing = rng.uniform(-math.pi, math.pi)
    u = np.array([math.cos(bearing), math.sin(bearing)])
    n = np.array([-u[1], u[0]])
    robot = origin + rng.uniform(0.6, 1.5) * u
    wall_mid = origin + rng.uniform(2.0, 3.5) * u
    wall = np.concatenate([wall_mid - 1.5 * n, wall_mid + 1.5 * n])
    segments = np.vstack([segments, wall])
    circles = np.vstack([circles, [*robot, 0.2]])
    # The caller excludes the camera's own robot; a circle around the origin is a separate test.
    outside = np.hypot(circles[:, 0] - origin[0], circles[:, 1] - origin[1]) > circles[:, 2] + 1e-3
    return origin, segments, circles[outside]


@settings(max_examples=60, deadline=None, derandomize=True)
@given(
    seed=st.integers(0, 2**32 - 1),
    n_segments=st.integers(0, 40),
    n_circles=st.integers(0, 8),
    max_dist=st.floats(0.3, 12.0),
)
def test_cast_rays_agrees_with_pymunk(seed: int, n_segments: int, n_circles: int, max_dist: float) -> None:
    origin, segments, circles = _world(seed, n_segments, n_circles)
    rng = np.random.default_rng(seed + 1)
    angles = np.concatenate(
        [rng.uniform(-math.pi, math.pi, 150), column_angles(57.0, 64) + rng.uniform(-3, 3)]
    )
    got = cast_rays(origin, angles, segments, circles, max_dist)
    space = _space(segments, circles)
    expected = np.array([_pymunk_dist(space, origin, float(a), max_dist) for a in angles])
    assert got.shape == angles.shape
    assert np.array_equal(np.isinf(got), np.isinf(expected))
    finite = np.isfinite(expected)
    np.testing.assert_allclose(got[finite], expected[finite], rtol=0.0, atol=1e-6)


@settings(max_examples=60, deadline=None, derandomize=True)
@given(
    seed=st.integers(0, 2**32 - 1),
    fov=st.sampled_from([57.0, 120.0, 179.0, 360.0]),
    offset=st.floats(-1.6, 1.6),
)
def test_render_matches_unpruned_cast(seed: int, fov: float, offset: float) -> None:
    # render_depth prunes shapes outside the view sector; the image must not depend on that.
    # Looking at `offset` from the occluding robot puts it across the edges of the view.
    origin, segments, circles = _world(seed, 40, 8)
    heading = math.atan2(circles[-1, 1] - origin[1], circles[-1, 0] - origin[0]) + offset
    spec = CameraSpec(fov_deg=fov, columns=160, min_range=0.0, max_range=4.0, noise_coeff=0.0, dropout=0.0)
    depth = render_depth((origin[0], origin[1], heading), spec, segments, circles, None)
    a = column_angles(fov, 160)
    value = cast_rays(origin, heading + a, segments, circles, 20.0)
    if depth_is_axial(fov):
        value = value * np.cos(a)
    expected = np.where(value <= spec.max_range, value, 0.0)
    np.testing.assert_allclose(depth, expected, rtol=1e-6, atol=0.0)


def test_occluding_robot_shadows_wall() -> None:
    segments = np.array([[3.0, -2.0, 3.0, 2.0]])
    circles = np.array([[1.5, 0.0, 0.2]])
    got = cast_rays(np.zeros(2), np.array([0.0, 0.2, -0.2]), segments, circles, 5.0)
    np.testing.assert_allclose(got, [1.3, 3.0 / math.cos(0.2), 3.0 / math.cos(0.2)], atol=1e-12)


def test_no_hit_is_inf_and_max_dist_cuts() -> None:
    segments = np.array([[3.0, -2.0, 3.0, 2.0]])
    assert np.isinf(cast_rays(np.zeros(2), np.array([math.pi]), segments, None, 10.0)).all()
    assert np.isinf(cast_rays(np.zeros(2), np.array([0.0]), segments, None, 2.9)).all()
    assert cast_rays(np.zeros(2), np.array([0.0]), segments, None, math.inf)[0] == pytest.approx(3.0)
    assert np.isinf(cast_rays(np.zeros(2), np.array([0.0]), None, None, 5.0)).all()


def test_ray_from_inside_a_circle_passes_through_it() -> None:
    segments = np.array([[3.0, -2.0, 3.0, 2.0]])
    own = np.array([[0.05, 0.0, 0.2]])
    got = cast_rays(np.zeros(2), np.array([0.0]), segments, own, 5.0)
    assert got[0] == pytest.approx(3.0)


def test_bad_shapes_are_rejected() -> None:
    with pytest.raises(ValueError, match="segments"):
        cast_rays(np.zeros(2), np.zeros(3), np.zeros((2, 3)), None, 1.0)
    with pytest.raises(ValueError, match="origin"):
        cast_rays(np.zeros(3), np.zeros(3), None, None, 1.0)


# --- column geometry ---------------------------------------------------------------------------


def test_pinhole_columns() -> None:
    a = column_angles(57.0, 640)
    assert a.shape == (640,) and a.dtype == np.float64
    assert not a.flags.writeable
    assert np.all(np.diff(a) < 0.0)  # left to right
    np.testing.assert_allclose(a, -a[::-1], atol=1e-15)
    assert math.radians(28.0) < a[0] < math.radians(28.5)
    # Pinhole: equal steps in tan(angle), one pixel over the focal length.
    f = 320.0 / math.tan(math.radians(28.5))
    np.testing.assert_allclose(np.diff(np.tan(a)), -1.0 / f, rtol=1e-9)
    assert column_angles(57.0, 640) is a  # cached
    assert depth_is_axial(57.0)


def test_wide_columns_are_uniform() -> None:
    a = column_angles(360.0, 360)
    np.testing.assert_allclose(np.diff(a), -math.radians(1.0), atol=1e-12)
    assert a[0] == pytest.approx(math.radians(179.5)) and a[-1] == pytest.approx(math.radians(-179.5))
    assert not depth_is_axial(360.0) and not depth_is_axial(180.0)


@pytest.mark.parametrize("fov", [0.0, -10.0, 361.0])
def test_bad_fov_is_rejected(fov: float) -> None:
    with pytest.raises(ValueError, match="field of view"):
        column_angles(fov, 10)


# --- rendering ---------------------------------------------------------------------------------

WALL_AT_2 = np.array([[2.0, -5.0, 2.0, 5.0]])  # perpendicular to the x axis [m]


def test_flat_wall_gives_constant_axial_depth() -> None:
    depth = render_depth((0.0, 0.0, 0.0), NOISELESS, WALL_AT_2, None, None)
    assert depth.dtype == np.float32 and depth.shape == (640,)
    np.testing.assert_allclose(depth, 2.0, rtol=1e-6)
    # The ranges along the rays are not constant: z = range * cos(angle).
    a = column_angles(57.0, 640)
    ranges = cast_rays(np.zeros(2), a, WALL_AT_2, None, 5.0)
    np.testing.assert_allclose(ranges * np.cos(a), depth, rtol=1e-6)


def test_wide_camera_reports_range() -> None:
    spec = CameraSpec(fov_deg=360.0, columns=360, noise_coeff=0.0, dropout=0.0)
    depth = render_depth((0.0, 0.0, 0.0), spec, WALL_AT_2, None, None)
    a = column_angles(360.0, 360)
    expected = 2.0 / np.cos(a)
    valid = (np.cos(a) > 0.0) & (expected <= spec.max_range)
    np.testing.assert_allclose(depth[valid], expected[valid], rtol=1e-6)
    assert np.all(depth[~valid] == 0.0)


def test_pose_heading_turns_the_view() -> None:
    # Wall at y = 2 seen by a robot at (1, 0) heading +90°: same image as a wall at x = 1 ahead.
    wall = np.array([[-5.0, 2.0, 5.0, 2.0]])
    depth = render_depth((1.0, 0.0, math.pi / 2), NOISELESS, wall, None, None)
    np.testing.assert_allclose(depth, 2.0, rtol=1e-6)


@pytest.mark.parametrize("distance", [0.3, 0.49, 2.75, 3.5])
def test_out_of_range_reads_zero(distance: float) -> None:
    wall = np.array([[distance, -5.0, distance, 5.0]])
    assert np.all(render_depth((0.0, 0.0, 0.0), NOISELESS, wall, None, None) == 0.0)


def test_slanted_wall_zeroes_only_the_far_columns() -> None:
    wall = np.array([[1.0, 3.0, 4.0, -3.0]])  # axial depth grows to the right
    depth = render_depth((0.0, 0.0, 0.0), NOISELESS, wall, None, None)
    a = column_angles(57.0, 640)
    z = cast_rays(np.zeros(2), a, wall, None, 10.0) * np.cos(a)
    inside = (z >= 0.5) & (z <= 2.7)
    assert inside.any() and (~inside).any()
    np.testing.assert_allclose(depth[inside], z[inside], rtol=1e-6)
    assert np.all(depth[~inside] == 0.0)


def test_nothing_in_view_reads_zero() -> None:
    assert np.all(render_depth((0.0, 0.0, math.pi), NOISELESS, WALL_AT_2, None, None) == 0.0)


def test_own_circle_is_ignored() -> None:
    own = np.array([[0.0, 0.0, 0.18]])
    np.testing.assert_array_equal(
        render_depth((0.0, 0.0, 0.0), NOISELESS, WALL_AT_2, own, None),
        render_depth((0.0, 0.0, 0.0), NOISELESS, WALL_AT_2, None, None),
    )


def test_noise_sigma_matches_spec() -> None:
    spec = CameraSpec(dropout=0.0)
    rng = np.random.default_rng(7)
    frames = np.stack([render_depth((0.0, 0.0, 0.0), spec, WALL_AT_2, None, rng) for _ in range(40)])
    sigma = spec.noise_coeff * 2.0**2  # [m]
    assert np.all(frames > 0.0)
    assert np.std(frames) == pytest.approx(sigma, rel=0.10)
    assert abs(np.mean(frames) - 2.0) < 5.0 * sigma / math.sqrt(frames.size)


def test_dropout_rate() -> None:
    spec = CameraSpec(dropout=0.1)
    rng = np.random.default_rng(8)
    frames = np.stack([render_depth((0.0, 0.0, 0.0), spec, WALL_AT_2, None, rng) for _ in range(40)])
    assert np.mean(frames == 0.0) == pytest.approx(0.1, abs=0.01)


def test_same_seed_same_image_and_aligned_stream() -> None:
    spec = CameraSpec(dropout=0.05)
    a = render_depth((0.0, 0.0, 0.0), spec, WALL_AT_2, None, np.random.default_rng(3))
    b = render_depth((0.0, 0.0, 0.0), spec, WALL_AT_2, None, np.random.default_rng(3))
    c = render_depth((0.0, 0.0, 0.0), spec, WALL_AT_2, None, np.random.default_rng(4))
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    # What is hit must not change how many draws are taken.
    seen, blind = np.random.default_rng(5), np.random.default_rng(5)
    render_depth((0.0, 0.0, 0.0), spec, WALL_AT_2, None, seen)
    render_depth((0.0, 0.0, math.pi), spec, None, None, blind)
    assert seen.random() == blind.random()


def test_bad_spec_is_rejected() -> None:
    with pytest.raises(ValueError, match="min_range"):
        CameraSpec(min_range=3.0)
    with pytest.raises(ValueError, match="dropout"):
        CameraSpec(dropout=1.5)
