"""The agent process: all of its Zenoh I/O around the pure ``pipeline.tick``.

It asks the world for its configuration (a queryable), then per tick: waits for its ``Sense``,
waits until it has heard every peer message up to the watermarks the world sent (bounded,
counted), passes them in sequence order through its receiver-side loss model, runs the pipeline,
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
from agents.receiver import PeerMessage, Receiver
from comms import messages, session
from comms.keys import TOPICS, Keys
from comms.loss import compact
from comms.schema import AgentSetup, KnownMap

_KINDS: dict[str, type[PeerMessage]] = {"pose": messages.Pose, "obstacle": messages.Obstacle}


def _decode_peer(payload: bytes, topic: str) -> PeerMessage:
    """A peer message of ``topic``'s kind, strictly decoded (``messages.DecodeError`` otherwise)."""
    if topic == "pose":
        return messages.decode(payload, messages.Pose)
    return messages.decode(payload, messages.Obstacle)


SEQ_SLACK = 16  # a peer's sequence may run this far past the last one heard in order from it
MAX_PENDING = 1024  # buffered messages per peer (a flood before the first Sense)
NET_QUEUE = 1 << 16  # peer samples Zenoh may hold for the agent between two pumps
POLL = 0.0002  # [s] between pumps while a watermark waits for a message still on its way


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


