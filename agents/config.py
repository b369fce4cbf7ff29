"""An agent's configuration, built from the world's config reply (``messages.Config``, whose
``agent`` and ``map`` are a ``comms.schema.AgentSetup`` and ``KnownMap`` on the wire).

The agent never reads the scenario file: everything it needs arrives over Zenoh, so it can run on
another host. Planner and controller parameters are validated here by their own factories.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np

from agents import fieldcache
from agents.control import ControllerParams, make_controller
from agents.localization import EkfParams
from agents.perception import PerceptionParams
from agents.planning import KnownMap, Planner, make_planner
from comms.camera import column_angles, depth_is_axial
from comms.loss import LinkSpec
from comms.schema import AgentSetup
from comms.schema import KnownMap as KnownMapSpec

_EKF_FIELDS = set(EkfParams.__dataclass_fields__)


@dataclass(frozen=True)
class AgentConfig:
    id: str
    seed: int
    dt: float  # [s]
    duration: float  # [s]
    peers: tuple[str, ...]
    start: tuple[float, float, float]
    goal: tuple[float, float]
    goal_heading: float | None
    radius: float  # [m]
    planner: Planner
    controller: ControllerParams
    ekf: EkfParams
    perception: PerceptionParams
    angles: np.ndarray  # (C,) column angles [rad]
    axial: bool
    localization: str
    communicates: bool
    pose_every: int  # publish a pose every this many ticks
    obstacle_every: int
    receive: Mapping[str, Mapping[str, LinkSpec]]  # peer -> topic -> link
    known_map: KnownMap
    silent_when_done: bool = True  # the paper's agent program ends at its goal: it stops sending
    resume_seq: int = -1  # on a rejoin: the last net sequence the world saw from this agent
    peer_ttl: float = 2.0  # [s] a peer pose older than this is forgotten [choice]
    obstacle_ttl: float = 1.0  # [s] a shared obstacle older than this is forgotten: the hold time

    @cached_property
    def camera_reach(self) -> float:
        """[m] the farthest a valid depth reading's point lies from the camera: the range limit,
        over the cosine of the widest column's angle when the depth is axial (inf past 87°)."""
        lim = float(self.perception.max_range)
        if not self.axial:
            return lim
        c = float(np.cos(np.abs(self.angles)).min()) if len(self.angles) else 1.0
        return lim / c if c > 0.05 else math.inf


def _every(rate: float, dt: float) -> int:
    return max(1, round(1.0 / (rate * dt))) if rate > 0 else 1 << 30


def from_config(
    setup: AgentSetup | Mapping[str, Any], known_map: KnownMapSpec | Mapping[str, Any]
) -> AgentConfig:
    """The agent's configuration from its setup and map, typed or as they travel (then checked:
    ``messages.DecodeError``). Raises ValueError (planner, controller) or KeyError (a spec that
    lacks a key)."""
    if not isinstance(setup, AgentSetup):
        setup = AgentSetup.from_wire(setup)
    if not isinstance(known_map, KnownMapSpec):
        known_map = KnownMapSpec.from_wire(known_map)
    a = setup.agent
    sensor, noise = a["sensor"], a["noise"]
    dt = setup.dt
    recovery = a.get("ekf", {})  # the recovery rule (world.kidnap.EkfSpec); absent: the defaults
    ekf = EkfParams(
        **{k: v for k, v in noise.items() if k in _EKF_FIELDS},
        **{k: v for k, v in recovery.items() if k in _EKF_FIELDS},
    )
    goal = (float(a["goal"][0]), float(a["goal"][1]))
    shared_hold = sensor["shared_hold"]
    resume = setup.resume  # present when the agent (re)joins a run already under way
    start = resume.pose if resume is not None else a["start"]
    return AgentConfig(
        id=a["id"],
        seed=setup.seed,
        dt=dt,
        duration=setup.duration,
        peers=setup.peers,
        start=tuple(float(v) for v in start),  # type: ignore[arg-type]
        resume_seq=resume.seq if resume is not None else -1,
        goal=goal,
        goal_heading=a.get("goal_heading"),
        radius=float(a["radius"]),
        planner=make_planner(a["planner"]),
        controller=make_controller(a["controller"]),
        ekf=ekf,
        perception=PerceptionParams(
            max_range=sensor["max_range"],
            min_range=sensor["min_range"],
            hold_time=sensor["hold_time"],
            track=bool(sensor["track"]),
            face_points=int(sensor["share_points"]),
        ),
        angles=column_angles(sensor["fov_deg"], sensor["columns"]),
        axial=depth_is_axial(sensor["fov_deg"]),
        localization=a["localization"],
        communicates=bool(a["communicates"]),
        pose_every=_every(setup.rates["pose"], dt),
        obstacle_every=_every(setup.rates["obstacle"], dt),
        receive={
            peer: {topic: LinkSpec(**_finite_range(spec)) for topic, spec in topics.items()}
            for peer, topics in setup.receive.items()
        },
        known_map=fieldcache.known_map(known_map.to_wire()),  # built once per map and machine
        # a point a peer shared is held like one's own nearest camera point [choice], unless
        # the scenario says how long to keep it
        obstacle_ttl=max(float(sensor["hold_time"] if shared_hold is None else shared_hold), dt),
    )


def _finite_range(spec: Mapping[str, Any]) -> dict[str, Any]:
    out = dict(spec)
    if out.get("range") is None:
        out["range"] = float("inf")
    return out
