"""Who is in the run and in what state, free of I/O and threads: the world's crash, stall and
rejoin state machine (the faults listed at the top of ``world.runtime``).

Each agent is in one :class:`Phase`. Its liveliness token is only recorded when it comes and goes
(:meth:`Roster.token`, from Zenoh's thread, under the caller's lock); the world loop then applies
the transitions once per tick with :meth:`Roster.account` (lockstep) or
:meth:`Roster.account_realtime`, and asks :meth:`Roster.awaited` whom to wait for::

    joining --token--> live <--answer--> done
    live|done --late--> stalled --stale command heard--> catching up --answer--> live|done
    stalled|catching up --answer--> live|done          catching up --late--> stalled
    any but joining --token gone--> crashed --token back--> rejoining --first command--> live|done

A stalled agent's last command is held for ``hold_ticks`` ticks and then zeroed (the motor
watchdog); a crashed or rejoining agent's robot is stopped. A rejoining agent that was waited for
once in vain is not waited for again until it is heard from (``missed``). Every transition method
checks the phase it leaves and raises :class:`IllegalTransitionError` on any other.
"""

from __future__ import annotations

import enum
from collections.abc import Iterable, Mapping
from dataclasses import dataclass


class Phase(enum.Enum):
    JOINING = "joining"  # no liveliness token seen yet
    LIVE = "live"  # answers every tick in time
    STALLED = "stalled"  # its command for a tick did not come in time; its last one is held
    CATCHING_UP = "catching up"  # stalled, and heard from again (a stale command): waited for again
    CRASHED = "crashed"  # its liveliness token disappeared; its robot is stopped
    REJOINING = "rejoining"  # its token is back, but it has sent no command yet
    DONE = "done"  # live, and its last command says it reached its final goal


DOWN = frozenset({Phase.CRASHED, Phase.REJOINING})  # no process driving the robot


class IllegalTransitionError(RuntimeError):
    """A transition asked of an agent in a phase it does not leave from."""


@dataclass(frozen=True)
class Event:
    tick: int
    agent: str
    event: str  # "crashed" | "rejoined" | "stalled" | "resumed"
    wall: float | None = None  # [s] wall time it was observed, when not now (a crash: the token went)


@dataclass(frozen=True)
class Outcome:
    """One tick's accounting: the robots to stop, the events, the agents that answered late."""

    stop: frozenset[str]
    events: tuple[Event, ...]
    late: int


@dataclass
class _Entry:
    phase: Phase = Phase.JOINING
    token: bool = False  # its liveliness token is present
    back_at: int | None = None  # tick during which its token last appeared
    lost_at: float | None = None  # [s] wall time its token last went
    stalled_at: int = -1  # tick its commands stopped arriving in time
    missed: bool = False  # rejoining: waited for in vain, not again until heard from


