"""The lockstep relay (``world.relay``) and the agent's side of it (``Inbox.on_relay``), each as
one module with stand-ins for Zenoh's channel and publisher; the real processes' relay is what
every multi-agent process test runs (their hashes equal the in-process runner's)."""

from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass, field

import msgpack
from hypothesis import given, settings
from hypothesis import strategies as st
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


def _as_carried(items: list[tuple[str, bytes]]) -> list[tuple[str, object]]:
    """What a relay's decode holds for each message: its map, or the bytes that are none."""
    out: list[tuple[str, object]] = []
    for k, p in items:
        try:
            body = msgpack.unpackb(p, raw=False, strict_map_key=True)
        except Exception:
            body = None
        out.append((k, body if type(body) is dict else p))
    return out


def test_the_relay_passes_every_message_on_untouched_in_order_once() -> None:
    items = [_pose("b", 0), _pose("c", 0), (K.net("pose", "b"), b"\xc1garbage"), _pose("b", 1)]
    r, pub, counted = _relay(items)
    assert r.publish(tick=4) == 4
    (sent,) = pub.puts
    got = messages.decode(sent, messages.Relay)
    assert got.tick == 4 and list(zip(got.keys, got.messages, strict=True)) == _as_carried(items)
    assert all(p in sent for _, p in items)  # each sender's bytes, spliced in as they came
    assert r.publish(tick=5) == 0 and len(pub.puts) == 1  # nothing held: nothing sent
    assert counted == []


