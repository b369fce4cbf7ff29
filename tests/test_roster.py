"""The world's roster (``world.roster``): every transition from every phase, legal or not, from
one table; then the per-tick accounting the world loop runs, tick by tick, in both modes."""

from __future__ import annotations

from collections.abc import Callable

import pytest

from world.roster import Event, IllegalTransitionError, Phase, Roster

P = Phase
Action = Callable[[Roster], Event | None]

# the steps that lead a fresh roster's agent "a" into each phase
PATH: dict[Phase, list[Callable[[Roster], object]]] = {
    P.JOINING: [],
    P.LIVE: [lambda r: r.token("a", True, 0, 0.0)],
    P.DONE: [lambda r: r.token("a", True, 0, 0.0), lambda r: r.answer("a", 0, True)],
    P.STALLED: [lambda r: r.token("a", True, 0, 0.0), lambda r: r.stall("a", 1)],
    P.CATCHING_UP: [
        lambda r: r.token("a", True, 0, 0.0),
        lambda r: r.stall("a", 1),
        lambda r: r.heard("a", stale=True),
    ],
    P.CRASHED: [
        lambda r: r.token("a", True, 0, 0.0),
        lambda r: r.token("a", False, 3, 12.5),
        lambda r: r.crash("a", 3),
    ],
    P.REJOINING: [
        lambda r: r.token("a", True, 0, 0.0),
        lambda r: r.token("a", False, 3, 12.5),
        lambda r: r.crash("a", 3),
        lambda r: r.token("a", True, 5, 13.0),
        lambda r: r.back("a"),
    ],
}

ACTIONS: dict[str, Action] = {
    "crash": lambda r: r.crash("a", 7),
    "back": lambda r: r.back("a"),
    "miss": lambda r: (r.miss("a"), None)[1],
    "rejoin": lambda r: r.rejoin("a", 7, False),
    "rejoin-done": lambda r: r.rejoin("a", 7, True),
    "answer": lambda r: r.answer("a", 7, False),
    "answer-done": lambda r: r.answer("a", 7, True),
    "stall": lambda r: r.stall("a", 7),
}

ILLEGAL = IllegalTransitionError
DRIVING = (P.LIVE, P.DONE, P.STALLED, P.CATCHING_UP)

# (from, action, to or ILLEGAL, the event it emits)
TABLE: list[tuple[Phase, str, Phase | type[Exception], str | None]] = [
    *[(p, "crash", P.CRASHED, "crashed") for p in DRIVING],
    (P.CRASHED, "crash", P.CRASHED, None),  # once crashed, no second event
    (P.REJOINING, "crash", P.CRASHED, None),  # back, then gone again before its first command
    (P.JOINING, "crash", ILLEGAL, None),
    (P.CRASHED, "back", P.REJOINING, None),
    *[(p, "back", ILLEGAL, None) for p in (P.JOINING, P.REJOINING, *DRIVING)],
    (P.REJOINING, "miss", P.REJOINING, None),
    *[(p, "miss", ILLEGAL, None) for p in (P.JOINING, P.CRASHED, *DRIVING)],
    (P.REJOINING, "rejoin", P.LIVE, "rejoined"),
    (P.REJOINING, "rejoin-done", P.DONE, "rejoined"),
    *[(p, a, ILLEGAL, None) for p in (P.JOINING, P.CRASHED, *DRIVING) for a in ("rejoin", "rejoin-done")],
    (P.LIVE, "answer", P.LIVE, None),
    (P.LIVE, "answer-done", P.DONE, None),
    (P.DONE, "answer", P.LIVE, None),
    (P.DONE, "answer-done", P.DONE, None),
    (P.STALLED, "answer", P.LIVE, "resumed"),
    (P.STALLED, "answer-done", P.DONE, "resumed"),
    (P.CATCHING_UP, "answer", P.LIVE, "resumed"),
    (P.CATCHING_UP, "answer-done", P.DONE, "resumed"),
    *[(p, a, ILLEGAL, None) for p in (P.JOINING, P.CRASHED, P.REJOINING) for a in ("answer", "answer-done")],
    (P.LIVE, "stall", P.STALLED, "stalled"),
    (P.DONE, "stall", P.STALLED, "stalled"),
    (P.STALLED, "stall", P.STALLED, None),  # late again: stalled still, since the first tick
    (P.CATCHING_UP, "stall", P.STALLED, None),
    *[(p, "stall", ILLEGAL, None) for p in (P.JOINING, P.CRASHED, P.REJOINING)],
]


