"""The agent process: all of its Zenoh I/O around the pure ``pipeline.tick``.

It asks the world for its configuration (a queryable), then per tick: waits for its ``Sense``,
waits until it has heard every peer message up to the watermarks the world sent (bounded,
counted; in lockstep the world relays them, all of a tick's in one ``Relay`` sample), passes
them in sequence order through its receiver-side loss model, runs the pipeline,
and publishes its peer messages, then its ``Command`` (which carries its own latest sequence
number), then telemetry, only while someone subscribes to it (the publisher's Zenoh matching
status, read every tick: a viewer that joins late gets telemetry from the tick its subscription
reaches the agent on); about once per simulated second, at the tick it first reports done and
just before it exits, its ``Stats`` too (its message counts, ledger and refusals, for the result).
It exits when the world says the run is done (status 0) or when the world's liveliness token
disappears (status 1, also while it waits for its configuration).

Everything heard is decoded strictly and checked for plausibility (``agents.guard``): a Sense in
its Zenoh callback, peer messages in the main thread as it pumps their queue (``Inbox``); refusals
are counted by reason and reported in its ``Stats`` and in telemetry.
After a stall (SIGSTOP, then SIGCONT) the queued Senses are all valid and in order, and only the
newest is acted on.

Realtime mode (the world's config reply says so): the agent opens a second Zenoh session over
UDP, to the UDP twin of the endpoint it reached the world at, for its peer messages, published
best effort with congestion control DROP, and acts on every Sense as it comes, with whatever
peer messages have arrived by then: it waits for no watermark. Messages the UDP transport loses
show as sequence gaps, counted per sender in the ``transport`` entry of its Stats, beside the
links Zenoh reports in use.
"""

from __future__ import annotations

import queue
import signal
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

import zenoh

from agents import pipeline
from agents.config import AgentConfig, from_config
from agents.guard import Guard, Rejections
from agents.inbox import NET_QUEUE, Inbox
from agents.receiver import Receiver
from comms import messages, session
from comms.keys import TOPICS, Keys
from comms.loss import compact
from comms.schema import AgentSetup, KnownMap


class ConfigUnavailableError(RuntimeError):
    pass


class WorldUnreachableError(RuntimeError):
    pass


@dataclass(frozen=True)
class AgentOptions:
    run: str
    id: str
    connect: str  # the world's Zenoh endpoint
    config_timeout: float = 30.0  # [s] wall time to wait for the world's config reply
    watermark_timeout: float = 2.0  # [s] wall time to wait for peer messages before a tick
    zenoh_config: str | None = None
    access: str | None = None  # JSON overlay with this agent's Zenoh user and password (``run --secure``)


