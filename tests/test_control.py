"""Tests for agents/control.py: the Aicardi et al. (1995) Lyapunov pose controller."""

from __future__ import annotations

import itertools
import math
import warnings

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agents.control import (
    ControllerParams,
    Pose,
    Target,
    aicardi,
    lookahead_target,
    make_controller,
    unicycle_step,
    wrap,
)

UNSATURATED = ControllerParams(v_max=1e9, w_max=1e9)
PAPER = ControllerParams()
angles = st.floats(-math.pi, math.pi)
coords = st.floats(-5.0, 5.0)


def v_increase_tol(v_prev: float) -> float:
    # Far below what a broken loop produces: k = 0 (dV/dt = -λγ cos²α e² only) already shows
    # discrete-time increases ~1e-6, k < 0 ~1e-2.
    return 1e-12 + 1e-9 * v_prev


def start_near(goal: Target, r: float, bearing: float, phi: float) -> Pose:
    return (goal[0] + r * math.cos(bearing), goal[1] + r * math.sin(bearing), phi)


def rollout(pose: Pose, goal: Target, params: ControllerParams, dt: float, t_end: float) -> list:
    """Closed loop until converged or t_end [s]; returns the controller outputs."""
    outs = []
    for _ in range(int(t_end / dt)):
        out = aicardi(pose, goal, params)
        outs.append(out)
        if out.converged:
            break
        pose = unicycle_step(pose, out.v, out.w, dt)
    return outs


# --- closed loop -----------------------------------------------------------------------------


@settings(max_examples=40, deadline=None)
@given(
    gx=coords, gy=coords, g_heading=angles,
    r=st.floats(0.05, 3.0), bearing=angles, phi=angles, dt=st.floats(2.5e-3, 5e-3),
)  # fmt: skip
def test_lyapunov_decreases_and_converges_without_saturation(
    gx: float, gy: float, g_heading: float, r: float, bearing: float, phi: float, dt: float
) -> None:
    goal = (gx, gy, g_heading)
    outs = rollout(start_near(goal, r, bearing, phi), goal, UNSATURATED, dt, t_end=35.0)
    for prev, cur in itertools.pairwise(outs):
        increase = cur.V - prev.V
        assert increase <= v_increase_tol(prev.V)
    assert all(o.scale == 1.0 for o in outs)
    final = outs[-1]
    assert final.converged
    assert final.e < UNSATURATED.tol_pos


@settings(max_examples=100, deadline=None)
@given(
    gx=coords, gy=coords, g_heading=st.one_of(st.none(), angles),
    r=st.floats(0.0, 4.0), bearing=angles, phi=angles,
)  # fmt: skip
def test_saturation_bounds_and_keeps_direction(
    gx: float, gy: float, g_heading: float | None, r: float, bearing: float, phi: float
) -> None:
    goal = (gx, gy, g_heading)
    pose = start_near(goal, r, bearing, phi)
    raw, sat = aicardi(pose, goal, UNSATURATED), aicardi(pose, goal, PAPER)
    assert abs(sat.v) <= PAPER.v_max * (1 + 1e-12)
    assert abs(sat.w) <= PAPER.w_max * (1 + 1e-12)
    if sat.converged:
        assert (sat.v, sat.w) == (0.0, 0.0)
        return
    assert sat.scale == pytest.approx(max(1.0, abs(raw.v) / PAPER.v_max, abs(raw.w) / PAPER.w_max))
    assert sat.v * sat.scale == pytest.approx(raw.v, rel=1e-12, abs=1e-12)
    assert sat.w * sat.scale == pytest.approx(raw.w, rel=1e-12, abs=1e-12)
    assert sat.v * raw.w - sat.w * raw.v == pytest.approx(0.0, abs=1e-9)  # same direction (u : ω)


@pytest.mark.parametrize(
    "start",
    [(-2.0, 0.0, 0.0), (0.0, 1.5, math.pi), (1.0, -1.0, -math.pi / 2), (0.3, 0.0, 0.0)],
)
def test_converges_with_paper_saturation(start: Pose) -> None:
    goal = (0.0, 0.0, 0.0)
    outs = rollout(start, goal, PAPER, dt=0.02, t_end=120.0)
    assert outs[-1].converged
    assert max(abs(o.v) for o in outs) <= PAPER.v_max * (1 + 1e-12)
    assert max(abs(o.w) for o in outs) <= PAPER.w_max * (1 + 1e-12)
    assert any(o.scale > 1.0 for o in outs)  # the limits were actually active
    for prev, cur in itertools.pairwise(outs):
        increase = cur.V - prev.V
        assert increase <= 1e-9 + 1e-6 * prev.V  # coarser dt: looser discretization slack


