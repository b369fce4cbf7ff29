"""The agent's inbox: peer messages heard on ``net/*``, checked, buffered per sender until the
tick whose watermarks name them, and counted when refused. ``agents.runtime`` feeds it from its
Zenoh subscription: in lockstep the world's ``Relay`` (every peer's messages of the tick before
in one sample), in realtime the peers' own samples; it does no other I/O."""

from __future__ import annotations

import threading
import time
from typing import Any, Literal

import msgpack
import msgspec
import zenoh

from agents.guard import Guard, Rejections
from agents.receiver import PeerMessage
from comms import messages
from comms.keys import Keys

_KINDS: dict[str, type[PeerMessage]] = {"pose": messages.Pose, "obstacle": messages.Obstacle}
_WIRE: dict[str, Any] = {
    "pose": messages.wire_decoder(messages.Pose),
    "obstacle": messages.wire_decoder(messages.Obstacle),
}
_MAP_HEADS = frozenset([*range(0x80, 0x90), 0xDE, 0xDF])  # msgpack's map headers (first byte)
_BIN_HEADS = frozenset([0xC4, 0xC5, 0xC6])  # and its bytes' headers


class _RelayWire(msgspec.Struct, forbid_unknown_fields=True):
    """``messages.Relay`` on the wire, its messages left packed (msgspec is as strict as
    ``messages.decode`` on these fields, and takes the last of repeated keys as it does)."""

    kind: Literal["relay"]
    version: Literal[messages.Relay.VERSION]  # type: ignore[valid-type]
    tick: int
    keys: tuple[str, ...]
    messages: list[msgspec.Raw]


_RELAY = msgspec.msgpack.Decoder(_RelayWire)


def _decode_peer(item: messages.Carried, topic: str) -> PeerMessage:
    """A peer message of ``topic``'s kind, strictly decoded (``messages.DecodeError`` otherwise)
    from its payload, or from the map a ``Relay`` carried it as."""
    if type(item) is bytes:
        if topic == "pose":
            return messages.decode(item, messages.Pose)
        return messages.decode(item, messages.Obstacle)
    assert isinstance(item, dict)  # a Relay's decode let only maps and bytes through
    if topic == "pose":
        return messages.decode_map(item, messages.Pose)
    return messages.decode_map(item, messages.Obstacle)


SEQ_SLACK = 16  # a peer's sequence may run this far past the last one heard in order from it
MAX_PENDING = 1024  # buffered messages per peer (a flood before the first Sense)
NET_QUEUE = 1 << 16  # peer samples Zenoh may hold for the agent between two pumps
POLL = 0.0002  # [s] between pumps while a watermark waits for a message still on its way


