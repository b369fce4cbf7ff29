"""The world process: the lockstep clock over Zenoh (docs/design.md "Time: lockstep by default").

Per tick k: publish one ``Sense`` per live agent (with every peer's watermark: the highest net
sequence it had published by the end of tick k-1), wait for every live agent's ``Command`` for
tick k (bounded; a late agent keeps its last command and is counted), step the physics, publish
the truth. The config queryable serves each agent its configuration and the known map.

Faults (tests/test_faults.py): an agent whose liveliness token disappears is marked
crashed and its robot stopped (the motor watchdog); one whose command misses the lockstep timeout
is marked stalled, its last command held for at most ``hold_limit`` of sim time and then zeroed,
and it is not waited for again until it answers in time; a crashed agent that comes back fetches
its config with a ``resume`` entry (tick, true pose, last sequence) and rejoins. Every such event
is listed in ``result.json`` ``events`` with the tick and the wall-clock time it was observed.
Commands that decode but are implausible (``world.guard``) are refused and counted by reason.
Each agent's statistics arrive apart, in its ``Stats`` (about once per simulated second, and
last just before it exits); the world keeps the newest per agent for ``result.json``, and on a
clean end waits for every agent's final one. A crashed agent's numbers are those of its newest
Stats, at most a second of simulated time old.
This module does only the I/O: who is in which state is ``world.roster``, the command intake and
the result's common part are ``world.lockstep`` (shared with the in-process runner), and the
config reply is a ``comms.schema.AgentSetup`` and ``KnownMap``.

Realtime mode (``mode = "realtime"``, docs/design.md "Time"): nobody waits for anybody. The world
ticks on the wall clock (``dt / speed`` per tick), publishes the Senses, takes the newest command
each agent has sent by the end of the period (any tick since its last one; one for an earlier
tick is counted late) and steps the physics. It listens on UDP as well as TCP on the same port,
and the config reply tells agents to carry their peer messages over UDP, best effort. A robot
whose newest command is older than ``hold_limit`` is stopped (the motor watchdog). Runs are
not reproducible in this mode: what arrives in time depends on the machine.
"""

from __future__ import annotations

import dataclasses
import json
import queue
import signal
import sys
import threading
import time
from array import array
from collections.abc import Callable
from typing import Any

import numpy as np
import zenoh

from comms import messages, session
from comms.keys import Keys
from comms.messages import M
from comms.osutil import write_atomic
from comms.schema import AgentSetup, KnownMap, Resume, SceneGeometry, Transport
from world import relay
from world.guard import CommandGuard, limits
from world.join import PREFIX, JoinTimeoutError, join_timeout, wait_for, wait_gone
from world.lockstep import STOP, Intake, run_result
from world.options import WorldOptions
from world.roster import Event, Roster
from world.scenario import Scenario, agent_config, scenario_to_dict
from world.sim import CommandIn, Sim

FINAL_STATS_WAIT = 2.0  # [s] wall, after the agents have left, for a final Stats still on its way
MAX_QUEUED = 4096  # plausible commands buffered between ticks; past this (a flood) dropped, counted


