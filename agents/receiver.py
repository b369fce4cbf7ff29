"""The agent's receiving side, free of I/O: its receiver-side links, ledger, delay queue and
message counts, around the pure ``pipeline.tick``.

Both the agent process (``agents.runtime``, which hears peers over Zenoh) and the in-process runner
(``experiments.local``, which hands each agent its peers' messages of the tick before) step an
agent through :meth:`Receiver.step` and report it with :meth:`Receiver.command` (every tick) and
:meth:`Receiver.stats` (now and then, and last), so the two give the same trajectory and the same
counts by construction. The messages handed in must be in (sender, sequence) order:
each link draws its fates from its own seeded stream, in the order it is asked. The planner's
wall time per call is measured here too (``PlanClock``): a figure, not part of the trajectory.
"""

from __future__ import annotations

import time
from collections.abc import Iterable, Mapping
from dataclasses import replace
from typing import Any

from agents import pipeline
from agents.config import AgentConfig
from agents.planning import Plan, Planner, PlannerView
from comms import messages
from comms.loss import DelayQueue, Ledger, Link, compact

PeerMessage = messages.Pose | messages.Obstacle
Heard = tuple[str, str, PeerMessage]  # (sender, topic, message)


class PlanClock:
    """The agent's planner, timed: every ``plan`` call's wall time (``time.perf_counter_ns``) is
    counted, summed and its longest kept [µs]. Any other attribute is the planner's."""

    def __init__(self, planner: Planner) -> None:
        self.planner = planner
        self.calls = 0
        self.total_us = 0.0
        self.max_us = 0.0

    def plan(self, view: PlannerView) -> Plan:
        t0 = time.perf_counter_ns()
        plan = self.planner.plan(view)
        us = (time.perf_counter_ns() - t0) / 1000.0
        self.calls += 1
        self.total_us += us
        self.max_us = max(self.max_us, us)
        return plan

    def __getattr__(self, name: str) -> Any:
        planner = self.__dict__.get("planner")  # absent while copy or pickle rebuilds the clock
        if planner is None:
            raise AttributeError(name)
        return getattr(planner, name)


class Receiver:
    """One agent's links (one per peer and topic), the ledger of their fates, the queue of
    delayed deliveries, its counts of messages sent, heard and dropped, and its planner's clock."""

    def __init__(self, config: AgentConfig) -> None:
        self.clock = PlanClock(config.planner)
        self.config = replace(config, planner=self.clock)
        self.links = {
            (peer, topic): Link(spec, config.seed, peer, config.id, topic, config.dt)
            for peer, topics in config.receive.items()
            for topic, spec in topics.items()
        }
        self.ledger = Ledger()
        self.delayed = DelayQueue()
        self.sent = 0  # net messages published so far
        self.received = 0  # peer net messages heard so far (before the loss model)
        self.dropped = 0  # of those, dropped by the loss model

    def hear(self, heard: Iterable[Heard], sense: messages.Sense) -> list[PeerMessage]:
        """Pass each message through its link: a fate per message, in the order given; the
        copies delivered late are queued for the tick their delay says, and the on-time ones
        returned, in order (``step`` puts them after what the queue releases now: each was
        queued after every copy already in it, so that is the order the queue would give)."""
        links, record, ranges, tick = self.links, self.ledger.record, sense.ranges, sense.tick
        now: list[PeerMessage] = []
        dropped = 0
        n = 0
        for sender, topic, msg in heard:
            fate = links[(sender, topic)].fate(msg.seq, ranges.get(sender, 0.0))
            record(sender, topic, msg.seq, fate)
            n += 1
            if not fate.delivered:
                dropped += 1
            elif fate.delay_ticks == 0:
                now.append(msg)
                if fate.copies == 2:
                    now.append(msg)
            else:
                for _ in range(fate.copies):
                    self.delayed.push(tick + fate.delay_ticks, msg)
        self.received += n
        self.dropped += dropped
        return now

    def step(
        self, state: pipeline.AgentState, sense: messages.Sense, heard: Iterable[Heard]
    ) -> tuple[pipeline.AgentState, pipeline.Outputs]:
        """One tick: hear ``heard``, run the pipeline on what is due, count what it publishes."""
        now = self.hear(heard, sense)
        due = self.delayed.pop_due(sense.tick)
        due += now
        state, out = pipeline.tick(state, sense, due, self.config)
        self.sent += len(out.net)
        return state, out

    def command(self, tick: int, state: pipeline.AgentState, out: pipeline.Outputs) -> messages.Command:
        """The ``Command`` answering the Sense of ``tick``."""
        return messages.Command(tick=tick, v=out.v, w=out.w, seq=state.seq, est=out.est, done=out.done)

    def stats(
        self,
        tick: int,
        state: pipeline.AgentState,
        final: bool = False,
        rejected: Mapping[str, int] | None = None,
        transport: messages.Json = None,
        cpu_us: Mapping[str, float] | None = None,
    ) -> messages.Stats:
        """The agent's statistics so far, as of the Sense of ``tick`` (``final``: its last)."""
        return messages.Stats(
            tick=tick,
            final=final,
            sent=self.sent,
            received=self.received,
            dropped=self.dropped,
            links=compact(self.ledger),
            rejected=dict(rejected) if rejected is not None else {},
            fixes=pipeline.fix_counts(state),
            transport=transport,
            plan_calls=self.clock.calls,
            plan_us_total=self.clock.total_us,
            plan_us_max=self.clock.max_us,
            cpu_us=dict(cpu_us) if cpu_us is not None else {},
        )