class Inbox:
    """Peer messages heard on ``net/*``, buffered per sender until their tick comes.

    The agent's subscriber is a Zenoh FIFO channel (``attach``), which the agent's main thread
    pumps (``pump``, in ``wait`` and ``heard``), not a Python callback: a peer's message then
    costs no thread of ours a wake-up and no hand-over of the GIL while the pipeline runs, and
    in lockstep every message a Sense's watermarks name is already queued when that Sense comes
    (the world sends the Sense after the commands, which each peer sent after its messages, and
    one link to the agent carries both in order), so ``wait`` polls only for a late one.

    A message is refused (counted by reason) when it does not decode, names another sender than
    its key, is implausible (``guard``), repeats a sequence number already heard, or runs more
    than ``SEQ_SLACK`` past the sender's contiguous run (a peer's messages arrive in order over
    reliable Zenoh, so a far-ahead number is forged; it would otherwise hold a slot that the
    real message then could not take). Before the first Sense there is no bound: a (re)joining
    agent hears peers that are far along already."""

    def __init__(self, me: str, peers: tuple[str, ...], guard: Guard | None = None) -> None:
        self.me = me
        self.guard = guard
        self._cond = threading.Condition()
        self._pending: dict[str, dict[int, tuple[str, PeerMessage]]] = {p: {} for p in sorted(peers)}
        self._upto = dict.fromkeys(peers, -1)  # highest seq with every seq below it heard or given up
        self._seen = dict.fromkeys(peers, -1)  # highest seq accepted
        self._given_up = dict.fromkeys(peers, 0)  # seqs below a drain's watermark never heard
        self._floor = dict.fromkeys(peers, -1)  # realtime: a peer's sequence per the world (bound)
        self._started = False  # a first Sense has set where the peers' sequences stand
        self.rejections = Rejections()
        self._subscriber: zenoh.Subscriber[zenoh.Handler[zenoh.Sample]] | None = None
        self._source: zenoh.Handler[zenoh.Sample] | None = None

    def attach(self, subscriber: zenoh.Subscriber[zenoh.Handler[zenoh.Sample]]) -> None:
        """Take peer samples from ``subscriber``'s FIFO channel at each ``pump``."""
        self._subscriber, self._source = subscriber, subscriber.handler

    def pump(self) -> None:
        """Hear every sample queued in the attached source (none attached: nothing to do)."""
        source = self._source
        if source is None:
            return
        while (sample := source.try_recv()) is not None:
            self.on_sample(sample)

    @property
    def rejected(self) -> dict[str, int]:
        return self.rejections.snapshot()

    def start(self, watermarks: dict[str, int]) -> None:
        """The first Sense: what lies below its watermarks and was not heard never will be (a
        (re)joining agent missed it); from now on sequences are bounded by ``SEQ_SLACK``."""
        with self._cond:
            for p, w in watermarks.items():
                if p in self._upto:
                    self._upto[p] = max(self._upto[p], w)
                    self._advance(p)
            self._started = True

    def _advance(self, sender: str) -> None:
        while self._upto[sender] + 1 in self._pending[sender]:
            self._upto[sender] += 1

    def on_sample(self, sample: zenoh.Sample) -> None:
        topic, sender = Keys.net_parts(str(sample.key_expr))
        if sender == self.me:
            return
        if topic not in _KINDS:
            self.rejections.add("unknown-topic")
            return
        if sender not in self._pending:
            self.rejections.add("unknown-sender")
            return
        try:
            msg = _decode_peer(sample.payload.to_bytes(), topic)
        except messages.DecodeError as e:
            self.rejections.add(e.reason)
            return
        if msg.sender != sender:
            self.rejections.add("spoofed-sender")
            return
        reason = self.guard.peer(msg) if self.guard is not None else None
        if reason is not None:
            self.rejections.add(reason)
            return
        with self._cond:
            pending = self._pending[sender]
            if msg.seq <= self._upto[sender] or msg.seq in pending:
                self.rejections.add("stale-seq")
                return
            if self._started and msg.seq > max(self._upto[sender], self._floor[sender]) + SEQ_SLACK:
                self.rejections.add("seq-jump")
                return
            if len(pending) >= MAX_PENDING:
                self.rejections.add("inbox-full")
                return
            pending[msg.seq] = (topic, msg)
            self._seen[sender] = max(self._seen[sender], msg.seq)
            self._advance(sender)
            self._cond.notify_all()

    def wait(self, watermarks: dict[str, int], timeout: float) -> bool:
        """Block until every seq up to each peer's watermark is heard (or ``timeout`` [s])."""

        def ready() -> bool:
            return all(self._upto.get(p, -1) >= w for p, w in watermarks.items() if p in self._upto)

        if self._source is None:  # fed by on_sample from elsewhere
            with self._cond:
                return self._cond.wait_for(ready, timeout)
        deadline = time.monotonic() + timeout
        while True:
            self.pump()
            with self._cond:
                if ready():
                    return True
            if time.monotonic() >= deadline:
                return False
            time.sleep(POLL)

    def drain(self, watermarks: dict[str, int]) -> list[tuple[str, str, PeerMessage]]:
        """Take every buffered message with seq <= its sender's watermark, in (sender, seq) order.
        What is still missing below a watermark by now is given up on (the wait timed out), so
        one lost message costs one timeout, not one per tick."""
        out: list[tuple[str, str, PeerMessage]] = []
        with self._cond:
            for sender, buf in self._pending.items():  # in sender order (sorted at __init__)
                wm = watermarks.get(sender, -1)
                taken = sorted(s for s in buf if s <= wm) if buf else []
                for seq in taken:
                    topic, msg = buf.pop(seq)
                    out.append((sender, topic, msg))
                if self._started and wm > self._upto[sender]:
                    beyond = sum(1 for seq in taken if seq > self._upto[sender])
                    self._given_up[sender] += wm - self._upto[sender] - beyond
                self._upto[sender] = max(self._upto[sender], wm)
                self._advance(sender)
        return out

    def bound(self, watermarks: dict[str, int]) -> None:
        """Realtime: the world's watermarks (over TCP, so trusted) say how far each peer really
        is; a peer's sequence may run ``SEQ_SLACK`` past them, however many of its messages
        the UDP transport lost since the last one heard (they are counted at the next drain)."""
        with self._cond:
            for p, w in watermarks.items():
                if p in self._floor:
                    self._floor[p] = max(self._floor[p], w)

    def heard(self) -> dict[str, int]:
        """The highest sequence accepted from each peer (realtime: drain up to here)."""
        self.pump()
        with self._cond:
            return dict(self._seen)

    def gaps(self) -> dict[str, int]:
        """Per peer, the sequence numbers given up on: never heard, yet a later one was."""
        with self._cond:
            return dict(self._given_up)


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
        reliable, in lockstep; over a UDP session of their own, best effort, in realtime.
        None when stopped while that session was connecting."""
        keys = self.keys
        if self.net_endpoint is None:
            inbox.attach(z.declare_subscriber(keys.all_net, zenoh.handlers.FifoChannel(NET_QUEUE)))
            block = zenoh.CongestionControl.BLOCK
            return {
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
            stats_pub.put(messages.encode(receiver.stats(tick, state, final, self.rejected, transport)))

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
            if first:
                inbox.start(sense.watermarks)
                first = False
            if realtime:  # whatever has arrived: nobody waits
                inbox.bound(sense.watermarks)
                upto = inbox.heard()
            else:
                upto = sense.watermarks
                if not inbox.wait(upto, self.opts.watermark_timeout):
                    self.watermark_timeouts += 1
            state, out = receiver.step(state, sense, inbox.drain(upto))
            self._last = (sense.tick, state)
            for m in out.net:
                net_pub[m.KIND].put(messages.encode(m))
            cmd_pub.put(messages.encode(receiver.command(sense.tick, state, out)))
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
