"""The world's relay of the agents' peer messages, lockstep only.

Every agent publishes its peer messages (``net/<topic>/<sender>``) to the world's session, as
before; instead of Zenoh routing each one to the N - 1 other agents (N² samples a tick, each a
wake-up of a receiver's Zenoh thread), the world takes them from one FIFO subscription and,
before tick k's Senses, publishes everything heard since tick k-1's in one ``Relay`` sample that
every agent subscribes to. The bytes are passed on untouched and in the order they came; each
agent checks them as if it had heard them itself (``agents.inbox``), so its loss model, its
refusals and the run's trajectory are the same.

Order: an agent publishes its messages of tick k-1 before its command, over one link, and the
FIFO channel takes each sample in Zenoh's receiving thread as it comes, while the commands reach
the world's loop through a callback; so by the time the loop holds every command of tick k-1,
the messages they name are in the channel, and the relay precedes the Senses on each agent's
link. The loop also pumps while it waits for commands, so the channel never fills.
"""

from __future__ import annotations

from collections.abc import Callable

import zenoh

from comms import messages

QUEUE = 1 << 16  # samples Zenoh may hold between two pumps
MAX_HELD = 1 << 16  # messages held for one relay; past this (a flood) dropped, counted
CHUNK = messages.MAX_PAYLOAD // 2  # [bytes] a relay's payloads; more go in another sample


class Relay:
    """The peer messages heard since the last ``publish``, as (key, payload), in arrival order."""

    def __init__(
        self,
        subscriber: zenoh.Subscriber[zenoh.Handler[zenoh.Sample]],
        pub: zenoh.Publisher,
        count: Callable[[str], None],
    ) -> None:
        self._subscriber = subscriber  # held: the subscription lasts as long as the relay
        self._source = subscriber.handler
        self._pub = pub
        self._count = count
        self._keys: list[str] = []
        self._payloads: list[bytes] = []

    def pump(self) -> None:
        """Take every sample queued so far."""
        keys, payloads = self._keys, self._payloads
        while (sample := self._source.try_recv()) is not None:
            if len(keys) >= MAX_HELD:
                self._count("relay-full")
                continue
            keys.append(str(sample.key_expr))
            payloads.append(sample.payload.to_bytes())

    def publish(self, tick: int) -> int:
        """Put everything held in ``Relay`` samples of at most about ``CHUNK`` bytes each (none
        when nothing is held). Returns the number of messages relayed."""
        self.pump()
        keys, payloads = self._keys, self._payloads
        start, size = 0, 0
        for i, (k, p) in enumerate(zip(keys, payloads, strict=True)):
            size += len(k) + len(p)
            if size > CHUNK and i > start:
                self._put(tick, start, i)
                start, size = i, len(k) + len(p)
        if start < len(keys):
            self._put(tick, start, len(keys))
        n = len(keys)
        self._keys, self._payloads = [], []
        return n

    def _put(self, tick: int, start: int, end: int) -> None:
        relay = messages.Relay(tick, tuple(self._keys[start:end]), tuple(self._payloads[start:end]))
        self._pub.put(messages.encode(relay))