def reach(phase: Phase, hold_ticks: int = 2) -> Roster:
    r = Roster(["a", "b"], hold_ticks)
    r.token("b", True, 0, 0.0)
    for step in PATH[phase]:
        step(r)
    assert r.phase("a") is phase
    return r


def test_the_table_covers_every_action_from_every_phase() -> None:
    covered = {(p, a) for p, a, _, _ in TABLE}
    assert covered == {(p, a) for p in Phase for a in ACTIONS}
    assert len(covered) == len(TABLE)  # and each pair once


@pytest.mark.parametrize(
    ("start", "action", "to", "event"), TABLE, ids=[f"{p.name}-{a}" for p, a, _, _ in TABLE]
)
def test_transition(start: Phase, action: str, to: Phase | type[Exception], event: str | None) -> None:
    r = reach(start)
    if not isinstance(to, Phase):
        with pytest.raises(IllegalTransitionError, match=f"a: cannot .* when {start.value}"):
            ACTIONS[action](r)
        assert r.phase("a") is start  # an illegal transition changes nothing
        return
    ev = ACTIONS[action](r)
    assert r.phase("a") is to
    assert (ev.event if ev is not None else None) == event
    if ev is not None:
        assert (ev.tick, ev.agent) == (7, "a")
    assert r.phase("b") is P.LIVE  # the other agent is untouched


def test_a_crash_event_carries_the_wall_time_the_token_went() -> None:
    r = reach(P.LIVE)
    r.token("a", False, 4, 99.25)
    assert r.crash("a", 5) == Event(5, "a", "crashed", 99.25)


@pytest.mark.parametrize(
    ("start", "stale", "to"),
    [
        (P.STALLED, True, P.CATCHING_UP),  # answered an old tick: alive again
        (P.STALLED, False, P.STALLED),  # a future tick says nothing of catching up
        *[(p, s, p) for p in (P.LIVE, P.DONE, P.CATCHING_UP, P.CRASHED, P.REJOINING) for s in (True, False)],
    ],
)
def test_heard_from_on_another_tick(start: Phase, stale: bool, to: Phase) -> None:
    r = reach(start)
    r.heard("a", stale)
    assert r.phase("a") is to


def test_tokens_make_joining_agents_live_and_the_run_joined() -> None:
    r = Roster(["a", "b"], 2)
    assert not r.joined() and r.missing() == ["a", "b"] and not r.anyone()
    r.token("a", True, 0, 0.0)
    assert r.phase("a") is P.LIVE and r.phase("b") is P.JOINING and r.missing() == ["b"]
    r.token("a", False, 0, 1.0)
    r.token("b", True, 0, 1.0)
    assert not r.joined() and r.missing() == ["a"]  # every token at once, not one after another
    r.token("a", True, 0, 2.0)
    assert r.joined() and r.anyone()
    r.token("a", False, 8, 3.0)
    assert r.phase("a") is P.LIVE  # a lost token changes the phase only in the loop's accounting


def test_lockstep_stall_hold_watchdog_and_resume() -> None:
    r = reach(P.LIVE, hold_ticks=2)
    out = r.account(1, {"b"}, {})
    assert (r.phase("a"), out.late, out.stop) == (P.STALLED, 1, frozenset())
    assert [e.event for e in out.events] == ["stalled"]
    assert r.awaited(2) == {"b"}  # a stalled agent is not waited for
    assert r.account(2, {"b"}, {}).stop == frozenset()  # its last command still held
    assert r.account(3, {"b"}, {}).stop == {"a"}  # held 2 ticks: the watchdog stops the robot
    r.heard("a", stale=True)  # it answered tick 1 late
    assert r.phase("a") is P.CATCHING_UP and r.awaited(4) == {"a", "b"}
    out = r.account(4, {"a", "b"}, {"a": True})
    assert (r.phase("a"), [e.event for e in out.events], out.late) == (P.DONE, ["resumed"], 0)