def test_no_goal_heading_stops_on_position_only() -> None:
    outs = rollout((1.0, 1.0, 2.5), (0.0, 0.0, None), PAPER, dt=0.02, t_end=120.0)
    assert all(o.theta == 0.0 for o in outs)
    assert outs[-1].converged and outs[-1].e < PAPER.tol_pos


# --- single evaluations ----------------------------------------------------------------------


def test_known_values() -> None:
    g = UNSATURATED.gamma
    straight = aicardi((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), UNSATURATED)
    assert (straight.v, straight.w, straight.e, straight.alpha, straight.theta) == (g, 0.0, 1.0, 0.0, 0.0)
    assert math.isclose(straight.V, 0.5 * UNSATURATED.lam)
    sideways = aicardi((0.0, 0.0, math.pi / 2), (1.0, 0.0, 0.0), UNSATURATED)
    assert sideways.alpha == pytest.approx(-math.pi / 2)
    assert sideways.v == pytest.approx(0.0, abs=1e-15)  # cos(α) = 0: turn in place
    assert sideways.w == pytest.approx(UNSATURATED.k * -math.pi / 2)
    # Goal frame rotated by θ_g: the same geometry seen from a turned goal gives the same errors.
    turned = aicardi((0.0, -1.0, math.pi / 2), (0.0, 0.0, math.pi / 2), UNSATURATED)
    assert (turned.e, turned.alpha, turned.theta) == pytest.approx((1.0, 0.0, 0.0), abs=1e-12)


def test_convergence_needs_heading_when_given() -> None:
    at_goal_wrong_heading = aicardi((0.0, 0.0, math.radians(10)), (0.0, 0.0, 0.0), PAPER)
    assert not at_goal_wrong_heading.converged
    assert at_goal_wrong_heading.w < 0.0  # turns back towards θ_g
    done = aicardi((0.01, 0.0, math.radians(2)), (0.0, 0.0, 0.0), PAPER)
    assert done.converged and (done.v, done.w) == (0.0, 0.0)
    any_heading = aicardi((0.01, 0.0, 3.0), (0.0, 0.0, None), PAPER)
    assert any_heading.converged and (any_heading.v, any_heading.w) == (0.0, 0.0)


# --- make_controller -------------------------------------------------------------------------


def test_make_controller_defaults_and_overrides_without_warning() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert make_controller({}) == ControllerParams()
        p = make_controller({"gamma": 0.4, "k": 0.8, "v_max": 0.3, "w_max": 2})  # k on the 2γ boundary
    assert p.v_max == 0.3 and p.w_max == 2.0 and isinstance(p.w_max, float)


def test_make_controller_unknown_key_suggests_nearest() -> None:
    with pytest.raises(ValueError, match=r"'gama'.*did you mean 'gamma'"):
        make_controller({"gama": 0.4})


@pytest.mark.parametrize("value", ["fast", None, True, math.nan, math.inf, [0.4]])
def test_make_controller_rejects_non_numeric(value: object) -> None:
    with pytest.raises(ValueError, match="'k'"):
        make_controller({"k": value})


@pytest.mark.parametrize(
    ("key", "value"),
    [("gamma", 0.0), ("k", -0.8), ("v_max", 0.0), ("w_max", -1.0), ("h", 0.0), ("lam", -0.1), ("e_l", -1.0)],
)
def test_make_controller_rejects_bad_gains(key: str, value: float) -> None:
    with pytest.raises(ValueError, match=f"'{key}'"):
        make_controller({key: value})


@pytest.mark.parametrize("override", [{"k": 0.7}, {"k": 1.0}, {"h": 0.9}, {"h": 1.0}])
def test_make_controller_warns_outside_stability_region(override: dict[str, float]) -> None:
    with pytest.warns(UserWarning, match="stability condition"):
        make_controller(override)


def test_zero_lam_and_e_l_are_allowed() -> None:
    p = make_controller({"lam": 0, "e_l": 0})
    assert (p.lam, p.e_l) == (0.0, 0.0)


