"""Joining a run: how long the world waits for every agent (and viewer bridge) before the first
tick, and the one-line failure when someone never comes.

Each agent process imports numpy, scipy and Zenoh and builds its map's distance fields before
it declares its liveliness token; on a loaded two-core machine a hundred of them take minutes.
So by default the wait grows with the number of agents: ``JOIN_BASE + JOIN_PER_AGENT * n``.
A timeout is a ``JoinTimeoutError`` that names who is missing; the world prints its message as
one line on stderr (prefixed ``PREFIX``, which the launcher looks for in world.log) and exits 1.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterable

JOIN_BASE = 60.0  # [s] wall time to wait for any run's agents to join
JOIN_PER_AGENT = 2.0  # [s] more per agent (its process start-up on a loaded machine)
PREFIX = "rasteirinho world: "  # the world's own failure lines on stderr start with this
MAX_NAMED = 12  # name at most this many missing agents, then say how many more


def join_timeout(n_agents: int, given: float | None = None) -> float:
    """The wall time [s] to wait for ``n_agents`` to join: ``given`` when set, else scaled."""
    if given is not None:
        if not given > 0.0:
            raise ValueError(f"join timeout must be > 0 s, got {given!r}")
        return float(given)
    return JOIN_BASE + JOIN_PER_AGENT * n_agents


def names(ids: Iterable[str]) -> str:
    """``a, b and c`` (at most MAX_NAMED named, then ``and N more``)."""
    ids = list(ids)
    if len(ids) > MAX_NAMED:
        return f"{', '.join(ids[:MAX_NAMED])} and {len(ids) - MAX_NAMED} more"
    return ids[0] if len(ids) == 1 else f"{', '.join(ids[:-1])} and {ids[-1]}"


def wait_for(event: threading.Event, timeout: float, stop: threading.Event) -> bool:
    """Wait for ``event`` up to ``timeout`` [s]; False on timeout or when ``stop`` is set."""
    deadline = time.monotonic() + timeout
    while not event.is_set():
        if stop.is_set() or time.monotonic() > deadline:
            return False
        event.wait(0.05)
    return True


def wait_gone(
    anyone: Callable[[], bool], lock: threading.Lock, timeout: float, stop: threading.Event
) -> None:
    """Wait up to ``timeout`` [s] until ``anyone()`` (asked under ``lock``) says no agent is left;
    not at all once ``stop`` is set (stopped, the world writes its result at once: whoever stops
    it kills it after a grace period, and the result must be on disk by then)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and not stop.is_set():
        with lock:
            if not anyone():
                return
        time.sleep(0.02)


class JoinTimeoutError(RuntimeError):
    """Somebody the run needs never joined within ``timeout`` [s] of wall time."""

    def __init__(self, missing: Iterable[str], timeout: float, what: str = "", total: int = 0) -> None:
        self.missing = sorted(missing)
        self.timeout = timeout
        if not what:  # the agents
            n = len(self.missing)
            what = f"agent{'s' if n != 1 else ''} {names(self.missing)}" + (f" (of {total})" if total else "")
        super().__init__(f"{what} never joined within {timeout:g} s (--join-timeout); the run did not start")
