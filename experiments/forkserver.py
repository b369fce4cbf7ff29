"""Agent processes forked from a template that has imported their modules already.

Starting an agent process cost about 0.25 s of CPU, three quarters of it importing numpy, Zenoh
and our modules (``python -X importtime -c "import agents.runtime"``): at N = 100 on two cores
that alone was most of the launch. So the launcher starts one template per run (``python -m
experiments.forkserver``, a child like any other: its own session and the parent-death signal),
which imports what an agent imports, opens no Zenoh session and runs no thread of Python's, and
then forks one child per agent on request. Each child is then what ``python -m experiments.cli
agent ...`` would have been: its own OS process, process group and session, its own Zenoh
session (opened after the fork), stdin from /dev/null, stdout and stderr to its log, the
parent-death signal (from the template, which passes a SIGTERM on to every child), and that
command line as its title (``/proc/PID/cmdline``, by ``setproctitle``), so ``ps`` and the tests
tell the agents apart as before.

The protocol, one line per message: the launcher writes a JSON object ``{"name", "argv", "log"}``
per agent to the template's stdin; the template answers ``started NAME PID`` on its stdout, and
``exited PID CODE`` when it reaps a child (``subprocess.Popen``'s convention: ``-N`` for signal
N). It exits once its stdin is closed and every child is reaped. :class:`Template` is the
launcher's side; :class:`Forked` gives each child the part of ``Popen``'s interface the launcher
uses (``pid``, ``returncode``, ``poll``, ``wait``).
"""

from __future__ import annotations

import atexit
import contextlib
import json
import os
import select
import signal
import subprocess
import sys
import threading
import time
import traceback
from collections.abc import Callable, Sequence
from typing import IO, Any

START_TIMEOUT = 15.0  # [s] for the template to answer one fork request
GONE_POLL = 0.02  # [s] between checks on children whose template died before reporting them
HELD = {signal.SIGCHLD, signal.SIGTERM}  # blocked in the template while it forks


class Forked:
    """One child of the template, as the launcher sees it (a ``Popen`` look-alike)."""

    def __init__(self, pid: int) -> None:
        self.pid = pid
        self.returncode: int | None = None
        self._ended = threading.Event()

    def _end(self, code: int) -> None:
        if self.returncode is None:
            self.returncode = code
        self._ended.set()

    def poll(self) -> int | None:
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        if not self._ended.wait(timeout):
            raise subprocess.TimeoutExpired(f"agent {self.pid}", timeout or 0.0)
        assert self.returncode is not None
        return self.returncode