# --- lookahead_target ------------------------------------------------------------------------


@pytest.mark.parametrize("heading", [0.7, None])
def test_lookahead_inside_e_l_returns_real_goal(heading: float | None) -> None:
    goal = (0.5, 0.5, heading)
    assert lookahead_target((0.0, 0.0, 0.0), goal, (0.0, 3.0), e_l=1.0) == goal


@settings(max_examples=100, deadline=None)
@given(px=coords, py=coords, bearing=angles, extra=st.floats(1e-3, 10.0), force_angle=angles,
       magnitude=st.floats(1e-3, 100.0), e_l=st.floats(0.1, 2.0))  # fmt: skip
def test_lookahead_outside_e_l_follows_force(
    px: float, py: float, bearing: float, extra: float, force_angle: float, magnitude: float, e_l: float
) -> None:
    goal = (px + (e_l + extra) * math.cos(bearing), py + (e_l + extra) * math.sin(bearing), None)
    force = (magnitude * math.cos(force_angle), magnitude * math.sin(force_angle))
    vx, vy, vh = lookahead_target((px, py, 0.3), goal, force, e_l)
    assert vh is not None
    assert math.hypot(vx - px, vy - py) == pytest.approx(e_l)
    assert wrap(vh - force_angle) == pytest.approx(0.0, abs=1e-9)
    assert wrap(math.atan2(vy - py, vx - px) - force_angle) == pytest.approx(0.0, abs=1e-9)


def test_lookahead_zero_force_uses_goal_direction() -> None:
    assert lookahead_target((1.0, 1.0, 0.0), (1.0, 4.0, 0.0), (0.0, 0.0), 1.0) == pytest.approx(
        (1.0, 2.0, math.pi / 2)
    )


def test_lookahead_disabled_by_zero_e_l() -> None:
    assert lookahead_target((0.0, 0.0, 0.0), (9.0, 0.0, 1.0), (0.0, 1.0), 0.0) == (9.0, 0.0, 1.0)


# --- wrap and unicycle_step ------------------------------------------------------------------


def test_wrap_edges() -> None:
    assert wrap(math.pi) == math.pi and wrap(-math.pi) == math.pi and wrap(3 * math.pi) == math.pi
    assert wrap(0.0) == 0.0 and wrap(2 * math.pi + 0.1) == pytest.approx(0.1)


@given(st.floats(-1e4, 1e4))
def test_wrap_range_and_equivalence(a: float) -> None:
    w = wrap(a)
    assert -math.pi < w <= math.pi
    assert math.cos(w) == pytest.approx(math.cos(a), abs=1e-9)
    assert math.sin(w) == pytest.approx(math.sin(a), abs=1e-9)


def test_unicycle_step_straight_turn_and_circle() -> None:
    assert unicycle_step((0.0, 0.0, 0.0), 1.0, 0.0, 2.0) == (2.0, 0.0, 0.0)
    assert unicycle_step((1.0, 2.0, 0.0), 0.0, 1.0, 0.5) == (1.0, 2.0, 0.5)
    quarter = unicycle_step((0.0, 0.0, 0.0), 1.0, 1.0, math.pi / 2)  # radius 1, centre (0, 1)
    assert quarter == pytest.approx((1.0, 1.0, math.pi / 2))
    circle = unicycle_step((0.3, -0.2, 1.0), 2.0, 4.0, 2 * math.pi / 4)
    assert circle == pytest.approx((0.3, -0.2, 1.0), abs=1e-12)


@given(v=st.floats(-1.0, 1.0), w=st.floats(-3.0, 3.0), phi=angles)
def test_unicycle_step_matches_fine_integration(v: float, w: float, phi: float) -> None:
    exact = unicycle_step((0.0, 0.0, phi), v, w, 1.0)
    pose = (0.0, 0.0, phi)
    n = 2000
    for _ in range(n):  # midpoint rule on a fine grid
        x, y, h = pose
        mid = h + 0.5 * w / n
        pose = (x + v / n * math.cos(mid), y + v / n * math.sin(mid), h + w / n)
    assert exact[:2] == pytest.approx(pose[:2], abs=1e-6)
    assert wrap(exact[2] - pose[2]) == pytest.approx(0.0, abs=1e-9)