class WorldRuntime:
    def __init__(self, scenario: Scenario, opts: WorldOptions) -> None:
        self.scenario, self.opts = scenario, opts
        self.keys = Keys(opts.run)
        self.sim = Sim(scenario)
        self.ids = [a.id for a in scenario.agents]
        self.known = KnownMap.from_wire(self.sim.geometry.known())  # every agent's map
        self._configs: dict[str, bytes] = {}  # each agent's encoded first configuration (_on_config)
        self._cmds: queue.Queue[tuple[str, messages.Command]] = queue.Queue(MAX_QUEUED)
        hold_ticks = round(opts.hold_limit / self.sim.dt)  # a late agent's command is held this long
        # who is live, stalled, crashed...: tokens from Zenoh threads, transitions in the loop
        self.roster = Roster(self.ids, max(1, hold_ticks) if opts.realtime else hold_ticks)
        self._alive_lock = threading.Lock()  # guards the roster and the viewers
        self._count_lock = threading.Lock()
        self._joined = threading.Event()
        self._viewers: set[str] = set()
        self._viewers_joined = threading.Event()
        self.rejected: dict[str, int] = {}
        self.intake = Intake(self.sim)  # commands accepted, per agent, and what each robot drives by
        self._stats: dict[str, messages.Stats] = {}  # each agent's newest Stats (Zenoh threads)
        self._stats_lock = threading.Lock()
        self.overruns = 0  # realtime: ticks whose own work outlasted the period
        self.events: list[dict[str, Any]] = []  # crashes, rejoins, stalls, in order
        self.guard = CommandGuard(
            self.ids,
            {a.id: limits(a.controller) for a in scenario.agents},
            self.sim.geometry.bounds,
            realtime=opts.realtime,
        )
        # wall time per phase of the loop [s]: sensors+cameras+publish, waiting for commands
        # (the agents' pipelines and the messaging), physics+metrics, the peer messages' relay
        self.timing = {"sense": 0.0, "wait": 0.0, "physics": 0.0, "relay": 0.0}
        self._tick_wall = array("d")  # wall time of each tick [s], for percentiles
        self._stop = threading.Event()
        self.relay: relay.Relay | None = None  # lockstep: the agents' peer messages (world.relay)
        self._all_down_at: float | None = None  # monotonic [s] since every agent not done is down

    # -- callbacks (Zenoh threads)

    def _accept(
        self, sample: zenoh.Sample, kind: type[M], check: Callable[[str, M], str | None]
    ) -> tuple[str, M] | None:
        """An agent's message of ``kind``, decoded and checked here, in Zenoh's thread (a flood of
        garbage never fills a queue); None for a refused one, its reason counted."""
        aid = Keys.last_chunk(str(sample.key_expr))
        if aid not in self.intake.seqs:
            self._count("unknown-agent")
            return None
        try:
            msg = messages.decode(sample.payload.to_bytes(), kind)
        except messages.DecodeError as e:
            self._count(e.reason)
            return None
        reason = check(aid, msg)
        if reason is not None:
            self._count(reason)
            return None
        return aid, msg

    def _on_cmd(self, sample: zenoh.Sample) -> None:
        got = self._accept(sample, messages.Command, self.guard.check)
        if got is None:
            return
        try:
            self._cmds.put_nowait(got)
        except queue.Full:
            self._count("queue-full")

    def _on_stats(self, sample: zenoh.Sample) -> None:
        """Keep an agent's newest plausible ``Stats`` (by tick; a rejoined process's are newer)."""
        got = self._accept(sample, messages.Stats, self.guard.check_stats)
        if got is None:
            return
        aid, stats = got
        with self._stats_lock:
            old = self._stats.get(aid)
            if old is None or stats.tick >= old.tick:
                self._stats[aid] = stats

    def _finals_missing(self) -> bool:
        """Some agent that never crashed has not sent its final Stats yet (under the stats lock)."""
        final = {a for a, s in self._stats.items() if s.final}
        tracks = self.sim.metrics.tracks
        return any(a not in final and tracks[a].crashed_at is None for a in self.ids)

    def _on_alive(self, sample: zenoh.Sample) -> None:
        aid = Keys.last_chunk(str(sample.key_expr))
        if aid not in self.ids:
            self._count("unknown-agent-token")
            return
        with self._alive_lock:
            self.roster.token(aid, sample.kind == zenoh.SampleKind.PUT, self.sim.tick, time.time())
            if self.roster.joined():
                self._joined.set()

    def _on_viewer(self, sample: zenoh.Sample) -> None:
        vid = Keys.last_chunk(str(sample.key_expr))
        with self._alive_lock:
            if sample.kind == zenoh.SampleKind.PUT:
                self._viewers.add(vid)
            if len(self._viewers) >= self.opts.observers:
                self._viewers_joined.set()

    def _on_config(self, query: zenoh.Query) -> None:
        """An agent's configuration. Before the run starts each agent's is the same whenever it
        asks, so it is built once (about 10 ms at N = 100, its links to every peer): a hundred
        agents asking again while the first replies are still being built would otherwise queue
        more work than a loaded machine can serve, and none would get its reply in time."""
        aid = Keys.last_chunk(str(query.key_expr))
        if aid not in self.ids:
            return
        rejoin = self._joined.is_set()
        payload = None if rejoin else self._configs.get(aid)
        if payload is None:
            setup = AgentSetup.from_wire(agent_config(self.scenario, aid))
            if rejoin:  # start a fresh estimator where the robot is now
                tick, poses = self.sim.tick, self.sim.poses  # the tick's cached truth (never mid-step)
                setup = dataclasses.replace(setup, resume=Resume(tick, poses[aid], self.intake.seqs[aid]))
            if self.opts.realtime:  # peer traffic over UDP, where the agent reached us
                setup = dataclasses.replace(setup, transport=Transport("realtime"))
            payload = messages.encode(messages.Config(agent=setup.to_wire(), map=self.known.to_wire()))
            if not rejoin:
                self._configs[aid] = payload
        query.reply(self.keys.config(aid), payload)

    def _on_scene(self, query: zenoh.Query) -> None:
        geometry = SceneGeometry.from_wire(self.sim.geometry.to_dict()).to_wire()  # checked, same bytes
        scene = messages.Scene(geometry=geometry, scenario=scenario_to_dict(self.scenario))
        query.reply(self.keys.scene, messages.encode(scene))

    def _count(self, reason: str) -> None:
        with self._count_lock:  # from Zenoh threads and the loop
            self.rejected[reason] = self.rejected.get(reason, 0) + 1

    def _record(self, events: tuple[Event, ...]) -> None:
        """List the roster's events with the wall time each was observed."""
        for ev in events:
            wall = time.time() if ev.wall is None else ev.wall
            entry = {"tick": ev.tick, "agent": ev.agent, "event": ev.event, "wall": round(wall, 4)}
            self.events.append(entry)
            if ev.event == "crashed":
                track = self.sim.metrics.tracks[ev.agent]
                track.crashed_at = track.crashed_at if track.crashed_at is not None else ev.tick

    # -- the loop

    def run(self, on_tick: Callable[[int, float], None] | None = None) -> dict[str, Any]:
        opts, keys = self.opts, self.keys
        z = session.open_world_session(opts.endpoints, opts.multicast, opts.zenoh_config, opts.access)
        wall0 = time.monotonic()
        completed = False
        started = True  # False when the run never started: then there is no result to write
        try:
            z.declare_queryable(f"{keys.prefix}/config/*", self._on_config)
            z.declare_queryable(keys.scene, self._on_scene)
            z.declare_subscriber(keys.all_cmd, self._on_cmd)
            if not opts.realtime:  # lockstep: the agents' peer messages go out in one relay a tick
                net = z.declare_subscriber(keys.all_net, zenoh.handlers.FifoChannel(relay.QUEUE))
                pub = z.declare_publisher(keys.relay, congestion_control=zenoh.CongestionControl.BLOCK)
                self.relay = relay.Relay(net, pub, self.ids, self._count)
                self.relay.start()
            z.declare_subscriber(keys.all_stats, self._on_stats)
            z.liveliness().declare_subscriber(keys.all_alive("agent"), self._on_alive, history=True)
            token = z.liveliness().declare_token(keys.alive("world", "main"))
            block = zenoh.CongestionControl.BLOCK
            # the relay's and the Senses' publishers share priority and express (both the
            # defaults): the relay must precede the Senses on each agent's link (world.relay)
            sense_pub = {a: z.declare_publisher(keys.sense(a), congestion_control=block) for a in self.ids}
            truth_pub = z.declare_publisher(keys.truth)
            state_pub = z.declare_publisher(keys.state, congestion_control=block)
            if opts.observers:
                z.liveliness().declare_subscriber(keys.all_alive("viewer"), self._on_viewer, history=True)
            else:
                self._viewers_joined.set()
            timeout = join_timeout(len(self.ids), opts.join_timeout)
            if not wait_for(self._joined, timeout, self._stop) and not self._stop.is_set():
                with self._alive_lock:
                    missing = self.roster.missing()
                raise JoinTimeoutError(missing, timeout, total=len(self.ids))
            if not wait_for(self._viewers_joined, timeout, self._stop) and not self._stop.is_set():
                raise JoinTimeoutError([], timeout, what="the viewer bridge")
            wall0 = time.monotonic()
            if not self._stop.is_set():
                self._loop(sense_pub, truth_pub, on_tick)
            completed = not self._stop.is_set()
            state_pub.put(messages.encode(messages.RunState(phase="done", tick=self.sim.tick)))
            if completed:  # stopped: the launcher is stopping everyone; write the result now
                wait_gone(self.roster.anyone, self._alive_lock, 3.0, self._stop)
                # each agent puts its final Stats before it undeclares its token: in case the
                # token's going overtook it, a little more for those
                wait_gone(self._finals_missing, self._stats_lock, FINAL_STATS_WAIT, self._stop)
            token.undeclare()
        except JoinTimeoutError:
            started = False
            raise
        finally:
            result = self.result(completed, time.monotonic() - wall0)
            if opts.result is not None and started:
                write_atomic(opts.result, json.dumps(result, indent=2, sort_keys=True))
            if self.relay is not None:
                self.relay.close()
            z.close()
        return result

    def _loop(self, sense_pub: dict[str, zenoh.Publisher], truth_pub: zenoh.Publisher, on_tick: Any) -> None:
        """Per tick: Senses out, commands in (lockstep: wait for every one; realtime: whatever
        arrives within the period), physics, truth out."""
        sim, dt = self.sim, self.sim.dt
        realtime, speed = self.opts.realtime, self.opts.speed
        period = dt / speed if speed is not None else 0.0  # [s] wall per tick (realtime)
        n_ticks = round(self.scenario.duration / dt)
        seqs, last = self.intake.seqs, self.intake.last  # net watermarks; what each robot drives by
        pace0 = deadline = time.monotonic()
        clock = time.perf_counter
        while sim.tick < n_ticks and not self._stop.is_set():
            k = sim.tick
            t0 = clock()
            senses = sim.sense_all(seqs)  # one batched pass
            ts = clock()
            # before the Senses go out, the messages their watermarks name; after the cameras, so
            # the agents' Zenoh threads receiving it do not compete with them for the CPU
            if self.relay is not None:
                self.relay.publish(k)
            tr = clock()
            for a, payload in zip(self.ids, senses, strict=True):
                sense_pub[a].put(payload)
            t1 = clock()
            self.timing["relay"] += tr - ts  # zero in realtime
            if realtime:
                deadline += period
                if deadline < time.monotonic():  # behind: count it and go on afresh, no burst of ticks
                    self.overruns += 1
                    deadline = time.monotonic() + period
                got = self._collect_until(k, deadline)
            else:
                got = self._collect(k)
            self._account(k, got)
            t2 = clock()
            collisions = sim.step(last)
            t3 = clock()
            self.timing["sense"] += t1 - t0 - (tr - ts)
            self.timing["wait"] += t2 - t1
            self.timing["physics"] += t3 - t2
            # realtime: the world's own work (its waiting is the period's rest)
            self._tick_wall.append(t3 - t0 - (t2 - t1 if realtime else 0.0))
            self._publish_truth(truth_pub, collisions, on_tick)
            if self._finished(last):
                break
            if speed is not None and not realtime:
                lag = pace0 + sim.t / speed - time.monotonic()
                if lag > 0:
                    time.sleep(lag)

    def _publish_truth(self, truth_pub: zenoh.Publisher, collisions: Any, on_tick: Any) -> None:
        sim = self.sim
        truth = messages.Truth(
            tick=sim.tick,
            t=sim.t,
            poses=dict[str, tuple[float, ...]](sim.poses),
            movers=dict[str, tuple[float, ...]](sim.physics.mover_positions()),
            collisions=tuple(collisions),
        )
        truth_pub.put(messages.encode(truth))
        if on_tick is not None:
            on_tick(sim.tick, sim.t)

    def _finished(self, last: dict[str, CommandIn]) -> bool:
        """Every agent is done or down. With ``rejoin_wait``, a run whose agents not done are all
        down goes on for that long for one to come back: realtime ticks on (robots stopped);
        lockstep holds the clock until a token is back, so no simulated time passes unwatched."""
        with self._alive_lock:
            if not all(last[a].done or self.roster.down(a) for a in self.ids):
                self._all_down_at = None
                return False
        wait = self.opts.rejoin_wait
        if wait <= 0 or all(last[a].done for a in self.ids):
            return True
        now = time.monotonic()
        if self._all_down_at is None:
            self._all_down_at = now
        if self.opts.realtime:
            return now - self._all_down_at >= wait
        while not self._stop.is_set() and time.monotonic() - self._all_down_at < wait:
            with self._alive_lock:
                if self.roster.rejoining():
                    return False
            time.sleep(0.05)
        return True

    def _collect_until(self, k: int, deadline: float) -> set[str]:
        """Realtime: take every command that arrives before ``deadline`` (monotonic [s]); the
        newest per agent (by tick, then sequence) wins. Returns who was heard this period."""
        got: set[str] = set()
        while not self._stop.is_set() and time.monotonic() < deadline:
            item = self._next_command(deadline)
            if item is None:
                continue
            aid, cmd = item
            reason = self.intake.take_newest(aid, cmd, k, got)
            if reason is not None:
                self._count(reason)
        return got

    def _next_command(self, deadline: float) -> tuple[str, messages.Command] | None:
        """The next queued command, waiting until ``deadline`` (monotonic [s]) at the most."""
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            return None
        try:
            return self._cmds.get(timeout=min(remaining, 0.05))
        except queue.Empty:
            return None

    def _account(self, k: int, got: set[str]) -> None:
        """The roster's transitions after tick ``k``'s commands (``got`` answered): crashes,
        rejoins, stalls; the robots it says to stop are stopped (the motor watchdog)."""
        last = self.intake.last
        done = {a: last[a].done for a in got}
        with self._alive_lock:  # the tokens change in Zenoh's threads
            if self.opts.realtime:
                out = self.roster.account_realtime(k, got, done, self.intake.cmd_tick)
            else:
                out = self.roster.account(k, got, done)
        self.intake.late_commands += out.late
        for a in out.stop:
            last[a] = STOP
        self._record(out.events)

    def _collect(self, k: int) -> set[str]:
        """Wait for the commands for tick ``k`` of every live agent that is not stalled or
        crashed; returns who answered. A stalled agent is waited for again once it is heard from
        (it is catching up), a crashed one once its token has been back since before this
        tick's Sense went out (it has subscribed, so this Sense reached it)."""
        got: set[str] = set()
        deadline = time.monotonic() + self.opts.lockstep_timeout
        while self._awaited(k) - got and not self._stop.is_set() and time.monotonic() < deadline:
            item = self._next_command(deadline)
            if item is not None:
                self._take(*item, k, got)
        while True:  # commands already here from stalled or rejoined agents
            try:
                aid, cmd = self._cmds.get_nowait()
            except queue.Empty:
                break
            self._take(aid, cmd, k, got)
        return got

    def _awaited(self, k: int) -> set[str]:
        with self._alive_lock:
            return self.roster.awaited(k)

    def _take(self, aid: str, cmd: messages.Command, k: int, got: set[str]) -> None:
        """Take one decoded, plausible command if it is for this tick and in sequence."""
        if cmd.tick != k:  # alive again: a stalled one is waited for from the next tick on
            with self._alive_lock:
                self.roster.heard(aid, stale=cmd.tick < k)
        reason = self.intake.take(aid, cmd, k, got)
        if reason is not None:
            self._count(reason)

    def stop(self) -> None:
        self._stop.set()

    def _tick_percentiles(self) -> dict[str, float] | None:
        """Wall time per tick (sense + wait + physics, not pacing) [ms]: p50, p90, p99, max."""
        if not self._tick_wall:
            return None
        ms = np.frombuffer(self._tick_wall, dtype=np.float64) * 1e3
        p50, p90, p99 = np.percentile(ms, [50, 90, 99])
        return {"p50": float(p50), "p90": float(p90), "p99": float(p99), "max": float(ms.max())}

    def _agent_cpu(self) -> dict[str, float] | None:
        """The agents' CPU per tick by phase [µs], mean over those that reported it (their Stats)."""
        per = [
            {k: v / cpu["ticks"] for k, v in cpu.items() if k != "ticks"}
            for cpu in (t.cpu for t in self.sim.metrics.tracks.values())
            if cpu.get("ticks", 0) > 0
        ]
        if not per:
            return None
        return {k: sum(p.get(k, 0.0) for p in per) / len(per) for k in sorted(per[0])}

    def _rejected(self) -> dict[str, int]:
        with self._count_lock:
            return dict(sorted(self.rejected.items()))

    def result(self, completed: bool, wall_time: float) -> dict[str, Any]:
        with self._stats_lock:
            for aid, stats in self._stats.items():
                self.intake.stats(aid, stats)
        return dataclasses.replace(
            run_result(self.sim),
            run=self.opts.run,
            completed=completed,
            wall_time=wall_time,
            ticks_per_s=self.sim.tick / wall_time if wall_time > 0 else None,
            mode=self.opts.mode,
            late_commands=self.intake.late_commands,
            overruns=self.overruns,
            timing={k: v / max(1, self.sim.tick) * 1e6 for k, v in self.timing.items()},  # [us/tick]
            tick_ms=self._tick_percentiles(),
            agent_cpu=self._agent_cpu(),
            rejected=self._rejected(),
            commands=dict(self.intake.commands),
            events=tuple(self.events),
            config=scenario_to_dict(self.scenario),
        ).to_dict()


def serve(scenario: Scenario, opts: WorldOptions, on_tick: Callable[[int, float], None] | None = None) -> int:
    """Run the world until the scenario ends; SIGINT/SIGTERM stop it cleanly. Exit status."""
    rt = WorldRuntime(scenario, opts)

    def handler(signum: int, frame: object) -> None:
        rt.stop()

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
    try:
        result = rt.run(on_tick)
    except JoinTimeoutError as e:  # one line, never a traceback (the launcher relays it)
        print(f"{PREFIX}{e}", file=sys.stderr, flush=True)
        return 1
    return 0 if result["completed"] else 1
