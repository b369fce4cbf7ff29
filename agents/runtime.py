"""The agent process: all of its Zenoh I/O around the pure ``pipeline.tick``.

It asks the world for its configuration (a queryable), then per tick: waits for its ``Sense``,
waits until it has heard every peer message up to the watermarks the world sent (bounded,
counted), passes them in sequence order through its receiver-side loss model, runs the pipeline,
and publishes its peer messages, then its ``Command`` (which carries its own latest sequence
number), then telemetry. It exits when the world says the run is done (status 0) or when the
world's liveliness token disappears (status 1).
"""

from __future__ import annotations

import queue
import signal
import threading
import time
from dataclasses import dataclass

import zenoh

from agents import pipeline
from agents.config import AgentConfig, from_config
from comms import messages, session
from comms.keys import TOPICS, Keys
from comms.loss import DelayQueue, Ledger, Link, compact

PeerMessage = messages.Pose | messages.Obstacle
_KINDS: dict[str, type[PeerMessage]] = {"pose": messages.Pose, "obstacle": messages.Obstacle}


class ConfigUnavailableError(RuntimeError):
    pass


@dataclass(frozen=True)
class AgentOptions:
    run: str
    id: str
    connect: str  # the world's Zenoh endpoint
    config_timeout: float = 30.0  # [s] wall time to wait for the world's config reply
    watermark_timeout: float = 2.0  # [s] wall time to wait for peer messages before a tick
    zenoh_config: str | None = None


class Inbox:
    """Peer messages heard on ``net/*``, buffered per sender until their tick comes."""

    def __init__(self, me: str, peers: tuple[str, ...]) -> None:
        self.me = me
        self._cond = threading.Condition()
        self._pending: dict[str, dict[int, tuple[str, PeerMessage]]] = {p: {} for p in peers}
        self._upto = dict.fromkeys(peers, -1)  # highest seq with every seq below it heard
        self._seen = dict.fromkeys(peers, -1)  # highest seq accepted
        self.rejected: dict[str, int] = {}

    def _reject(self, reason: str) -> None:
        self.rejected[reason] = self.rejected.get(reason, 0) + 1

    def on_sample(self, sample: zenoh.Sample) -> None:
        topic, sender = Keys.net_parts(str(sample.key_expr))
        if sender == self.me:
            return
        with self._cond:
            if sender not in self._pending or topic not in _KINDS:
                self._reject("unknown-sender")
                return
            try:
                msg = messages.decode(sample.payload.to_bytes(), _KINDS[topic])
            except messages.DecodeError as e:
                self._reject(e.reason)
                return
            if msg.sender != sender:
                self._reject("spoofed-sender")
                return
            if msg.seq <= self._seen[sender] or msg.seq in self._pending[sender]:
                self._reject("stale-seq")
                return
            self._pending[sender][msg.seq] = (topic, msg)
            self._seen[sender] = max(self._seen[sender], msg.seq)
            while self._upto[sender] + 1 in self._pending[sender]:
                self._upto[sender] += 1
            self._cond.notify_all()

    def wait(self, watermarks: dict[str, int], timeout: float) -> bool:
        """Block until every seq up to each peer's watermark is heard (or ``timeout`` [s])."""

        def ready() -> bool:
            return all(self._upto.get(p, -1) >= w for p, w in watermarks.items() if p in self._upto)

        with self._cond:
            return self._cond.wait_for(ready, timeout)

    def drain(self, watermarks: dict[str, int]) -> list[tuple[str, str, PeerMessage]]:
        """Take every buffered message with seq <= its sender's watermark, in (sender, seq) order."""
        out: list[tuple[str, str, PeerMessage]] = []
        with self._cond:
            for sender in sorted(self._pending):
                wm = watermarks.get(sender, -1)
                buf = self._pending[sender]
                for seq in sorted(s for s in buf if s <= wm):
                    topic, msg = buf.pop(seq)
                    out.append((sender, topic, msg))
        return out