def test_lockstep_catching_up_then_late_again_is_stalled_since_the_first_tick() -> None:
    r = reach(P.LIVE, hold_ticks=3)
    r.account(1, {"b"}, {})
    r.heard("a", stale=True)
    out = r.account(2, {"b"}, {})
    assert r.phase("a") is P.STALLED and out.events == () and out.stop == frozenset()
    assert r.account(4, {"b"}, {}).stop == {"a"}  # 3 ticks after tick 1, not after tick 2


def test_lockstep_crash_and_rejoin() -> None:
    r = reach(P.LIVE)
    r.token("a", False, 5, 50.0)
    out = r.account(5, {"b"}, {})
    assert r.phase("a") is P.CRASHED and out.stop == {"a"} and out.events == (Event(5, "a", "crashed", 50.0),)
    assert r.down("a") and r.awaited(6) == {"b"}
    r.token("a", True, 6, 51.0)  # back during tick 6: this tick's Sense may have missed it
    assert r.awaited(6) == {"b"} and r.awaited(7) == {"a", "b"}
    out = r.account(6, {"b"}, {})
    assert r.phase("a") is P.REJOINING and out.stop == {"a"} and out.events == () and out.late == 0
    out = r.account(7, {"b"}, {})  # waited for at tick 7 in vain: not again until heard from
    assert out.stop == {"a"} and r.awaited(8) == {"b"}
    r.heard("a", stale=True)
    assert r.awaited(8) == {"a", "b"}
    out = r.account(8, {"a", "b"}, {})
    assert r.phase("a") is P.LIVE and not r.down("a") and [e.event for e in out.events] == ["rejoined"]


def test_lockstep_back_and_answering_in_the_same_tick_rejoins_at_once() -> None:
    r = reach(P.LIVE)
    r.token("a", False, 5, 50.0)
    r.account(5, {"b"}, {})
    r.token("a", True, 5, 51.0)
    out = r.account(6, {"a", "b"}, {})
    assert (
        r.phase("a") is P.LIVE and [e.event for e in out.events] == ["rejoined"] and out.stop == frozenset()
    )


def test_realtime_watchdog_stops_an_old_command_until_a_fresh_one() -> None:
    r = reach(P.LIVE, hold_ticks=2)
    newest = {"a": 0, "b": 0}
    assert r.account_realtime(1, set(), {}, newest).stop == frozenset()
    out = r.account_realtime(2, set(), {}, newest)  # its newest command answers tick 0: 2 old
    assert (
        r.phase("a") is P.STALLED
        and "a" in out.stop
        and [e.event for e in out.events] == ["stalled", "stalled"]
    )
    assert r.account_realtime(3, set(), {}, newest).events == ()  # stalled still, once
    newest = {"a": 3, "b": 3}
    out = r.account_realtime(3, {"a", "b"}, {"a": True}, newest)
    assert r.phase("a") is P.DONE and out.stop == frozenset() and out.late == 0
    assert [e.event for e in out.events] == ["resumed", "resumed"]


@pytest.mark.parametrize("phase", list(Phase))
def test_rejoining_is_true_exactly_when_some_agent_is_rejoining(phase: Phase) -> None:
    """What the world asks, with every agent down, before it holds the clock for a rejoin."""
    r = Roster(["a", "b"], 2)
    for step in PATH[phase]:
        step(r)
    assert r.phase("a") is phase
    assert r.rejoining() is (phase is Phase.REJOINING)
    assert r.down("a") is (phase in (Phase.CRASHED, Phase.REJOINING))