class Roster:
    def __init__(self, ids: Iterable[str], hold_ticks: int) -> None:
        self.ids = list(ids)
        self.hold_ticks = hold_ticks  # a stalled agent's last command is held this long [ticks]
        self._e = {a: _Entry() for a in self.ids}

    # -- queries

    def phase(self, a: str) -> Phase:
        return self._e[a].phase

    def down(self, a: str) -> bool:
        """Crashed or rejoining: no process drives its robot."""
        return self._e[a].phase in DOWN

    def has_token(self, a: str) -> bool:
        return self._e[a].token

    def joined(self) -> bool:
        """Every agent's token is present."""
        return all(e.token for e in self._e.values())

    def missing(self) -> list[str]:
        return [a for a in self.ids if not self._e[a].token]

    def rejoining(self) -> bool:
        """Some crashed agent's token is back (it has not driven again yet)."""
        return any(e.phase is Phase.REJOINING for e in self._e.values())

    def anyone(self) -> bool:
        """Some agent's token is still present."""
        return any(e.token for e in self._e.values())

    def awaited(self, k: int) -> set[str]:
        """Whom the lockstep waits for at tick ``k``: every agent with a token that is live,
        done or catching up, and every crashed one whose token has been back since before this
        tick's Sense went out (it has subscribed, so the Sense reached it) unless it missed."""

        def due(e: _Entry) -> bool:
            if e.phase in DOWN:  # back since before this tick, and not given up on
                return not e.missed and e.back_at is not None and e.back_at < k
            return e.phase in (Phase.LIVE, Phase.DONE, Phase.CATCHING_UP)

        return {a for a, e in self._e.items() if e.token and due(e)}

    # -- transitions

    def _need(self, a: str, what: str, *phases: Phase) -> _Entry:
        e = self._e[a]
        if e.phase not in phases:
            raise IllegalTransitionError(f"{a}: cannot {what} when {e.phase.value}")
        return e

    def token(self, a: str, present: bool, tick: int, wall: float) -> None:
        """Its liveliness token appeared (during ``tick``) or went (at ``wall`` [s]). A joining
        agent is live; any other change waits for the loop's accounting."""
        e = self._e[a]
        e.token = present
        if present:
            e.back_at = tick
            if e.phase is Phase.JOINING:
                e.phase = Phase.LIVE
        else:
            e.lost_at = wall

    def crash(self, a: str, k: int) -> Event | None:
        """Its token is gone: crashed; an event the first time."""
        e = self._need(a, "crash", *(p for p in Phase if p is not Phase.JOINING))
        first = e.phase not in DOWN
        e.phase = Phase.CRASHED
        return Event(k, a, "crashed", e.lost_at) if first else None

    def back(self, a: str) -> None:
        """A crashed agent's token is back: rejoining, until its first command."""
        self._need(a, "come back", Phase.CRASHED).phase = Phase.REJOINING

    def miss(self, a: str) -> None:
        """A rejoining agent was waited for and did not answer: not again until heard from."""
        self._need(a, "miss", Phase.REJOINING).missed = True

    def rejoin(self, a: str, k: int, done: bool) -> Event:
        """A rejoining agent's first command was accepted: it drives again."""
        e = self._need(a, "rejoin", Phase.REJOINING)
        e.phase, e.missed = (Phase.DONE if done else Phase.LIVE), False
        return Event(k, a, "rejoined")

    def answer(self, a: str, k: int, done: bool) -> Event | None:
        """Its command for the tick was accepted: live (or done); a stalled one has resumed."""
        e = self._need(a, "answer", Phase.LIVE, Phase.DONE, Phase.STALLED, Phase.CATCHING_UP)
        resumed = e.phase in (Phase.STALLED, Phase.CATCHING_UP)
        e.phase = Phase.DONE if done else Phase.LIVE
        return Event(k, a, "resumed") if resumed else None

    def stall(self, a: str, k: int) -> Event | None:
        """No command for the tick in time: stalled (an event when it was driving); one that was
        catching up and is late again is stalled still, since the tick it first was."""
        e = self._need(a, "stall", Phase.LIVE, Phase.DONE, Phase.STALLED, Phase.CATCHING_UP)
        if e.phase in (Phase.LIVE, Phase.DONE):
            e.phase, e.stalled_at = Phase.STALLED, k
            return Event(k, a, "stalled")
        e.phase = Phase.STALLED
        return None

    def heard(self, a: str, stale: bool) -> None:
        """A command for another tick than the current one: the agent is alive. A stalled one
        answering an old tick is catching up; a rejoining one is waited for again."""
        e = self._e[a]
        e.missed = False
        if stale and e.phase is Phase.STALLED:
            e.phase = Phase.CATCHING_UP

    def held_out(self, a: str, k: int) -> bool:
        """A stalled agent's last command has been held ``hold_ticks`` by tick ``k``."""
        e = self._e[a]
        return e.phase is Phase.STALLED and k - e.stalled_at >= self.hold_ticks

    # -- one tick

    def _not_driving(self, a: str, k: int, got: set[str], done: Mapping[str, bool], out: list[Event]) -> bool:
        """Crash and rejoin, for both modes: True while ``a`` has no token, or has one again
        but sent no command yet; its first command is the rejoin."""
        e = self._e[a]
        if not e.token:
            ev = self.crash(a, k)
            if ev is not None:
                out.append(ev)
            return True
        if e.phase is Phase.CRASHED:
            self.back(a)
        if e.phase is Phase.REJOINING:
            if a not in got:
                if e.back_at is not None and e.back_at < k:
                    self.miss(a)  # lockstep: waited for in vain
                return True
            out.append(self.rejoin(a, k, done.get(a, False)))
        return False

    def account(self, k: int, got: set[str], done: Mapping[str, bool]) -> Outcome:
        """Lockstep, after tick ``k``'s commands are in (``got`` answered; ``done``: what each
        one's command says): crashes, rejoins, stalls and the motor watchdog."""
        stop: set[str] = set()
        events: list[Event] = []
        late = 0
        for a in self.ids:
            if self._not_driving(a, k, got, done, events):
                stop.add(a)
                continue
            if a in got:
                ev = self.answer(a, k, done.get(a, False))
            else:
                late += 1
                ev = self.stall(a, k)
                if self.held_out(a, k):
                    stop.add(a)  # held long enough: the motor watchdog stops the robot
            if ev is not None:
                events.append(ev)
        return Outcome(frozenset(stop), tuple(events), late)

    def account_realtime(
        self, k: int, got: set[str], done: Mapping[str, bool], newest: Mapping[str, int]
    ) -> Outcome:
        """Realtime: crashes and rejoins as in lockstep; a robot whose newest command (its tick
        in ``newest``) is ``hold_ticks`` old is stalled and stopped until a fresh one arrives."""
        stop: set[str] = set()
        events: list[Event] = []
        for a in self.ids:
            if self._not_driving(a, k, got, done, events):
                stop.add(a)
                continue
            if k - newest[a] >= self.hold_ticks:  # its newest command answers an old Sense
                ev = self.stall(a, k)
                stop.add(a)
            else:
                ev = self.answer(a, k, done.get(a, False))
            if ev is not None:
                events.append(ev)
        return Outcome(frozenset(stop), tuple(events), 0)