class AgentRuntime:
    def __init__(self, opts: AgentOptions) -> None:
        self.opts = opts
        self.keys = Keys(opts.run)
        self._sense: queue.Queue[bytes] = queue.Queue()
        self._done = threading.Event()
        self._world_seen = threading.Event()
        self._world_gone = threading.Event()
        self._stop = threading.Event()
        self.ledger = Ledger()
        self.rejected: dict[str, int] = {}
        self.watermark_timeouts = 0
        self.skipped_ticks = 0

    def _on_state(self, sample: zenoh.Sample) -> None:
        try:
            st = messages.decode(sample.payload.to_bytes(), messages.RunState)
        except messages.DecodeError as e:
            self.rejected[e.reason] = self.rejected.get(e.reason, 0) + 1
            return
        if st.phase == "done":
            self._done.set()

    def _on_world(self, sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.PUT:
            self._world_seen.set()
        else:
            self._world_gone.set()

    def fetch_config(self, z: zenoh.Session) -> AgentConfig:
        deadline = time.monotonic() + self.opts.config_timeout
        while time.monotonic() < deadline and not self._stop.is_set():
            for reply in z.get(self.keys.config(self.opts.id), timeout=1.0):
                if reply.ok is None:
                    continue
                cfg = messages.decode(reply.ok.payload.to_bytes(), messages.Config)
                return from_config(cfg.agent, cfg.map)
            time.sleep(0.1)
        raise ConfigUnavailableError(f"no configuration for agent {self.opts.id!r} of run {self.opts.run!r}")

    def run(self) -> int:
        opts, keys = self.opts, self.keys
        z = session.open_client_session(opts.connect, opts.zenoh_config)
        try:
            z.liveliness().declare_subscriber(keys.alive("world", "main"), self._on_world, history=True)
            config = self.fetch_config(z)
            inbox = Inbox(opts.id, config.peers)
            z.declare_subscriber(keys.sense(opts.id), lambda s: self._sense.put(s.payload.to_bytes()))
            z.declare_subscriber(keys.all_net, inbox.on_sample)
            z.declare_subscriber(keys.state, self._on_state)
            block = zenoh.CongestionControl.BLOCK
            cmd_pub = z.declare_publisher(keys.cmd(opts.id), congestion_control=block)
            net_pub = {t: z.declare_publisher(keys.net(t, opts.id), congestion_control=block) for t in TOPICS}
            tele_pub = z.declare_publisher(keys.telemetry(opts.id))
            token = z.liveliness().declare_token(keys.alive("agent", opts.id))
            status = self._loop(config, inbox, cmd_pub, net_pub, tele_pub)
            self.rejected.update({f"net:{k}": v for k, v in inbox.rejected.items()})
            token.undeclare()
            return status
        finally:
            z.close()

    def _loop(
        self,
        config: AgentConfig,
        inbox: Inbox,
        cmd_pub: zenoh.Publisher,
        net_pub: dict[str, zenoh.Publisher],
        tele_pub: zenoh.Publisher,
    ) -> int:
        links = {
            (peer, topic): Link(spec, config.seed, peer, config.id, topic, config.dt)
            for peer, topics in config.receive.items()
            for topic, spec in topics.items()
        }
        delayed = DelayQueue()
        state = pipeline.initial_state(config)
        sent = received = dropped = 0
        while not self._stop.is_set():
            try:
                payload = self._sense.get(timeout=0.1)
            except queue.Empty:
                if self._done.is_set():
                    return 0
                if self._world_gone.is_set():
                    return 1
                continue
            while not self._sense.empty():  # behind (stopped, then continued): act on the newest
                payload = self._sense.get_nowait()
                self.skipped_ticks += 1
            try:
                sense = messages.decode(payload, messages.Sense)
            except messages.DecodeError as e:
                self.rejected[e.reason] = self.rejected.get(e.reason, 0) + 1
                continue
            if not inbox.wait(sense.watermarks, self.opts.watermark_timeout):
                self.watermark_timeouts += 1
            for sender, topic, msg in inbox.drain(sense.watermarks):
                fate = links[(sender, topic)].fate(msg.seq, sense.ranges.get(sender, 0.0))
                self.ledger.record(sender, topic, msg.seq, fate)
                received += 1
                if not fate.delivered:
                    dropped += 1
                for _ in range(fate.copies):
                    delayed.push(sense.tick + fate.delay_ticks, msg)
            state, out = pipeline.tick(state, sense, delayed.pop_due(sense.tick), config)
            for m in out.net:
                net_pub[m.KIND].put(messages.encode(m))
            sent += len(out.net)
            cmd = messages.Command(
                tick=sense.tick,
                v=out.v,
                w=out.w,
                seq=state.seq,
                est=out.est,
                done=out.done,
                sent=sent,
                received=received,
                dropped=dropped,
                links=compact(self.ledger),
            )
            cmd_pub.put(messages.encode(cmd))
            data = pipeline.telemetry(out, state)
            tele_pub.put(messages.encode(messages.Telemetry(config.id, sense.tick, sense.t, data)))
        return 1

    def stop(self) -> None:
        self._stop.set()


def serve(opts: AgentOptions) -> int:
    rt = AgentRuntime(opts)

    def handler(signum: int, frame: object) -> None:
        rt.stop()

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
    return rt.run()
