"""The world's relay of the agents' peer messages, lockstep only.

Every agent publishes its peer messages (``net/<topic>/<sender>``) to the world's session, as
before; instead of Zenoh routing each one to the N - 1 other agents (N² samples a tick, each a
wake-up of a receiver's Zenoh thread), the world takes them from one FIFO subscription and,
before tick k's Senses, publishes everything heard since tick k-1's in one ``Relay`` sample that
every agent subscribes to. The bytes are passed on untouched and in the order they came; each
agent checks them as if it had heard them itself (``agents.inbox``), so its loss model, its
refusals and the run's trajectory are the same. (One difference: a receiver also gets its own
messages back and skips them, unless the relay carrying them is refused whole, e.g. oversized.)

Order: an agent publishes its messages of tick k-1 before its command, over one link, at the same
priority and neither express; the FIFO channel takes each sample in Zenoh's receiving thread as it
comes, while the commands reach the world's loop through a callback (a thread of its own), so by
the time the loop holds every command of tick k-1 the messages they name are in the channel; and
the relay goes out before the Senses, over each agent's link, also at the same priority.

Wire: a payload that is one msgpack map within ``MAX_PAYLOAD`` is embedded in the relay as
those same bytes, so a receiver unpacks the relay and every such message in one call and then
checks each map as it would the sample (``messages.decode_map``); the world checks only that
much (one unpack per message, not one per message and receiver). Anything else, garbage
included, is carried as the bytes it was and refused by each receiver as the sample would be.

Floods: a FIFO channel that fills blocks Zenoh's receiving threads, so a thread of ours drains it
every ``DRAIN_PERIOD`` (under the same lock as ``publish``'s last drain, so nothing is taken out
of order). What one relay holds is bounded per key (a flooding sender loses only its own
messages), for keys that are no agent's, and in bytes; what is dropped is counted.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterable

import msgpack
import zenoh

from comms import messages
from comms.keys import Keys

QUEUE = 1 << 16  # samples Zenoh may hold between two drains
PER_KEY = 256  # messages per key in one relay (an agent sends one or two a tick)
FOREIGN = 4096  # messages in one relay on keys that are no agent's
MAX_BYTES = 64 << 20  # [bytes] held for one relay
CHUNK = messages.MAX_PAYLOAD // 2  # [bytes] a relay's payloads; more go in another sample
DRAIN_PERIOD = 0.005  # [s] between drains of the channel by the relay's thread


class Relay:
    """The peer messages heard since the last ``publish``, as (key, payload), in arrival order."""

    def __init__(
        self,
        subscriber: zenoh.Subscriber[zenoh.Handler[zenoh.Sample]],
        pub: zenoh.Publisher,
        agents: Iterable[str],
        count: Callable[[str], None],
    ) -> None:
        self._subscriber = subscriber  # held: the subscription lasts as long as the relay
        self._source = subscriber.handler
        self._pub = pub
        self._agents = frozenset(agents)
        self._count = count
        self._lock = threading.Lock()
        self._keys: list[str] = []
        self._payloads: list[bytes] = []
        self._per_key: dict[str, int] = {}
        self._foreign = 0
        self._bytes = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        """Drain the channel in a thread of its own until ``close``."""
        self._thread = threading.Thread(target=self._drain, name="relay-drain", daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(1.0)

    def _drain(self) -> None:
        while not self._stop.wait(DRAIN_PERIOD):
            self.pump()

    def pump(self) -> None:
        """Take every sample queued so far."""
        with self._lock:
            self._take()

    def _take(self) -> None:  # under the lock
        while (sample := self._source.try_recv()) is not None:
            self._hold(str(sample.key_expr), sample.payload.to_bytes())

    def _hold(self, key: str, payload: bytes) -> None:
        payload = carried(payload)
        n = self._per_key.get(key, 0)
        parts = Keys.net_parts(key)
        foreign = parts is None or parts[1] not in self._agents
        if n >= PER_KEY or (foreign and self._foreign >= FOREIGN) or self._bytes + len(payload) > MAX_BYTES:
            self._count("relay-full")
            return
        self._per_key[key] = n + 1
        self._foreign += foreign
        self._bytes += len(payload)
        self._keys.append(key)
        self._payloads.append(payload)

    def publish(self, tick: int) -> int:
        """Put everything held in ``Relay`` samples of at most about ``CHUNK`` bytes each (none
        when nothing is held). Returns the number of messages relayed."""
        with self._lock:
            self._take()
            keys, payloads = self._keys, self._payloads
            self._keys, self._payloads, self._per_key, self._foreign, self._bytes = [], [], {}, 0, 0
        start, size = 0, 0
        for i, (k, p) in enumerate(zip(keys, payloads, strict=True)):
            size += len(k) + len(p)
            if size > CHUNK and i > start:
                self._put(tick, keys[start:i], payloads[start:i])
                start, size = i, len(k) + len(p)
        if start < len(keys):
            self._put(tick, keys[start:], payloads[start:])
        return len(keys)

    def _put(self, tick: int, keys: list[str], items: list[bytes]) -> None:
        self._pub.put(pack(tick, keys, items))


def carried(payload: bytes) -> bytes:
    """A payload as a relay carries it: itself when it is one msgpack map that ``messages.decode``
    would unpack (within ``MAX_PAYLOAD``), else packed as msgpack bytes."""
    if len(payload) <= messages.MAX_PAYLOAD:
        try:
            if type(msgpack.unpackb(payload, raw=False, strict_map_key=True)) is dict:
                return payload
        except Exception:  # msgpack raises several unrelated types for garbage
            pass
    return msgpack.packb(payload, use_bin_type=True)


def pack(tick: int, keys: list[str], items: list[bytes]) -> bytes:
    """A ``Relay`` of the ``carried`` items, each spliced in as it is (none re-encoded); it
    decodes to ``messages.Relay(tick, keys, <each item unpacked>)``."""
    packer = msgpack.Packer(use_bin_type=True)  # one per call: a Packer is not thread-safe
    head = {"kind": messages.Relay.KIND, "version": messages.Relay.VERSION, "tick": tick, "keys": keys}
    out = bytearray(packer.pack_map_header(len(head) + 1))
    for name, value in head.items():
        out += packer.pack(name) + packer.pack(value)
    out += packer.pack("messages") + packer.pack_array_header(len(items))
    for item in items:
        out += item
    return bytes(out)