class AgentRuntime:
    def __init__(self, opts: AgentOptions) -> None:
        self.opts = opts
        self.keys = Keys(opts.run)
        self._sense: queue.Queue[messages.Sense] = queue.Queue()
        self._done = threading.Event()
        self._world_seen = threading.Event()
        self._world_gone = threading.Event()
        self._stop = threading.Event()
        self.rejections = Rejections()
        self._last_heard = -1  # tick of the last plausible Sense heard (Zenoh thread)
        self._inbox: Inbox | None = None
        self.watermark_timeouts = 0
        self.skipped_ticks = 0
        # this agent's main thread's CPU per phase of its ticks [µs], and the ticks (Stats.cpu_us)
        self.cpu_us = {"intake": 0.0, "pipeline": 0.0, "publish": 0.0, "other": 0.0, "ticks": 0.0}
        self._last: tuple[int, pipeline.AgentState] | None = None  # newest Sense's tick, state after it
        self.net_endpoint: str | None = None  # realtime: the world's UDP endpoint for peer traffic
        self.net_links: list[dict[str, str]] = []  # realtime: the peer-traffic links Zenoh reports
        self._net_session: zenoh.Session | None = None

    def _on_sense(self, sample: zenoh.Sample, guard: Guard) -> None:
        try:
            sense = messages.decode(sample.payload.to_bytes(), messages.Sense)
        except messages.DecodeError as e:
            self.rejections.add(e.reason)
            return
        reason = guard.sense(sense, self._last_heard)  # one Zenoh thread per subscriber: in order
        if reason is not None:
            self.rejections.add(reason)
            return
        self._last_heard = sense.tick
        self._sense.put(sense)

    def _on_state(self, sample: zenoh.Sample) -> None:
        try:
            st = messages.decode(sample.payload.to_bytes(), messages.RunState)
        except messages.DecodeError as e:
            self.rejections.add(e.reason)
            return
        if st.phase not in ("running", "done"):
            self.rejections.add("bad-phase")
        elif st.phase == "done" and st.tick < self._last_heard:
            self.rejections.add("stale-state")  # the world ends a run after the last Sense it sent
        elif st.phase == "done":
            self._done.set()

    def _on_world(self, sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.PUT:
            self._world_seen.set()
        else:
            self._world_gone.set()

    def fetch_config(self, z: zenoh.Session) -> AgentConfig:
        """The world's reply; waited for ``config_timeout`` while no world is seen, and for as
        long as the world lives once it is (a world busy starting a hundred agents on a loaded
        machine answers late; its own join timeout decides when the run gives up)."""
        deadline = time.monotonic() + self.opts.config_timeout
        while (
            (time.monotonic() < deadline or self._world_seen.is_set())
            and not self._stop.is_set()
            and not self._world_gone.is_set()
        ):
            for reply in z.get(self.keys.config(self.opts.id), timeout=1.0):
                if reply.ok is None:
                    continue
                try:
                    cfg = messages.decode(reply.ok.payload.to_bytes(), messages.Config)
                    setup, known = AgentSetup.from_wire(cfg.agent), KnownMap.from_wire(cfg.map)
                    config = from_config(setup, known)
                except messages.DecodeError as e:
                    why = f"the world's configuration reply is malformed: {e}"
                    raise ConfigUnavailableError(why) from None
                except (KeyError, TypeError, ValueError) as e:  # a spec the planner or controller refuses
                    why = f"missing {e}" if isinstance(e, KeyError) else str(e)
                    raise ConfigUnavailableError(f"the world's configuration is unusable: {why}") from None
                if setup.realtime:  # the world's UDP twin of what we reached
                    self.net_endpoint = session.as_udp(self.opts.connect)
                return config
            time.sleep(0.1)
        if self._world_gone.is_set():  # it gave up waiting for the run's agents, or it stopped
            raise ConfigUnavailableError(
                f"the world of run {self.opts.run!r} ended before agent {self.opts.id!r} joined"
            )
        raise ConfigUnavailableError(f"no configuration for agent {self.opts.id!r} of run {self.opts.run!r}")

    def run(self) -> int:
        opts, keys = self.opts, self.keys
        try:
            z = session.open_unless(
                self._stop,
                lambda: session.open_client_session(
                    opts.connect, opts.zenoh_config, opts.access, timeout=opts.config_timeout
                ),
            )
        except zenoh.ZError as e:
            why = str(e).split(" at /", 1)[0]  # drop the Rust source location
            raise WorldUnreachableError(f"cannot reach the world at {opts.connect}: {why}") from None
        if z is None:
            return 1  # stopped while connecting
        try:
            z.liveliness().declare_subscriber(keys.alive("world", "main"), self._on_world, history=True)
            config = self.fetch_config(z)
            guard = Guard(config)
            inbox = Inbox(opts.id, config.peers, guard)
            self._inbox = inbox
            net_pub = self._peer_traffic(z, inbox)  # first: no peer message predates the first Sense
            if net_pub is None:
                return 1  # stopped while connecting
            z.declare_subscriber(keys.sense(opts.id), lambda s: self._on_sense(s, guard))
            z.declare_subscriber(keys.state, self._on_state)
            block = zenoh.CongestionControl.BLOCK
            cmd_pub = z.declare_publisher(keys.cmd(opts.id), congestion_control=block)
            tele_pub = z.declare_publisher(keys.telemetry(opts.id))
            # reliable and blocking: the final Stats reaches the world before the token goes
            stats_pub = z.declare_publisher(
                keys.stats(opts.id), congestion_control=block, reliability=zenoh.Reliability.RELIABLE
            )
            token = z.liveliness().declare_token(keys.alive("agent", opts.id))
            status = self._loop(config, inbox, cmd_pub, net_pub, tele_pub, stats_pub)
            token.undeclare()
            return status
        finally:
            if self._net_session is not None:
                self._net_session.close()
            z.close()

    def _peer_traffic(self, z: zenoh.Session, inbox: Inbox) -> dict[str, zenoh.Publisher] | None:
        """Subscribe to the peers' messages and declare this agent's publishers: over ``z``,
        reliable, in lockstep (the peers' messages come in the world's ``Relay``); over a UDP
        session of their own, best effort, in realtime (each peer's samples directly).
        None when stopped while that session was connecting."""
        keys = self.keys
        if self.net_endpoint is None:  # the world relays the peers' messages: one sample a tick
            relayed = z.declare_subscriber(keys.relay, zenoh.handlers.FifoChannel(NET_QUEUE))
            inbox.attach(relayed, relayed=True)
            block = zenoh.CongestionControl.BLOCK  # same priority and express as the Command's
            return {  # publisher: the world must hear them before it (world.relay)
                t: z.declare_publisher(keys.net(t, self.opts.id), congestion_control=block) for t in TOPICS
            }
        endpoint, opts = self.net_endpoint, self.opts
        try:
            net = session.open_unless(
                self._stop,
                lambda: session.open_client_session(
                    endpoint, opts.zenoh_config, opts.access, timeout=opts.config_timeout
                ),
            )
        except zenoh.ZError as e:
            why = str(e).split(" at /", 1)[0]
            raise WorldUnreachableError(f"cannot reach the world at {endpoint}: {why}") from None
        if net is None:
            return None
        self._net_session = net
        self.net_links = [
            {"dst": str(link.get("dst")), "reliability": str(link.get("reliability"))}
            for link in session.links(net)
        ]
        inbox.attach(net.declare_subscriber(keys.all_net, zenoh.handlers.FifoChannel(NET_QUEUE)))
        return {
            t: net.declare_publisher(
                keys.net(t, self.opts.id),
                congestion_control=zenoh.CongestionControl.DROP,
                reliability=zenoh.Reliability.BEST_EFFORT,
            )
            for t in TOPICS
        }

    def _loop(
        self,
        config: AgentConfig,
        inbox: Inbox,
        cmd_pub: zenoh.Publisher,
        net_pub: dict[str, zenoh.Publisher],
        tele_pub: zenoh.Publisher,
        stats_pub: zenoh.Publisher,
    ) -> int:
        """Answer every Sense; publish ``Stats`` every simulated second, at the tick the agent
        first reports done, and as its last word on the way out (``final``)."""
        receiver = Receiver(config)
        realtime = self.net_endpoint is not None
        every = max(1, round(1.0 / config.dt))  # [ticks] between Stats (a simulated second)

        def publish_stats(final: bool) -> None:
            if self._last is None:
                return  # never acted on a Sense: nothing to report
            inbox.pump()  # what has come since the tick's wait is counted too
            tick, state = self._last
            transport = {"links": self.net_links, "lost": inbox.gaps()} if realtime else None
            stats = receiver.stats(tick, state, final, self.rejected, transport, self.cpu_us)
            stats_pub.put(messages.encode(stats))

        try:
            return self._steps(config, inbox, receiver, cmd_pub, net_pub, tele_pub, publish_stats, every)
        finally:
            publish_stats(True)

    def _steps(
        self,
        config: AgentConfig,
        inbox: Inbox,
        receiver: Receiver,
        cmd_pub: zenoh.Publisher,
        net_pub: dict[str, zenoh.Publisher],
        tele_pub: zenoh.Publisher,
        publish_stats: Callable[[bool], None],
        every: int,
    ) -> int:
        state = pipeline.initial_state(config)
        first = True
        done = False
        realtime = self.net_endpoint is not None
        cpu, clock = self.cpu_us, time.thread_time  # this thread's CPU [s]
        t3 = None  # when the last tick's publishing ended
        while not self._stop.is_set():
            try:
                sense = self._sense.get(timeout=0.1)
            except queue.Empty:
                inbox.pump()  # between Senses too: Zenoh's queue never fills while none comes
                if self._done.is_set():
                    return 0
                if self._world_gone.is_set():
                    return 1
                continue
            while not realtime and not self._sense.empty():  # behind (stopped, then continued):
                sense = self._sense.get_nowait()  # act on the newest
                self.skipped_ticks += 1
            t0 = clock()
            if t3 is not None:  # its Stats and telemetry, then waiting for and taking this Sense
                cpu["other"] += (t0 - t3) * 1e6
            if first:  # what came before it is buffered, then bounded by its watermarks
                inbox.pump()
                inbox.start(sense.watermarks)
                first = False
            if realtime:  # whatever has arrived: nobody waits
                inbox.bound(sense.watermarks)
                upto = inbox.heard()
            else:
                upto = sense.watermarks
                if not inbox.wait(upto, self.opts.watermark_timeout):
                    self.watermark_timeouts += 1
            heard = inbox.drain(upto)
            t1 = clock()
            state, out = receiver.step(state, sense, heard)
            self._last = (sense.tick, state)
            t2 = clock()
            for m in out.net:
                net_pub[m.KIND].put(messages.encode(m))
            cmd_pub.put(messages.encode(receiver.command(sense.tick, state, out)))
            t3 = clock()
            cpu["intake"] += (t1 - t0) * 1e6
            cpu["pipeline"] += (t2 - t1) * 1e6
            cpu["publish"] += (t3 - t2) * 1e6
            cpu["ticks"] += 1
            if sense.tick % every == 0 or (out.done and not done):
                publish_stats(False)
            done = done or out.done
            if not session.has_subscribers(tele_pub):  # no viewer or recorder: build nothing
                continue
            data = pipeline.telemetry(
                out, state, sent=receiver.sent, links=compact(receiver.ledger), rejected=self.rejected,
                depth=sense.depth,
            )  # fmt: skip
            tele = messages.Telemetry(config.id, sense.tick, sense.t, data.to_wire())
            tele_pub.put(messages.encode(tele))
        return 1

    @property
    def rejected(self) -> dict[str, int]:
        """Every refusal so far by reason; the inbox's under ``net:<reason>``."""
        net = self._inbox.rejections.snapshot("net:") if self._inbox is not None else {}
        return {**self.rejections.snapshot(), **net}

    def stop(self) -> None:
        self._stop.set()


def serve(opts: AgentOptions) -> int:
    rt = AgentRuntime(opts)

    def handler(signum: int, frame: object) -> None:
        rt.stop()

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
    try:
        return rt.run()
    except (ConfigUnavailableError, WorldUnreachableError) as e:
        print(f"rasteirinho agent {opts.id}: {e}", file=sys.stderr)
        return 1
