"""The commands' exit statuses, and the one line that reports bad input."""

from __future__ import annotations

import sys

FAILED = 1  # a run (or a member of a sweep) failed
BAD_INPUT = 2  # the command line, a scenario or an output directory is wrong: one line says which
INTERRUPTED = 130  # SIGINT/SIGTERM: stopped, with no process left behind


def bad_input(message: str) -> int:
    """Say what is wrong with the command line or its input, in one line; the exit status for it."""
    print(f"rasteirinho: {message}", file=sys.stderr)
    return BAD_INPUT


def caused_by_interrupt(error: BaseException) -> bool:
    """Whether ``error`` is, or was raised while handling, a KeyboardInterrupt.

    A signal in the middle of an import can come out as another exception: numpy turns the
    KeyboardInterrupt raised inside its C import of ``datetime`` into an ImportError.
    """
    seen: set[int] = set()
    e: BaseException | None = error
    while e is not None and id(e) not in seen:
        if isinstance(e, KeyboardInterrupt):
            return True
        seen.add(id(e))
        e = e.__cause__ or e.__context__
    return False
