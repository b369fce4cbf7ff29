"""The lockstep relay (``world.relay``) and the agent's side of it (``Inbox.on_relay``), each as
one module with stand-ins for Zenoh's channel and publisher; the real processes' relay is what
every multi-agent process test runs (their hashes equal the in-process runner's)."""

from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass, field

from support import Payload, Sample

from agents.inbox import Inbox
from comms import messages
from comms.keys import Keys
from world import relay

K = Keys("r1")


@dataclass
class _Channel:  # a FIFO channel's try_recv
    queued: deque[Sample]

    def try_recv(self) -> Sample | None:
        return self.queued.popleft() if self.queued else None


@dataclass
class _Subscriber:
    handler: _Channel


@dataclass
class _Pub:
    puts: list[bytes] = field(default_factory=list)

    def put(self, payload: bytes) -> None:
        self.puts.append(payload)


def _pose(sender: str, seq: int) -> tuple[str, bytes]:
    msg = messages.Pose(
        sender=sender, seq=seq, t=0.1 * seq, x=1.0, y=2.0, theta=0.0, v=0.1, w=0.0, radius=0.2
    )
    return K.net("pose", sender), messages.encode(msg)


def _relay(items: list[tuple[str, bytes]]) -> tuple[relay.Relay, _Pub, list[str]]:
    channel, pub = _Channel(deque(Sample(k, Payload(p)) for k, p in items)), _Pub()
    counted: list[str] = []
    return relay.Relay(_Subscriber(channel), pub, ("a", "b", "c"), counted.append), pub, counted  # type: ignore[arg-type]


def test_the_relay_passes_every_message_on_untouched_in_order_once() -> None:
    items = [_pose("b", 0), _pose("c", 0), (K.net("pose", "b"), b"\xc1garbage"), _pose("b", 1)]
    r, pub, counted = _relay(items)
    assert r.publish(tick=4) == 4
    (sent,) = pub.puts
    got = messages.decode(sent, messages.Relay)
    assert got.tick == 4 and list(zip(got.keys, got.payloads, strict=True)) == items
    assert r.publish(tick=5) == 0 and len(pub.puts) == 1  # nothing held: nothing sent
    assert counted == []


def test_the_relay_splits_what_would_not_fit_one_payload() -> None:
    big = messages.Obstacle(sender="b", seq=0, t=0.0, points=b"\0" * (relay.CHUNK // 2))
    items = [(K.net("obstacle", "b"), messages.encode(big)), *[_pose("c", s) for s in range(3)]] * 3
    r, pub, _ = _relay(items)
    assert r.publish(tick=1) == len(items)
    parts = [messages.decode(p, messages.Relay) for p in pub.puts]
    assert len(parts) > 1 and all(len(p) <= messages.MAX_PAYLOAD for p in pub.puts)
    assert [kp for part in parts for kp in zip(part.keys, part.payloads, strict=True)] == items


def test_a_flooding_sender_loses_only_its_own_messages() -> None:
    """Past ``PER_KEY`` messages on one key (or ``FOREIGN`` on keys that are no agent's) a relay
    holds no more of them, counted; every other sender's messages still go out."""
    flood = [_pose("b", s) for s in range(relay.PER_KEY + 3)]
    forged = [_pose(f"x{i}", 0) for i in range(relay.FOREIGN + 2)]
    r, pub, counted = _relay([*flood, _pose("c", 0), *forged, _pose("a", 0)])
    assert r.publish(tick=1) == relay.PER_KEY + relay.FOREIGN + 2
    assert counted == ["relay-full"] * 5
    held = [k for p in pub.puts for k in messages.decode(p, messages.Relay).keys]
    assert K.net("pose", "c") in held and K.net("pose", "a") in held
    assert r.publish(tick=2) == 0  # the bounds are per relay


def test_a_relayed_message_is_heard_and_refused_as_the_same_sample_would_be() -> None:
    items = [
        _pose("b", 0),
        _pose("b", 0),  # a repeat
        (
            K.net("pose", "b"),
            messages.encode(messages.Pose("c", 1, 0.0, 1.0, 2.0, 0.0, 0.1, 0.0, 0.2)),
        ),  # spoofed
        (K.net("pose", "a"), _pose("a", 0)[1]),  # its own: ignored
        (K.net("sound", "b"), b"x"),  # no such topic
        (K.net("pose", "b"), b"\xc1"),  # not msgpack
        ("rst/r1/pose/b", _pose("b", 1)[1]),  # a relayed key is data: not a net key
        ("b", _pose("b", 2)[1]),
        _pose("c", 0),
    ]
    relayed, direct = Inbox("a", ("b", "c")), Inbox("a", ("b", "c"))
    r, pub, _ = _relay(items)
    r.publish(tick=1)
    for inbox in (relayed, direct):
        inbox.start({"b": -1, "c": -1})
    relayed.on_relay(pub.puts[0])
    for key, payload in items:
        direct.on_sample(Sample(key, Payload(payload)))  # type: ignore[arg-type]
    assert relayed.rejected == direct.rejected == {
        "stale-seq": 1, "spoofed-sender": 1, "unknown-topic": 1, "malformed": 1, "bad-key": 2,
    }  # fmt: skip
    drained = relayed.drain({"b": 0, "c": 0})
    assert [(s, m.seq) for s, _, m in drained] == [("b", 0), ("c", 0)]


def test_a_malformed_relay_is_refused_whole_and_counted() -> None:
    inbox = Inbox("a", ("b",))
    inbox.on_relay(b"\xc1")
    inbox.on_relay(messages.encode(messages.Pose("b", 0, 0.0, 1.0, 2.0, 0.0, 0.1, 0.0, 0.2)))  # not a relay
    inbox.on_relay(messages.encode(messages.Relay(1, (K.net("pose", "b"),), ())))  # keys without payloads
    assert inbox.rejected == {"malformed": 1, "wrong-kind": 1, "bad-relay": 1}
    assert inbox.drain({"b": 5}) == []


def test_the_relay_drains_zenohs_channel_between_ticks() -> None:
    """A full FIFO channel would block Zenoh's receiving threads: the relay's thread empties it
    while the world waits for commands, sleeps or paces, and ``publish`` still sends it all."""
    r, pub, _ = _relay([_pose("b", s) for s in range(5)])
    channel = r._source  # the stand-in channel
    r.start()
    try:
        deadline = time.monotonic() + 10.0
        while channel.queued and time.monotonic() < deadline:  # type: ignore[attr-defined]
            time.sleep(0.001)
        assert not channel.queued  # type: ignore[attr-defined]
        assert pub.puts == []  # taken, not yet sent
    finally:
        r.close()
    assert r.publish(tick=1) == 5