def _alive(pid: int) -> bool:
    """Not exited (a zombie has exited), by ``/proc``: the template's children are not ours."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, IndexError):
        return False


class Template:
    """The launcher's side: the template process, its fork requests and its children's ends."""

    def __init__(self, proc: subprocess.Popen[bytes]) -> None:
        assert proc.stdin is not None and proc.stdout is not None
        self.proc = proc
        self._stdin: IO[bytes] = proc.stdin
        self._lock = threading.Lock()  # one request at a time
        self._children: dict[int, Forked] = {}
        self._started: dict[str, int] = {}
        self._news = threading.Condition()
        self._gone = False  # the template's stdout has ended
        self._early: dict[int, int] = {}  # exits reported before their start was read
        threading.Thread(target=self._read, args=(proc.stdout,), name="forkserver", daemon=True).start()

    def _read(self, out: IO[bytes]) -> None:
        for raw in out:
            parts = raw.decode(errors="replace").split()
            with self._news:
                if len(parts) == 3 and parts[0] == "started":
                    self._started[parts[1]] = int(parts[2])
                elif len(parts) == 3 and parts[0] == "exited":
                    pid, code = int(parts[1]), int(parts[2])
                    child = self._children.get(pid)
                    if child is None:
                        self._early[pid] = code
                    else:
                        child._end(code)
                self._news.notify_all()
        out.close()
        with self._news:  # one hold: fork() registers a child before this, or sees _gone after
            self._gone = True
            self._news.notify_all()
            open_ = [c for c in self._children.values() if c.returncode is None]
        self._bury(open_)

    @staticmethod
    def _bury(children: list[Forked]) -> None:
        """The template died before reporting them: they got its parent-death signal (SIGTERM);
        each ends when its process is gone."""
        while children:
            for c in [c for c in children if not _alive(c.pid)]:
                c._end(-signal.SIGTERM)
                children.remove(c)
            time.sleep(GONE_POLL)

    def fork(self, name: str, argv: Sequence[str], log: str) -> Forked | None:
        """Start ``python -m experiments.cli *argv`` as the template's child; None if the
        template is gone (stopped, or died)."""
        line = json.dumps({"name": name, "argv": list(argv), "log": log}) + "\n"
        with self._lock:
            try:
                self._stdin.write(line.encode())
                self._stdin.flush()
            except (BrokenPipeError, ValueError, OSError):
                return None
            deadline = time.monotonic() + START_TIMEOUT
            with self._news:
                while name not in self._started and not self._gone and time.monotonic() < deadline:
                    self._news.wait(0.1)
                pid = self._started.pop(name, None)
                if pid is None:
                    return None
                child = self._children[pid] = Forked(pid)
                if pid in self._early:
                    child._end(self._early.pop(pid))
                if self._gone and child.returncode is None:  # its start came just before the end
                    threading.Thread(target=self._bury, args=([child],), daemon=True).start()
                return child

    def close(self) -> None:
        """No more requests: the template exits once every child is reaped."""
        with self._lock, contextlib.suppress(OSError, ValueError):
            self._stdin.close()


# --- the template process --------------------------------------------------------------------


def _say(text: str) -> None:
    with contextlib.suppress(OSError):  # the launcher is gone: the parent-death signal follows
        os.write(1, (text + "\n").encode())  # one small write to a pipe: never interleaved


def _child(argv: list[Any], log_path: str, template_fds: Sequence[int], setup: Callable[[], None]) -> None:
    """In the forked child: become ``python -m experiments.cli *argv`` logging to ``log_path``,
    run it, exit."""
    code: int = 1
    try:
        signal.set_wakeup_fd(-1)
        for sig in (signal.SIGCHLD, signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, signal.SIG_DFL)
        signal.pthread_sigmask(signal.SIG_UNBLOCK, HELD)
        for fd in template_fds:
            os.close(fd)
        os.setsid()  # its own session and process group, as start_new_session gave
        setup()  # the parent-death signal (exits at once if the template is gone already)
        log = os.open(log_path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        null = os.open(os.devnull, os.O_RDONLY)
        os.dup2(null, 0)
        os.dup2(log, 1)
        os.dup2(log, 2)
        os.close(log)
        os.close(null)
        args = [str(a) for a in argv]
        sys.argv = ["experiments.cli", *args]
        import setproctitle

        setproctitle.setproctitle(" ".join([sys.executable, "-m", "experiments.cli", *args]))
        from experiments import cli

        code = cli.main(args)
    except SystemExit as e:
        if isinstance(e.code, int):
            code = e.code
        elif e.code is None:
            code = 0
        else:  # as the interpreter does: the message on stderr, status 1
            print(e.code, file=sys.stderr)
            code = 1
    except BaseException:
        traceback.print_exc()
        code = 1
    finally:
        with contextlib.suppress(BaseException):
            atexit._run_exitfuncs()  # what a normal exit of the process would run
        for stream in (sys.stdout, sys.stderr):
            with contextlib.suppress(BaseException):
                stream.flush()
        os._exit(code)


def serve() -> int:
    """The template's loop: fork a child per request line on stdin, report starts and exits."""
    from agents import runtime  # noqa: F401 - what an agent imports, once, before any fork
    from comms.osutil import die_with_parent
    from experiments import cli  # noqa: F401

    setup = die_with_parent()  # made here: each child's parent is this process
    stopping = False
    children: set[int] = set()

    def on_term(signum: int, frame: object) -> None:  # launcher stopping or dead: so are the agents
        nonlocal stopping
        stopping = True
        for pid in children:
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.kill(pid, signal.SIGTERM)

    wake_r, wake_w = os.pipe()
    os.set_blocking(wake_w, False)
    signal.set_wakeup_fd(wake_w)
    signal.signal(signal.SIGCHLD, lambda signum, frame: None)
    signal.signal(signal.SIGTERM, on_term)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the launcher decides (its own session anyway)
    requests, pending = True, b""
    while (requests and not stopping) or children:  # stopped: done once the children are gone
        watched = [0, wake_r] if requests else [wake_r]
        ready, _, _ = select.select(watched, [], [], 0.5)
        if wake_r in ready:
            with contextlib.suppress(BlockingIOError):
                os.read(wake_r, 4096)
        if 0 in ready:
            chunk = os.read(0, 1 << 16)
            requests = bool(chunk)
            pending += chunk
            while b"\n" in pending:
                line, pending = pending.split(b"\n", 1)
                try:
                    req = json.loads(line)
                    name, argv, log = str(req["name"]), list(req["argv"]), str(req["log"])
                except (ValueError, KeyError, TypeError) as e:  # the launcher writes none such
                    print(f"forkserver: malformed request {line[:80]!r}: {e}", file=sys.stderr)
                    continue
                if stopping:
                    continue  # nothing starts after a stop
                # no handler of ours may run in the child before it has its own (on_term would
                # signal its siblings): the signals wait until the handlers are reset
                signal.pthread_sigmask(signal.SIG_BLOCK, HELD)
                pid = os.fork()
                if pid == 0:
                    _child(argv, log, (wake_r, wake_w), setup)
                children.add(pid)
                signal.pthread_sigmask(signal.SIG_UNBLOCK, HELD)
                _say(f"started {name} {pid}")
        while children:
            try:
                pid, status = os.waitpid(-1, os.WNOHANG)
            except ChildProcessError:
                children.clear()
                break
            if pid == 0:
                break
            children.discard(pid)
            _say(f"exited {pid} {os.waitstatus_to_exitcode(status)}")
    return 0


if __name__ == "__main__":
    sys.exit(serve())