def test_the_relay_splits_what_would_not_fit_one_payload() -> None:
    big = messages.Obstacle(sender="b", seq=0, t=0.0, points=b"\0" * (relay.CHUNK // 2))
    items = [(K.net("obstacle", "b"), messages.encode(big)), *[_pose("c", s) for s in range(3)]] * 3
    r, pub, _ = _relay(items)
    assert r.publish(tick=1) == len(items)
    parts = [messages.decode(p, messages.Relay) for p in pub.puts]
    assert len(parts) > 1 and all(len(p) <= messages.MAX_PAYLOAD for p in pub.puts)
    assert [kp for part in parts for kp in zip(part.keys, part.messages, strict=True)] == _as_carried(items)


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


def _payloads() -> st.SearchStrategy[bytes]:
    """Peer payloads good and bad: messages, maps one edit away from one, other msgpack, garbage."""
    pose = st.builds(
        lambda s, q, x, r: {
            "kind": "pose", "version": 1, "sender": s, "seq": q, "t": 0.1 * q, "x": x, "y": 1.0,
            "theta": 0.0, "v": 0.1, "w": 0.0, "radius": r,
        },
        st.sampled_from(["a", "b", "c", "x"]), st.integers(-1, 20), st.floats(allow_nan=True),
        st.floats(-1, 1),
    )  # fmt: skip
    obstacle = st.builds(
        lambda s, q, pts: {"kind": "obstacle", "version": 1, "sender": s, "seq": q, "t": 0.5, "points": pts},
        st.sampled_from(["b", "c"]),
        st.integers(0, 20),
        st.binary(max_size=40),
    )
    edit = st.sampled_from([None, "drop", "extra", "type", "version", "kind"])

    def edited(body: dict, how: str | None) -> bytes:
        body = dict(body)
        if how == "drop":
            body.pop("seq")
        elif how == "extra":
            body["more"] = 1
        elif how == "type":
            body["t"] = "late"
        elif how == "version":
            body["version"] = 9
        elif how == "kind":
            body["kind"] = "pose" if body["kind"] == "obstacle" else "obstacle"
        return msgpack.packb(body, use_bin_type=True)

    maps = st.builds(edited, st.one_of(pose, obstacle), edit)
    small = st.integers(-(2**63), 2**64 - 1)
    other = st.one_of(small, st.lists(small, max_size=3), st.binary(max_size=8))
    return st.one_of(maps, other.map(lambda v: msgpack.packb(v, use_bin_type=True)), st.binary(max_size=24))


@settings(max_examples=200, deadline=None, database=None)
@given(
    st.lists(
        st.tuples(
            st.sampled_from([K.net("pose", "b"), K.net("obstacle", "c"), K.net("pose", "c"),
                             K.net("pose", "a"), K.net("sound", "b"), "rst/r9/net/pose/b", "b"]),
            _payloads(),
        ),
        max_size=12,
    )
)  # fmt: skip
def test_whatever_peers_send_a_relay_is_heard_as_its_samples_would_be(items: list[tuple[str, bytes]]) -> None:
    """The relay embeds the maps and carries the rest as bytes: the receiver's refusals, by
    reason, and what it buffers are those of hearing each sample itself."""
    r, pub, _ = _relay(items)
    r.publish(tick=1)
    relayed, direct = Inbox("a", ("b", "c")), Inbox("a", ("b", "c"))
    for inbox in (relayed, direct):
        inbox.start({"b": -1, "c": -1})
    for sent in pub.puts:
        relayed.on_relay(sent)
    for key, payload in items:
        direct.on_sample(Sample(key, Payload(payload)))  # type: ignore[arg-type]
    assert relayed.rejected == direct.rejected
    marks = {"b": 30, "c": 30}
    assert relayed.drain(marks) == direct.drain(marks)


def _values() -> st.SearchStrategy[object]:
    """Any msgpack value: numbers, strings, bytes, arrays and maps (keys of any kind too)."""
    leaves = st.one_of(
        st.none(), st.booleans(), st.integers(-(2**63), 2**64 - 1), st.floats(), st.text(max_size=6),
        st.binary(max_size=6),
    )  # fmt: skip
    keys = st.one_of(st.text(max_size=6), st.integers(0, 3), st.binary(max_size=3))
    return st.recursive(
        leaves,
        lambda inner: st.one_of(st.lists(inner, max_size=3), st.dictionaries(keys, inner, max_size=3)),
        max_leaves=8,
    )


@st.composite
def _forged_relay(draw: st.DrawFn) -> bytes:
    """A relay as anyone could put it: the world's shape with any keys and messages (maps of a
    peer's, maps one edit away, any msgpack value, bytes), or a top level one edit away."""
    n = draw(st.integers(0, 6))
    keys = [
        draw(st.sampled_from([K.net("pose", "b"), K.net("obstacle", "c"), K.net("pose", "a"), "x"]))
        for _ in range(n)
    ]
    items = []
    for i in range(n):
        kind = draw(st.sampled_from(["peer", "value", "bytes", "own-key"]))
        if kind == "own-key":  # b's pose on b's key, some field of it odd: non-finite, an int, a bool
            keys[i] = K.net("pose", "b")
            body = msgpack.unpackb(_pose("b", draw(st.integers(0, 9)))[1])
            name = draw(st.sampled_from(["t", "x", "theta", "radius", "seq", "sender"]))
            body[name] = draw(st.sampled_from([float("nan"), float("inf"), -float("inf"), 1, True, 0.5, "b"]))
            items.append(msgpack.packb(body, use_bin_type=True))
        elif kind == "peer":
            items.append(draw(_payloads()))  # spliced as it is: a map, other msgpack, or garbage
        elif kind == "value":
            items.append(msgpack.packb(draw(_values()), use_bin_type=True))
        else:
            items.append(msgpack.packb(draw(st.binary(max_size=12)), use_bin_type=True))
    head = {"kind": "relay", "version": messages.Relay.VERSION, "tick": 1, "keys": keys}
    edit = draw(st.sampled_from([None, None, None, "version", "extra", "drop", "keys", "count"]))
    if edit == "version":
        head["version"] = 1
    elif edit == "extra":
        head["more"] = 0
    elif edit == "drop":
        del head["tick"]
    elif edit == "keys":
        head["keys"] = [*keys[:-1], 7] if keys else [7]
    elif edit == "count":
        items = items[:-1]
    out = msgpack.packb(head, use_bin_type=True)[1:]  # the map's entries, its header made below
    entries = len(head) + 1
    return bytes([0x80 | entries]) + out + msgpack.packb("messages") + _array(len(items)) + b"".join(items)


def _array(n: int) -> bytes:
    return msgpack.Packer().pack_array_header(n)


@settings(max_examples=400, deadline=None, database=None)
@given(st.lists(_forged_relay(), min_size=1, max_size=3))
def test_the_relays_fast_path_decides_as_the_strict_decode_does(relays: list[bytes]) -> None:
    """The msgspec path (``Inbox._open_relay``) takes only what the strict decode would, and
    what it takes ends as the strict decode's would: the same refusals by reason, the same
    messages buffered; anything else it leaves to the strict decode."""
    fast, strict = Inbox("a", ("b", "c")), Inbox("a", ("b", "c"))
    strict._open_relay = lambda payload: None  # type: ignore[method-assign]
    for inbox in (fast, strict):
        inbox.start({"b": -1, "c": -1})
        for payload in relays:
            inbox.on_relay(payload)
    assert fast.rejected == strict.rejected
    marks = {"b": 30, "c": 30}
    assert fast.drain(marks) == strict.drain(marks)
