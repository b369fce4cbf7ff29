"""What every kind of process shares with the operating system: children that end with their
parent, and files written so that a crash at any instant leaves the old file or the new one.

Used by the launcher and the sweep (``experiments``), the world's ``result.json`` and the viewer
bridge's recordings (``viz``); tests/test_faults.py and tests/test_kill_loop.py kill writers and
launchers at random instants to hold them to it.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
import subprocess
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Protocol

PR_SET_PDEATHSIG = 1
_LIBC = ctypes.CDLL(None, use_errno=True)  # loaded here: nothing is loaded between fork and exec


def die_with_parent() -> Callable[[], None]:
    """A ``preexec_fn`` for ``subprocess.Popen``: the child gets SIGTERM when the process that
    started it dies, and exits at once if that already happened between fork and exec (the
    parent-death signal only covers a death after it is set)."""
    parent = os.getpid()

    def setup() -> None:  # runs in the child between fork and exec
        with contextlib.suppress(OSError, AttributeError):
            _LIBC.prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
        if os.getppid() != parent:
            os._exit(1)

    return setup


def fsync_path(path: Path) -> None:
    """Flush a file's data, or a directory's entries, to the disk."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def write_atomic(path: Path, data: bytes | str) -> None:
    """Write ``data`` to ``path`` so that a crash leaves either the old file or the new one:
    a temporary file beside it, fsynced, renamed onto it, and the rename fsynced."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "wb") as f:
        f.write(data.encode() if isinstance(data, str) else data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    fsync_path(path.parent)


class Child(Protocol):
    """What the launcher needs of a child process: a ``subprocess.Popen``, or an agent forked
    from the run's template (``experiments.forkserver.Forked``)."""

    @property
    def pid(self) -> int: ...
    @property
    def returncode(self) -> int | None: ...
    def poll(self) -> int | None: ...
    def wait(self, timeout: float | None = None) -> int: ...


def signal_group(p: Child, sig: int) -> None:
    """Send ``sig`` to ``p``'s process group (it leads one); a group already gone is no error."""
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(p.pid, sig)


def terminate(procs: Sequence[Child], grace: float) -> None:
    """SIGTERM every process's group, then wait for them up to ``grace`` [s] in all."""
    for p in procs:
        signal_group(p, signal.SIGTERM)
    deadline = time.monotonic() + grace
    for p in procs:
        with contextlib.suppress(subprocess.TimeoutExpired):
            p.wait(max(0.0, deadline - time.monotonic()))
