"""Lyapunov pose controller for a unicycle (docs/algorithms.md §1).

Source: M. Aicardi, G. Casalino, A. Bicchi, A. Balestrino, "Closed loop steering of unicycle-like
vehicles via Lyapunov techniques", IEEE Robotics & Automation Magazine 2(1), 1995.

In the goal frame (origin at the goal, x-axis along the desired final heading) the robot is
described by the distance e, the direction θ of the robot-to-goal vector and the heading error α
with respect to that vector. The control

    u = γ cos(α) e
    ω = k α + γ cos(α) (sin(α)/α) (α + h θ)

gives, for V = ½ λ e² + ½ (α² + h θ²), dV/dt = -λ γ cos²(α) e² - k α² <= 0. Saturation scales u
and ω by one common factor, which divides dV/dt by a positive number and so keeps its sign.
Everything here is a pure function of values.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, fields
from numbers import Real

Pose = tuple[float, float, float]  # x [m], y [m], heading φ [rad]
Target = tuple[float, float, float | None]  # x [m], y [m], final heading [rad] or None (any)

_BOUNDARY_TOL = 1e-9  # relative slack on k >= 2γ: the paper's k = 0.8 sits on that boundary


@dataclass(frozen=True)
class ControllerParams:
    gamma: float = 0.4  # γ, gain on the forward speed [1/s]
    lam: float = 0.1  # λ, weight of e² in V only; it does not enter u or ω [1/m²]
    k: float = 0.8  # gain on the heading error [1/s]
    h: float = 1.5  # weight of θ² in V [-]
    v_max: float = 0.15  # [m/s]
    w_max: float = 1.0  # [rad/s]
    e_l: float = 1.0  # look-ahead distance; 0 disables the look-ahead [m]
    force_tau: float = 0.0  # force filter time constant (agents.smoothing), our option; 0: off [s]
    tol_pos: float = 0.02  # [m]
    tol_heading_deg: float = 3.0  # [deg]

    def __post_init__(self) -> None:
        for name in ("gamma", "k", "h", "v_max", "w_max", "tol_pos", "tol_heading_deg"):
            if not getattr(self, name) > 0:
                raise ValueError(f"controller parameter {name!r} must be > 0, got {getattr(self, name)!r}")
        for name in ("lam", "e_l", "force_tau"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"controller parameter {name!r} must be >= 0, got {getattr(self, name)!r}")
        g, k, h = self.gamma, self.k, self.h
        if not (h > 1 and k >= 2 * g * (1 - _BOUNDARY_TOL) and k < (h + 1) * g):
            warnings.warn(
                f"controller gains gamma={g}, k={k}, h={h} violate the stability condition "
                f"h > 1 and 2*gamma <= k < (h+1)*gamma (here [{2 * g}, {(h + 1) * g})): "
                "the closed loop may oscillate or converge slowly",
                stacklevel=3,
            )


def make_controller(params: Mapping[str, object]) -> ControllerParams:
    """Build validated controller parameters from a config mapping (e.g. a TOML table).

    Raises ValueError for unknown keys (suggesting the nearest known one), non-numeric or
    non-finite values and out-of-range gains; warns if the stability condition is violated.
    """
    known = [f.name for f in fields(ControllerParams)]
    values: dict[str, float] = {}
    for key, value in params.items():
        if key not in known:
            import difflib  # here: only the error needs it, not every agent's start-up

            near = difflib.get_close_matches(str(key), known, n=1)
            hint = f"; did you mean {near[0]!r}?" if near else ""
            raise ValueError(f"unknown controller parameter {key!r}{hint} (known: {', '.join(known)})")
        if isinstance(value, bool) or not isinstance(value, Real) or not math.isfinite(value):
            raise ValueError(f"controller parameter {key!r} must be a finite number, got {value!r}")
        values[key] = float(value)
    return ControllerParams(**values)


@dataclass(frozen=True)
class ControlOutput:
    v: float  # commanded forward speed, after saturation [m/s]
    w: float  # commanded turn rate, after saturation [rad/s]
    V: float  # Lyapunov function ½ λ e² + ½ (α² + h θ²) [-]
    e: float  # distance to the target [m]
    alpha: float  # heading error w.r.t. the line to the target [rad]
    theta: float  # direction of the robot-to-target vector in the goal frame [rad]
    scale: float  # common saturation factor s >= 1 (1 when converged) [-]
    converged: bool


def wrap(a: float) -> float:
    """Map an angle into (-π, π] [rad]."""
    r = math.remainder(a, 2 * math.pi)  # exact, in [-π, π]
    return r + 2 * math.pi if r <= -math.pi else r


def _sinc(a: float) -> float:
    """sin(a)/a, with its limit 1 at a = 0."""
    return 1.0 - a * a / 6.0 if abs(a) < 1e-6 else math.sin(a) / a


def aicardi(pose: Pose, target: Target, params: ControllerParams) -> ControlOutput:
    """One evaluation of the Aicardi controller (pure).

    With no target heading, the goal frame's x-axis is the robot-to-goal direction (so θ = 0)
    and the robot stops once e < tol_pos.
    """
    x, y, phi = pose
    gx, gy, heading = target
    dx, dy = gx - x, gy - y
    theta_g = math.atan2(dy, dx) if heading is None else heading
    c, s = math.cos(theta_g), math.sin(theta_g)
    dgx, dgy = c * dx + s * dy, -s * dx + c * dy  # d_G = R(-θ_g) (g - p)
    e = math.hypot(dgx, dgy)
    theta = 0.0 if heading is None else math.atan2(dgy, dgx)
    alpha = wrap(theta - (phi - theta_g))
    p = params
    V = 0.5 * p.lam * e * e + 0.5 * (alpha * alpha + p.h * theta * theta)

    converged = e < p.tol_pos and (
        heading is None or abs(wrap(phi - theta_g)) < math.radians(p.tol_heading_deg)
    )
    if converged:
        return ControlOutput(0.0, 0.0, V, e, alpha, theta, 1.0, True)

    cos_a = math.cos(alpha)
    u = p.gamma * cos_a * e  # [m/s]
    omega = p.k * alpha + p.gamma * cos_a * _sinc(alpha) * (alpha + p.h * theta)  # [rad/s]
    scale = max(1.0, abs(u) / p.v_max, abs(omega) / p.w_max)
    return ControlOutput(u / scale, omega / scale, V, e, alpha, theta, scale, False)


def lookahead_target(pose: Pose, goal: Target, force: tuple[float, float], e_l: float) -> Target:
    """The controller's target: the real goal within e_l [m], else a virtual goal.

    The virtual goal lies at distance e_l from the robot along the planner's resultant force
    (the goal direction if the force is ~0), with its heading along that direction. e_l <= 0
    disables the look-ahead.
    """
    x, y, _ = pose
    gx, gy, _ = goal
    dist = math.hypot(gx - x, gy - y)  # [m]
    if e_l <= 0 or dist <= e_l:
        return goal
    fx, fy = force
    if math.hypot(fx, fy) < 1e-12:
        fx, fy = gx - x, gy - y
    direction = math.atan2(fy, fx)  # [rad]
    return (x + e_l * math.cos(direction), y + e_l * math.sin(direction), direction)


def unicycle_step(pose: Pose, v: float, w: float, dt: float) -> Pose:
    """Exact integration of the unicycle over dt [s] with constant v [m/s] and w [rad/s].

    The robot moves along an arc; its chord has length v dt sinc(w dt / 2) along the mean
    heading φ + w dt / 2, which is exact and well conditioned for w -> 0.
    """
    x, y, phi = pose
    half = 0.5 * w * dt  # [rad]
    chord = v * dt * _sinc(half)  # [m]
    mid = phi + half
    return (x + chord * math.cos(mid), y + chord * math.sin(mid), wrap(phi + w * dt))