class Inbox:
    """Peer messages heard on ``net/*``, buffered per sender until their tick comes.

    The agent's subscriber is a Zenoh FIFO channel (``attach``), which the agent's main thread
    pumps (``pump``, in ``wait`` and ``heard``), not a Python callback: a sample then costs no
    thread of ours a wake-up and no hand-over of the GIL while the pipeline runs. In lockstep
    it carries the world's ``Relay`` (``world.relay``): one sample a tick with every peer's
    messages of the tick before, published before the Sense over the same link, so every
    message a Sense's watermarks name is already queued when that Sense comes and ``wait``
    polls only for a late one. In realtime it carries the peers' own samples.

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
        self._relayed = False  # the source carries the world's Relay samples, not peer samples
        self._parts: dict[str, tuple[str, str]] = {}  # key -> (topic, sender), for known senders

    def attach(
        self, subscriber: zenoh.Subscriber[zenoh.Handler[zenoh.Sample]], relayed: bool = False
    ) -> None:
        """Take samples from ``subscriber``'s FIFO channel at each ``pump``: peer samples, or
        with ``relayed`` the world's ``Relay`` samples, each opened into the peer messages it carries."""
        self._subscriber, self._source, self._relayed = subscriber, subscriber.handler, relayed

    def pump(self) -> None:
        """Hear every sample queued in the attached source (none attached: nothing to do)."""
        source = self._source
        if source is None:
            return
        while (sample := source.try_recv()) is not None:
            if self._relayed:
                self.on_relay(sample.payload.to_bytes())
            else:
                self.on_sample(sample)

    def on_relay(self, payload: bytes) -> None:
        """Hear every peer message one ``Relay`` carries, in its order (a malformed relay is
        refused whole, counted by reason)."""
        opened = self._open_relay(payload)
        if opened is None:  # not the common case: the strict decode, which names the reason
            try:
                relay = messages.decode(payload, messages.Relay)
            except messages.DecodeError as e:
                self.rejections.add(e.reason)
                return
            if len(relay.keys) != len(relay.messages):
                self.rejections.add("bad-relay")
                return
            opened = relay.keys, list(relay.messages)
        take, hear = self._take, self._hear
        with self._cond:
            for key, item in zip(*opened, strict=True):
                if type(item) is tuple:  # (topic, sender, message), as _open_relay decoded it
                    take(*item)
                else:
                    hear(key, item)
            self._cond.notify_all()

    def _open_relay(self, payload: bytes) -> tuple[tuple[str, ...], list[Any]] | None:
        """The common case of a relay, by msgspec: its keys, and each message decoded (a peer's
        Pose or Obstacle on its own key), unpacked (a map on any other key: the checks refuse
        it, or skip our own, as they would the sample) or as the bytes it was carried as. None
        when ``messages.decode`` of the relay must decide: whatever it would refuse whole, and
        any peer map the wire decoder leaves to ``decode``; then nothing here has been heard."""
        if len(payload) > messages.MAX_PAYLOAD:
            return None
        try:
            relay = _RELAY.decode(payload)
        except msgspec.MsgspecError:
            return None
        if len(relay.keys) != len(relay.messages):
            return None
        items: list[Any] = []
        for key, raw in zip(relay.keys, relay.messages, strict=True):
            head = memoryview(raw)[0]
            parts = self._parts.get(key)
            if parts is None:
                parts = self._parse(key)
            if head in _MAP_HEADS:
                if (
                    parts is not None
                    and parts[1] in self._pending
                    and parts[1] != self.me
                    and parts[0] in _KINDS
                ):
                    msg = _WIRE[parts[0]](raw)
                    if msg is None:
                        return None
                    items.append((parts[0], parts[1], msg))  # its key checked: _take's
                    continue
                try:  # checked as the strict decode unpacks it, though it is refused or skipped
                    items.append(msgpack.unpackb(raw, raw=False, strict_map_key=True))
                except Exception:  # msgpack raises several unrelated types for garbage
                    return None
            elif head in _BIN_HEADS:  # a payload that was no map: decoded, or refused, by _hear
                items.append(msgspec.msgpack.decode(raw, type=bytes))
            else:  # neither map nor bytes: the strict decode refuses the whole relay
                return None
        return relay.keys, items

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
        self.on_payload(str(sample.key_expr), sample.payload.to_bytes())

    def on_payload(self, key: str, payload: bytes) -> None:
        """One peer message, as published on ``key`` (``net/<topic>/<sender>``)."""
        with self._cond:
            if self._hear(key, payload):
                self._cond.notify_all()

    def _hear(self, key: str, item: messages.Carried) -> bool:
        """Check and buffer one message (under the lock); whether it was taken."""
        parts = self._parts.get(key)
        if parts is None:
            parts = self._parse(key)
            if parts is None:
                self.rejections.add("bad-key")
                return False
        topic, sender = parts
        if sender == self.me:
            return False
        if topic not in _KINDS:
            self.rejections.add("unknown-topic")
            return False
        if sender not in self._pending:
            self.rejections.add("unknown-sender")
            return False
        try:
            msg = _decode_peer(item, topic)
        except messages.DecodeError as e:
            self.rejections.add(e.reason)
            return False
        return self._take(topic, sender, msg)

    def _take(self, topic: str, sender: str, msg: PeerMessage) -> bool:
        """Buffer one decoded message from a known peer on its own key (under the lock), unless
        it is spoofed, implausible or out of sequence; whether it was taken."""
        if msg.sender != sender:
            self.rejections.add("spoofed-sender")
            return False
        reason = self.guard.peer(msg) if self.guard is not None else None
        if reason is not None:
            self.rejections.add(reason)
            return False
        pending = self._pending[sender]
        if msg.seq <= self._upto[sender] or msg.seq in pending:
            self.rejections.add("stale-seq")
            return False
        if self._started and msg.seq > max(self._upto[sender], self._floor[sender]) + SEQ_SLACK:
            self.rejections.add("seq-jump")
            return False
        if len(pending) >= MAX_PENDING:
            self.rejections.add("inbox-full")
            return False
        pending[msg.seq] = (topic, msg)
        self._seen[sender] = max(self._seen[sender], msg.seq)
        self._advance(sender)
        return True

    def _parse(self, key: str) -> tuple[str, str] | None:
        """``Keys.net_parts``, remembered for the keys the run's agents publish on (each hears
        the same few every tick); any other key is data, parsed each time, and the memory is
        bounded whatever keys come (a run's name is not part of the check)."""
        parts = Keys.net_parts(key)
        if (
            parts is not None
            and parts[0] in _KINDS
            and (parts[1] in self._pending or parts[1] == self.me)
            and len(self._parts) < len(_KINDS) * (len(self._pending) + 1)
        ):
            self._parts[key] = parts
        return parts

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
