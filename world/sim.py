"""The world's simulation state, free of I/O: physics, on-board sensors, cameras, metrics.

The runtime (``world.runtime``) owns the clock and Zenoh; this module turns commands into the
next tick's truth and sensor readings, so it can also be stepped in one process by tests.
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from comms import messages
from world import maps
from world.camera import CameraSpec, render_depth
from world.kidnap import carried
from world.metrics import Metrics
from world.physics import AgentBody, Physics
from world.scenario import AgentSpec, Scenario
from world.sensing import BatchSensing
from world.sensors import OnboardSensors, Readings


def agent_rng(seed: int, agent: str, stream: int) -> np.random.Generator:
    """A generator for one of an agent's noise streams, a stable function of (seed, agent, stream)."""
    return np.random.default_rng([seed, zlib.crc32(agent.encode()), stream])


@dataclass(frozen=True)
class CommandIn:
    v: float  # [m/s]
    w: float  # [rad/s]
    est: tuple[float, ...]  # estimated pose
    done: bool


class Sim:
    def __init__(self, scenario: Scenario) -> None:
        self.scenario = scenario
        self.dt = scenario.world.dt
        self.geometry = maps.build(scenario)
        self.agents: dict[str, AgentSpec] = {a.id: a for a in scenario.agents}
        self.physics = Physics(
            self.geometry,
            [AgentBody(a.id, a.start, a.radius) for a in scenario.agents],
            scenario.movers,
            self.dt,
            scenario.world.substeps,
        )
        self.sensors = {
            a.id: OnboardSensors(a.noise, agent_rng(scenario.seed, a.id, 1), a.wheel_base, self.dt)
            for a in scenario.agents
        }
        self.cameras = {
            a.id: CameraSpec(
                fov_deg=a.sensor.fov_deg,
                columns=a.sensor.columns,
                max_range=a.sensor.max_range,
                min_range=a.sensor.min_range,
                noise_coeff=a.sensor.noise_coeff,
                dropout=a.sensor.dropout,
            )
            for a in scenario.agents
        }
        self._camera_rng = {a.id: agent_rng(scenario.seed, a.id, 2) for a in scenario.agents}
        self._segments = {a.id: self.geometry.segments(a.id) for a in scenario.agents}
        self._static_circles = {a.id: self.geometry.circles(a.id) for a in scenario.agents}
        self.metrics = Metrics({a.id: a.goal for a in scenario.agents})
        # a Sense carries the true distance to every peer only where it counts: for a link's
        # range limit; with none in the run (the default) it carries none (an N^2 a tick)
        comms = scenario.comms
        self.ranged = any(math.isfinite(c.link.range) for c in (comms.pose, comms.obstacle)) or any(
            "range" in o.link for o in comms.links
        )
        self.tick = 0
        self.t = 0.0  # sim time at the start of the current tick [s]
        self.prev = self.physics.poses()  # true poses at the start of the previous tick
        self._batch: BatchSensing | None = None  # built on first use of sense_all
        self._refresh()

    def _refresh(self) -> None:
        """Cache this tick's truth: pymunk attribute access is slow and every camera needs it."""
        self.poses = self.physics.poses()
        self._circles = self.physics.circles()  # agents in ``self.agents`` order, then movers
        self._row = {aid: i for i, aid in enumerate(self.agents)}

    def readings(self, aid: str) -> Readings:
        return self.sensors[aid].read(self.prev[aid], self.poses[aid], self.t)

    def depth(self, aid: str) -> np.ndarray:
        circles = np.delete(self._circles, self._row[aid], axis=0)
        static = self._static_circles[aid]
        if len(static):
            circles = np.vstack([circles, static])
        return render_depth(
            self.poses[aid], self.cameras[aid], self._segments[aid], circles, self._camera_rng[aid]
        )

    def sense(self, aid: str, watermarks: Mapping[str, int]) -> messages.Sense:
        r = self.readings(aid)
        truth = self.poses[aid] if self.agents[aid].localization == "truth" else None
        return messages.Sense(
            tick=self.tick,
            t=self.t,
            gyro=r.gyro,
            compass=r.compass,
            odo_left=r.odo_left,
            odo_right=r.odo_right,
            fix=r.fix,
            depth=messages.pack_f32(self.depth(aid)),
            watermarks=dict(watermarks),
            ranges={p: self.distance(aid, p) for p in watermarks} if self.ranged else {},
            true_pose=truth,
        )

    def sense_all(self, watermarks: Mapping[str, int]) -> list[bytes]:
        """Every agent's encoded ``Sense`` of this tick, in agent order, in one batched pass
        (``world.sensing``): for each agent the bytes ``messages.encode(self.sense(a, w))`` would
        give, ``w`` being its peers' entries of ``watermarks`` (which holds every agent's)."""
        if self._batch is None:
            self._batch = BatchSensing(self)
        return self._batch.encode(self, watermarks)

    def distance(self, a: str, b: str) -> float:
        """True centre-to-centre distance between two agents [m]."""
        (ax, ay, _), (bx, by, _) = self.poses[a], self.poses[b]
        return math.hypot(ax - bx, ay - by)

    def step(self, commands: Mapping[str, CommandIn]) -> list[tuple[str, str]]:
        """Apply one tick's commands, advance physics, account metrics; returns new collisions."""
        self.prev = self.poses
        self._kidnap()
        collisions = self.physics.step({aid: (c.v, c.w) for aid, c in commands.items()}, self.t)
        self.tick += 1
        self.t = self.tick * self.dt
        self._refresh()
        poses = self.poses
        self.metrics.record(
            self.t,
            self.dt,
            poses,
            {aid: self.physics.clearance(aid) for aid in poses},
            {aid: c.est for aid, c in commands.items()},
            collisions,
            self.prev,
            {aid: c.done for aid, c in commands.items()},
            {aid: (c.v, c.w) for aid, c in commands.items()},
        )
        return collisions

    def _kidnap(self) -> None:
        """Apply the scripted events due in this tick (``world.kidnap``) before the physics: the
        robot is moved, and the tick's start pose the sensors and metrics use moves with it, so
        the odometry and the gyro see only the physics' motion."""
        for ev in self.scenario.events:
            if self.t <= ev.time < self.t + self.dt - 1e-9:
                old = self.poses[ev.agent]
                new = ev.moved(old)
                self.physics.place(ev.agent, new)
                self.prev = {**self.prev, ev.agent: carried(self.prev[ev.agent], old, new)}
                self.metrics.tracks[ev.agent].last = new  # the jump is no path driven
