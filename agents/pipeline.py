"""The agent's pure step: ``tick(state, sense, inbox, config) -> (state, outputs)``.

Localization -> perception -> knowledge -> planning -> control (docs/design.md "The agent pipeline").
No I/O here: ``agents.runtime`` feeds it decoded messages and publishes what it returns, so a
robot can be stepped in a test with no network.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from agents.config import AgentConfig
from agents.control import aicardi, lookahead_target
from agents.localization import EkfState, ekf_init, ekf_step, pose_of
from agents.perception import Detection, PerceptionState, perceive
from agents.planning import Plan, PlannerView
from agents.smoothing import smooth_force
from comms import messages
from comms.schema import TelemetryData


@dataclass(frozen=True)
class SharedPoints:
    points: np.ndarray  # (N, 2) world frame [m]
    seq: int
    t: float  # sim time the sender saw them [s]


@dataclass(frozen=True)
class AgentState:
    ekf: EkfState
    perception: PerceptionState = field(default_factory=PerceptionState)
    planner_memory: Mapping[str, object] | None = None
    # each peer's newest Pose message (its x, y, theta, radius, seq, the stamp t and the speed v)
    peers: Mapping[str, messages.Pose] = field(default_factory=dict)
    shared: Mapping[str, SharedPoints] = field(default_factory=dict)
    seq: int = -1  # last net sequence number published
    done: bool = False
    force: tuple[float, float] | None = None  # the filtered force the controller steered by last
    # camera = "all-points": the last frame's unknown camera points (world frame [m]) and when
    # they were seen [s], held for the sensor's hold_time when the view shows nothing unknown
    camera: tuple[np.ndarray, float] | None = None


@dataclass(frozen=True)
class Outputs:
    v: float  # [m/s]
    w: float  # [rad/s]
    est: tuple[float, float, float]
    done: bool
    net: tuple[messages.Pose | messages.Obstacle, ...]  # to publish this tick, in sequence order
    plan: Plan | None
    detection: Detection | None
    lyapunov: float


def initial_state(config: AgentConfig) -> AgentState:
    return AgentState(ekf=ekf_init(config.start, config.ekf), seq=config.resume_seq)


def _absorb(
    state: AgentState, inbox: Sequence[messages.Pose | messages.Obstacle], t: float, config: AgentConfig
) -> AgentState:
    """The newest pose and shared obstacle of each peer, those heard now included, less what is
    older than its time to live at ``t`` [s]. A Pose is kept as it came (frozen): nothing to build."""
    peers, shared = dict(state.peers), dict(state.shared)
    for m in inbox:
        if isinstance(m, messages.Pose):
            old = peers.get(m.sender)
            if old is None or m.seq > old.seq:
                peers[m.sender] = m
        else:
            old_s = shared.get(m.sender)
            if old_s is None or m.seq > old_s.seq:
                shared[m.sender] = SharedPoints(messages.unpack_f32(m.points, 2), m.seq, m.t)
    peer_ttl, obstacle_ttl = config.peer_ttl, config.obstacle_ttl
    peers = {k: p for k, p in peers.items() if t - p.t <= peer_ttl}
    shared = {k: s for k, s in shared.items() if t - s.t <= obstacle_ttl}
    return replace(state, peers=peers, shared=shared)


def _localize(
    state: AgentState, sense: messages.Sense, config: AgentConfig
) -> tuple[EkfState, tuple[float, float, float]]:
    ekf = ekf_step(
        state.ekf,
        gyro=sense.gyro,
        compass=sense.compass,
        odo_left=sense.odo_left,
        odo_right=sense.odo_right,
        fix=(sense.fix[0], sense.fix[1]) if sense.fix else None,
        dt=config.dt,
        params=config.ekf,
    )
    if config.localization == "truth" and sense.true_pose is not None:
        return ekf, (sense.true_pose[0], sense.true_pose[1], sense.true_pose[2])
    return ekf, pose_of(ekf)


NEAR_SLACK = 0.5  # [m] past the camera's reach and the map margin, a peer cannot be what it sees


def _known(
    agents: np.ndarray, est: tuple[float, float, float], config: AgentConfig
) -> Callable[[np.ndarray], np.ndarray]:
    """Distance from camera points to what the agent already knows: the map and its peers' bodies
    (``agents``: (M, 3) x, y, radius [m]). A point on a peer that is reporting its pose is that
    peer (repelled as an agent), not an unknown obstacle; when its messages stop, the camera is
    what still sees it. Only peers whose rim is within the camera's reach (plus the map margin and
    ``NEAR_SLACK``) of ``est`` take part: a farther one is farther than that from every camera
    point, so whether a point lies within the margin of what is known is the same with or without
    it (its distance is all the callers compare; beyond that reach a distance may be the map's
    where a far peer is nearer)."""
    distances = config.known_map.distances
    if len(agents):
        reach = config.camera_reach + config.perception.map_margin + NEAR_SLACK
        rim = np.hypot(agents[:, 0] - est[0], agents[:, 1] - est[1]) - agents[:, 2]
        agents = agents[rim <= reach]
    if not len(agents):
        return distances

    def known(points: np.ndarray) -> np.ndarray:
        d = np.hypot(points[:, None, 0] - agents[None, :, 0], points[:, None, 1] - agents[None, :, 1])
        return np.minimum(distances(points), (d - agents[None, :, 2]).min(axis=1))

    return known


def _scan(depth: np.ndarray, est: tuple[float, float, float], config: AgentConfig) -> np.ndarray:
    """(K, 2) world-frame points of every valid depth column this frame [m] (for ``PlannerView.scan``)."""
    d = depth.astype(np.float64)
    lim = config.perception
    ok = (d >= lim.min_range) & (d <= lim.max_range) & (d > 0.0)
    d, a = d[ok], config.angles[ok]
    px, py = (d, d * np.tan(a)) if config.axial else (d * np.cos(a), d * np.sin(a))
    c, s = np.cos(est[2]), np.sin(est[2])
    return np.column_stack((est[0] + c * px - s * py, est[1] + s * px + c * py))


def _camera_points(
    state: AgentState,
    depth: np.ndarray,
    est: tuple[float, float, float],
    t: float,
    config: AgentConfig,
    known: Callable[[np.ndarray], np.ndarray],
) -> tuple[AgentState, np.ndarray | None]:
    """``camera = "all-points"`` (the dissertation's eqs. 11-12): every camera point of this frame
    that is not the known map or a peer (as perception drops them), or, when there is none, the
    last frame's points for the sensor's hold time ("maintain the repulsion forces for a
    predefined time, in case it does not notice any more obstacles")."""
    pts = _scan(depth, est, config)
    if len(pts):
        pts = pts[known(pts) > config.perception.map_margin]
    if len(pts):
        return replace(state, camera=(pts, t)), pts
    held = state.camera
    if held is not None and t - held[1] <= config.perception.hold_time:
        return state, held[0]
    return replace(state, camera=None), None


def _nearest(points: np.ndarray, est: tuple[float, float, float]) -> np.ndarray:
    """(1, 2): the point of a peer's shared obstacle face nearest this robot. A shared obstacle
    repels like one's own held point: from its nearest point, once (``perception``)."""
    k = int(np.argmin(np.hypot(points[:, 0] - est[0], points[:, 1] - est[1])))
    return points[k : k + 1]


def tick(
    state: AgentState,
    sense: messages.Sense,
    inbox: Sequence[messages.Pose | messages.Obstacle],
    config: AgentConfig,
) -> tuple[AgentState, Outputs]:
    t = sense.t
    ekf, est = _localize(state, sense, config)
    state = _absorb(replace(state, ekf=ekf), inbox, t, config)
    depth = messages.unpack_f32(sense.depth)
    peers = sorted(state.peers.items())
    agents = np.array([[p.x, p.y, p.radius] for _, p in peers]).reshape(-1, 3)
    known = _known(agents, est, config)
    perception, detection = perceive(
        state.perception, depth, config.angles, config.axial, est, t, config.perception, known
    )
    state = replace(state, perception=perception)
    all_points = getattr(config.planner, "camera", "nearest") == "all-points"
    camera: np.ndarray | None = None
    if all_points:
        state, camera = _camera_points(state, depth, est, t, config, known)

    points = [_nearest(s.points, est) for _, s in sorted(state.shared.items()) if len(s.points)]
    if detection is not None and not all_points:  # with all points, eq. 13's reduction is not used
        points.append(np.array([[detection.x, detection.y]]))
    pts = np.vstack(points) if points else np.zeros((0, 2))
    velocities = None  # same rows as agents: world-frame velocity and the pose's stamp
    if getattr(config.planner, "uses_velocities", False):
        velocities = np.array(
            [[p.v * np.cos(p.theta), p.v * np.sin(p.theta), p.t] for _, p in peers]
        ).reshape(-1, 3)
    scan = _scan(depth, est, config) if getattr(config.planner, "uses_scan", False) else None

    plan: Plan | None = None
    goal = (*config.goal, config.goal_heading)
    v = w = lyap = 0.0
    done = state.done
    if not done:
        view = PlannerView(
            map=config.known_map,
            position=(est[0], est[1]),
            heading=est[2],
            goal=config.goal,
            points=pts,
            agents=agents,
            memory=state.planner_memory,
            t=t,
            velocities=velocities,
            scan=scan,
            camera_points=camera,
        )
        plan = config.planner.plan(view)
        force = smooth_force(state.force, plan.force, config.dt, config.controller.force_tau)
        state = replace(state, force=force)
        target = lookahead_target(est, goal, force, config.controller.e_l)
        out = aicardi(est, target, config.controller)
        at_goal = target[0] == goal[0] and target[1] == goal[1]
        done = at_goal and out.converged
        v, w, lyap = (0.0, 0.0, out.V) if done else (out.v, out.w, out.V)
        state = replace(state, planner_memory=plan.memory, done=done)

    net: list[messages.Pose | messages.Obstacle] = []
    seq = state.seq
    if config.communicates and not (done and config.silent_when_done):
        if sense.tick % config.pose_every == 0:
            seq += 1
            net.append(messages.Pose(config.id, seq, t, est[0], est[1], est[2], v, w, config.radius))
        if detection is not None and sense.tick % config.obstacle_every == 0:
            seq += 1
            face = detection.face or ((detection.x, detection.y),)
            net.append(messages.Obstacle(config.id, seq, detection.t_seen, messages.pack_f32(np.array(face))))
    state = replace(state, seq=seq)
    return state, Outputs(v, w, est, done, tuple(net), plan, detection, lyap)


def fix_counts(state: AgentState) -> dict[str, int]:
    """The filter's absolute-fix counters, as ``messages.Stats.fixes`` carries them."""
    e = state.ekf
    return {"accepted": e.fixes_accepted, "rejected": e.fixes_rejected, "recovered": e.recoveries}


def telemetry(
    out: Outputs,
    state: AgentState,
    *,
    sent: int,
    links: dict[str, tuple[int, ...]],
    rejected: dict[str, int],
    depth: bytes,
) -> TelemetryData:
    """The per-tick telemetry payload (``messages.Telemetry.data``), with the counts the
    receiving side keeps (``sent``, ``links``, ``rejected``) and the raw ``depth`` for the viewer."""
    plan = out.plan
    return TelemetryData(
        est=tuple(out.est),
        cmd=(out.v, out.w),
        V=out.lyapunov,
        done=out.done,
        peers={k: (p.x, p.y) for k, p in state.peers.items()},
        sent=sent,
        links=links,
        rejected=rejected,
        depth=depth,
        held=(out.detection.x, out.detection.y) if out.detection else None,
        forces={k: tuple(v) for k, v in plan.components.items()} if plan is not None else None,
        force=tuple(plan.force) if plan is not None else None,
        subgoal=tuple(plan.subgoal) if plan is not None else None,
    )
