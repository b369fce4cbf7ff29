"""Receding-horizon model predictive control of the unicycle, solved with CasADi's IPOPT.

Sources: J. A. E. Andersson, J. Gillis, G. Horn, J. B. Rawlings, M. Diehl, "CasADi: a software
framework for nonlinear optimization and optimal control", Math. Prog. Comp. 11, 2019; A. Wächter,
L. T. Biegler, "On the implementation of an interior-point filter line-search algorithm for
large-scale nonlinear programming", Math. Prog. 106, 2006 (IPOPT). The formulation is the usual
one for the unicycle (our choice of weights):

    min_{u, s}  Σ_{k=1..N} ‖p_k − g‖² + Σ_{k=0..N−1} (r_v (v_k − v_max)² + r_w ω_k²) + ρ Σ_j s_j²
    p_{k+1} = p_k + h v_k (cos(θ_k + h ω_k / 2), sin(θ_k + h ω_k / 2)),  θ_{k+1} = θ_k + h ω_k
    0 ≤ v_k ≤ v_max,  |ω_k| ≤ w_max,  s_j ≥ 0
    ‖p_k − o_j(k)‖² ≥ (r + r_j)² − s_j   for every obstacle j and step k = 1..N

(single shooting: the states are expressions of the controls). Obstacles o_j (discs):
- static, ``n_map`` slots: the nearest occupied known-map cell in each of ``n_map`` equal angular
  sectors around the robot within ``obstacle_range`` (a disc of the cell's half diagonal);
- the view's points (held camera point, peers' shared points), ``n_points`` nearest, radius
  ``point_radius``;
- peers, ``n_agents`` nearest, predicted at constant velocity: o_j(k) = p_j + v_j (age + k h)
  (``PlannerView.velocities``; age capped at ``peer_ttl``), radius their own.
Unused slots sit ``FAR`` (30 m) from the robot with radius 0 (farther would hurt IPOPT's
scaling). The slacks (one per obstacle, weight ρ) keep the problem
feasible when the robot starts inside a constraint (the known map is a grid, and a peer may come
closer than its radius sum); a constraint is then violated as little as the cost allows.

Warm start: the previous tick's controls shifted by one step (``Plan.memory``); the NLP is built
once per parameter set and cached. Output: the predicted position ``lead`` steps ahead becomes
the Plan's direction (``agents.planning.velocity.towards``); when that point is the robot's own
position (the MPC stands still), or, with ``stop_speed`` > 0, reaching it takes a mean speed below
``stop_speed``, the robot turns in place on the side of the first ω instead.
If IPOPT fails the first control of the returned iterate is still used (it is bounded).
Default N = 10, h = 0.2 s (2 s ahead).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any, ClassVar

import casadi as ca
import numpy as np

from agents.planning.base import Plan, PlannerView, check_fields, make_plan, register
from agents.planning.velocity import at_goal, goal_side, towards

FAR = 30.0  # an unused obstacle slot sits this far from the robot [m]


@functools.lru_cache(maxsize=8)
def _solver(
    n: int, h: float, n_static: int, n_dyn: int, v_max: float, w_max: float, weights: tuple[float, ...]
) -> tuple[Any, dict[str, np.ndarray]]:
    """(nlpsol, bounds) for the problem of the module doc; parameters x0, g, static, dynamic."""
    r_v, r_w, rho, radius = weights
    u = ca.SX.sym("u", 2, n)
    s = ca.SX.sym("s", n_static + n_dyn)
    par = ca.SX.sym("p", 3 + 2 + 3 * n_static + 5 * n_dyn)
    x, y, th = par[0], par[1], par[2]
    gx, gy = par[3], par[4]
    st = ca.reshape(par[5 : 5 + 3 * n_static], 3, n_static)
    dy_ = ca.reshape(par[5 + 3 * n_static :], 5, n_dyn)
    cost: Any = 0  # a CasADi expression once the first term is added
    cons = []
    for k in range(n):
        v, w = u[0, k], u[1, k]
        mid = th + h * w / 2
        x, y, th = x + h * v * ca.cos(mid), y + h * v * ca.sin(mid), th + h * w
        cost += (x - gx) ** 2 + (y - gy) ** 2 + r_v * (v - v_max) ** 2 + r_w * w**2
        for j in range(n_static):
            cons.append((x - st[0, j]) ** 2 + (y - st[1, j]) ** 2 - (radius + st[2, j]) ** 2 + s[j])
        for j in range(n_dyn):
            ox = dy_[0, j] + dy_[2, j] * (k + 1) * h
            oy = dy_[1, j] + dy_[3, j] * (k + 1) * h
            cons.append((x - ox) ** 2 + (y - oy) ** 2 - (radius + dy_[4, j]) ** 2 + s[n_static + j])
    cost += rho * ca.sumsqr(s)
    nlp: dict[str, Any] = {"x": ca.vertcat(ca.vec(u), s), "f": cost, "g": ca.vertcat(*cons), "p": par}
    opts: dict[str, Any] = {
        "ipopt.print_level": 0,
        "print_time": False,
        "ipopt.sb": "yes",
        "ipopt.max_iter": 60,
        "ipopt.tol": 1e-4,
        "ipopt.acceptable_tol": 1e-3,
    }
    solver = ca.nlpsol("mpc", "ipopt", nlp, opts)
    lbx = np.concatenate([np.tile([0.0, -w_max], n), np.zeros(n_static + n_dyn)])
    ubx = np.concatenate([np.tile([v_max, w_max], n), np.full(n_static + n_dyn, np.inf)])
    return solver, {"lbx": lbx, "ubx": ubx, "lbg": np.zeros(len(cons)), "ubg": np.full(len(cons), np.inf)}


@register("mpc")
@dataclass(frozen=True)
class Mpc:
    uses_velocities: ClassVar[bool] = True  # the pipeline fills PlannerView.velocities for it
    horizon: int = 10  # N, steps [-]
    step: float = 0.2  # h, step length [s]
    v_max: float = 0.15  # [m/s] the robot's
    w_max: float = 1.0  # [rad/s] the robot's
    radius: float = 0.25  # robot radius plus a 0.05 m margin [m]
    r_v: float = 1.0  # weight of (v − v_max)² [s²] (our choice)
    r_w: float = 0.01  # weight of ω² [m² s²] (our choice)
    rho: float = 1e4  # weight of the slacks [1/m²] (our choice)
    n_map: int = 8  # map obstacle slots: angular sectors [-]
    n_points: int = 2  # obstacle point slots [-]
    n_agents: int = 3  # peer slots [-]
    obstacle_range: float = 1.5  # map cells and points within this are obstacles [m]
    point_radius: float = 0.05  # [m]
    peer_ttl: float = 2.0  # a peer's pose is extrapolated at most this long [s]
    lead: int = 5  # the predicted position this many steps ahead gives the direction [-]
    stop_speed: float = 0.0  # a planner speed under this is a stop, a turn in place (ours; 0: off) [m/s]

    def __post_init__(self) -> None:
        check_fields(self)
        for name in ("horizon", "lead"):
            if getattr(self, name) < 1:
                raise ValueError(f"planner parameter {name!r} must be >= 1, got {getattr(self, name)!r}")
        if self.lead > self.horizon:
            raise ValueError(f"planner parameter 'lead' ({self.lead}) must be <= 'horizon' ({self.horizon})")
        for name in ("step", "v_max", "w_max", "obstacle_range"):
            if not getattr(self, name) > 0:
                raise ValueError(f"planner parameter {name!r} must be > 0, got {getattr(self, name)!r}")
        for name in (
            "radius",
            "r_v",
            "r_w",
            "rho",
            "point_radius",
            "peer_ttl",
            "n_map",
            "n_points",
            "n_agents",
            "stop_speed",
        ):
            if getattr(self, name) < 0:
                raise ValueError(f"planner parameter {name!r} must be >= 0, got {getattr(self, name)!r}")

    def obstacles(self, view: PlannerView) -> tuple[np.ndarray, np.ndarray]:
        """(static (n_map + n_points, 3) x, y, r; dynamic (n_agents, 5) x, y, vx, vy, r) [m, m/s]."""
        m, (px, py) = view.map, view.position
        half = math.ceil(self.obstacle_range / m.cell)
        occ = m.window(view.position, half)
        ii, jj = np.nonzero(occ > 0)
        jc = math.floor((px - m.origin[0]) / m.cell)
        ic = math.floor((py - m.origin[1]) / m.cell)
        cx = m.origin[0] + (jc - half + jj + 0.5) * m.cell
        cy = m.origin[1] + (ic - half + ii + 0.5) * m.cell
        d = np.hypot(cx - px, cy - py)
        keep = d <= self.obstacle_range
        cx, cy, d = cx[keep], cy[keep], d[keep]
        static = np.tile([px + FAR, py, 0.0], (self.n_map + self.n_points, 1))
        if len(d) and self.n_map:
            sector = ((np.arctan2(cy - py, cx - px) + math.pi) / (2 * math.pi) * self.n_map).astype(int)
            sector = np.minimum(sector, self.n_map - 1)
            for k in range(self.n_map):
                idx = np.flatnonzero(sector == k)
                if idx.size:
                    b = idx[np.argmin(d[idx])]
                    static[k] = (cx[b], cy[b], m.cell * math.sqrt(0.5))
        pts = view.points
        if len(pts) and self.n_points:
            dp = np.hypot(pts[:, 0] - px, pts[:, 1] - py)
            for slot, b in enumerate(np.argsort(dp, kind="stable")[: self.n_points]):
                if dp[b] <= self.obstacle_range:
                    static[self.n_map + slot] = (pts[b, 0], pts[b, 1], self.point_radius)
        dyn = np.tile([px + FAR, py, 0.0, 0.0, 0.0], (self.n_agents, 1))
        a, vel = view.agents, view.velocities
        if len(a) and self.n_agents:
            if vel is None or len(vel) != len(a):
                vel = np.column_stack([np.zeros((len(a), 2)), np.full(len(a), view.t)])
            age = np.clip(view.t - vel[:, 2], 0.0, self.peer_ttl)
            ax, ay = a[:, 0] + vel[:, 0] * age, a[:, 1] + vel[:, 1] * age
            da = np.hypot(ax - px, ay - py)
            for slot, b in enumerate(np.argsort(da, kind="stable")[: self.n_agents]):
                dyn[slot] = (ax[b], ay[b], vel[b, 0], vel[b, 1], a[b, 2])
        return static, dyn

    def solve(self, view: PlannerView) -> tuple[np.ndarray, np.ndarray, bool]:
        """(controls (N, 2), predicted positions (N, 2), solver success)."""
        n, n_s = self.horizon, self.n_map + self.n_points
        weights = (self.r_v, self.r_w, self.rho, self.radius)
        solver, bounds = _solver(n, self.step, n_s, self.n_agents, self.v_max, self.w_max, weights)
        static, dyn = self.obstacles(view)
        p = np.concatenate(
            [[*view.position, view.heading, *view.goal], static.ravel(), dyn.ravel()]
        )  # column-major reshape: one column per obstacle
        kept = (view.memory or {}).get("u")
        prev = np.array(kept, dtype=float) if isinstance(kept, tuple) else None
        if prev is not None and prev.shape == (n, 2):
            u0 = np.vstack([prev[1:], prev[-1:]])
        else:
            u0 = np.tile([self.v_max, 0.0], (n, 1))
        x0 = np.concatenate([u0.ravel(), np.zeros(n_s + self.n_agents)])
        sol = solver(x0=x0, p=p, **bounds)
        ok = bool(solver.stats()["success"])
        u = np.asarray(sol["x"]).ravel()[: 2 * n].reshape(n, 2)
        u = np.clip(u, [0.0, -self.w_max], [self.v_max, self.w_max])
        x, y, th = view.position[0], view.position[1], view.heading
        path = np.empty((n, 2))
        for k, (v, w) in enumerate(u.tolist()):
            mid = th + self.step * w / 2
            x, y, th = (
                x + self.step * v * math.cos(mid),
                y + self.step * v * math.sin(mid),
                th + self.step * w,
            )
            path[k] = (x, y)
        return u, path, ok

    def plan(self, view: PlannerView) -> Plan:
        if at_goal(view):
            return make_plan({}, view.goal, view.memory)
        u, path, ok = self.solve(view)
        q = path[self.lead - 1]
        memory = {"u": tuple(map(tuple, u.tolist())), "path": tuple(map(tuple, path.tolist())), "success": ok}
        speed = math.hypot(q[0] - view.position[0], q[1] - view.position[1]) / (self.lead * self.step)
        w0 = float(u[0, 1])
        side = w0 if abs(w0) > 1e-9 else goal_side(view)
        return towards(
            (float(q[0]), float(q[1])),
            view.position,
            view.heading,
            speed,
            self.stop_speed,
            side,
            memory=memory,
        )
