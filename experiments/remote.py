"""``rasteirinho agents``: start and supervise several of one run's agents on this host.

The world runs elsewhere (``rasteirinho run --remote-agents ...`` prints this command for its
host). One OS process per agent, each exactly the ``rasteirinho agent`` process the launcher
would start, in its own process group with a parent-death signal, so Ctrl-C, SIGTERM or the
supervisor dying leaves no process behind.

An agent that loses the world (status 1: its liveliness token vanished, as when the link is down
longer than Zenoh's lease) is started again, at most ``restarts`` times: it reconnects as soon as
the link is back, and its config reply carries ``resume``, so it rejoins where its robot is
(the world records ``crashed`` then ``rejoined``). An agent that ends with status 0 (the run is
done) is not. Exit status: 0 when every agent ended with 0; 1 otherwise; 130 interrupted.
"""

from __future__ import annotations

import argparse
import contextlib
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from comms.osutil import die_with_parent, terminate
from comms.osutil import signal_group as _signal
from experiments.status import INTERRUPTED

GRACE = 2.0  # [s] between SIGTERM and SIGKILL when stopping the agents


@dataclass(frozen=True)
class AgentsRequest:
    run: str
    connect: str  # the world's (or the local router's) Zenoh endpoint
    ids: tuple[str, ...]
    out: Path  # agent-<id>.log files go here
    zenoh_config: str | None = None  # a Zenoh JSON5 file every agent starts from
    credentials: Path | None = None  # a directory holding agent-<id>.json (``run --secure``)
    restarts: int = 3  # times an agent that lost the world is started again


def agent_args(req: AgentsRequest, agent: str) -> list[str]:
    args = [sys.executable, "-m", "experiments.cli", "agent", "--run", req.run, "--id", agent]
    args += ["--connect", req.connect]
    if req.zenoh_config:
        args += ["--zenoh-config", req.zenoh_config]
    if req.credentials is not None:
        args += ["--access", str(req.credentials / f"agent-{agent}.json")]
    return args


def check(req: AgentsRequest) -> str | None:
    """Why ``req`` cannot start (one line), or None."""
    if not req.ids:
        return "--ids names no agent"
    if len(set(req.ids)) != len(req.ids):
        return f"--ids {','.join(req.ids)}: an agent is named twice"
    if req.restarts < 0:
        return "--restarts must be >= 0"
    if req.credentials is not None:
        missing = [a for a in req.ids if not (req.credentials / f"agent-{a}.json").is_file()]
        if missing:
            where = ", ".join(str(req.credentials / f"agent-{a}.json") for a in missing)
            return f"--credentials: no {where} (copy each agent's file from the world's OUT/.zenoh/)"
    return None


class Supervisor:
    """Starts the agents, restarts one that lost the world, stops them all on request."""

    def __init__(self, req: AgentsRequest) -> None:
        self.req = req
        self.procs: dict[str, subprocess.Popen[bytes]] = {}
        self.status: dict[str, int] = {}  # agent -> its last exit status
        self.starts: dict[str, int] = dict.fromkeys(req.ids, 0)
        self._lock = threading.Lock()
        self._stopping = threading.Event()

    def _start(self, agent: str) -> None:
        with self._lock:
            if self._stopping.is_set():
                return
            log = open(self.req.out / f"agent-{agent}.log", "ab")  # noqa: SIM115 - the child's now
            self.procs[agent] = subprocess.Popen(
                agent_args(self.req, agent),
                stdout=log,
                stderr=log,
                stdin=subprocess.DEVNULL,
                start_new_session=True,
                preexec_fn=die_with_parent(),
            )
            log.close()
            self.starts[agent] += 1

    def run(self) -> int:
        self.req.out.mkdir(parents=True, exist_ok=True)
        for a in self.req.ids:
            self._start(a)
        running = set(self.req.ids)
        while running:
            time.sleep(0.05)
            for a in sorted(running):
                with self._lock:
                    p = self.procs.get(a)
                rc = p.poll() if p is not None else None
                if rc is None:
                    continue
                self.status[a] = rc
                again = rc == 1 and self.starts[a] <= self.req.restarts and not self._stopping.is_set()
                say(f"agent {a} {_describe(rc)}" + ("; starting it again" if again else ""))
                if again:
                    self._start(a)
                else:
                    running.discard(a)
        if self._stopping.is_set():
            return INTERRUPTED
        return 0 if all(rc == 0 for rc in self.status.values()) else 1

    def stop(self) -> None:
        """SIGTERM to every agent's group, SIGKILL to what is left after ``GRACE``."""
        with self._lock:
            self._stopping.set()
            procs = list(self.procs.values())
        terminate(procs, GRACE)
        self.kill_all()

    def kill_all(self) -> None:
        with self._lock:
            procs = list(self.procs.values())
        for p in procs:
            if p.poll() is None:
                _signal(p, signal.SIGKILL)
                p.wait()


def say(line: str) -> None:
    print(f"rasteirinho agents: {line}", file=sys.stderr, flush=True)


def _describe(status: int) -> str:
    if status < 0:
        with contextlib.suppress(ValueError):
            return f"was killed by {signal.Signals(-status).name}"
    return f"exited with status {status}"


def supervise(req: AgentsRequest) -> int:
    """Run the agents until they end; SIGINT/SIGTERM stop them all (status 130)."""
    sup = Supervisor(req)
    previous = {}

    def handler(signum: int, frame: object) -> None:
        threading.Thread(target=sup.stop, daemon=True).start()

    for sig in (signal.SIGINT, signal.SIGTERM):
        previous[sig] = signal.signal(sig, handler)
    try:
        status = sup.run()
    finally:
        sup.kill_all()
        for sig, h in previous.items():
            signal.signal(sig, h)
    if status == INTERRUPTED:
        say("interrupted")
    return status


def parse_ids(text: str) -> tuple[str, ...]:
    return tuple(i.strip() for i in text.split(",") if i.strip())


def from_args(
    run: str,
    connect: str,
    ids: str,
    out: Path | None,
    zenoh_config: str | None,
    credentials: Path | None,
    restarts: int,
) -> AgentsRequest:
    where = out if out is not None else Path("out") / f"agents-{run}"
    return AgentsRequest(run, connect, parse_ids(ids), where, zenoh_config, credentials, restarts)


def check_names(req: AgentsRequest) -> str | None:
    from comms.keys import check_name

    try:
        check_name("run", req.run)
        for a in req.ids:
            check_name("agent", a)
    except ValueError as e:
        return str(e)
    return check(req)


def summary(req: AgentsRequest, ids: Sequence[str]) -> str:
    return f"run {req.run}: agents {','.join(ids)} connecting to {req.connect}"


def add_parsers(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """The ``agents`` and ``router`` subcommands."""
    ag = sub.add_parser("agents", help="start and supervise several of one run's agents on this host")
    ag.add_argument("--run", required=True, help="the run id the world printed")
    ag.add_argument(
        "--connect",
        required=True,
        help="the world's (or this host's router's) endpoint, e.g. tcp/10.0.0.5:7447",
    )
    ag.add_argument("--ids", required=True, metavar="A,B,C", help="the agents to start here")
    ag.add_argument("--zenoh-config", help="a Zenoh JSON5 config file every agent starts from (lease, TLS)")
    ag.add_argument(
        "--credentials",
        type=Path,
        help="a directory with agent-<id>.json for each id (from the world's OUT/.zenoh/, `run --secure`)",
    )
    ag.add_argument("--out", type=Path, help="where the agents' logs go (default out/agents-<run>)")
    ag.add_argument(
        "--restarts",
        type=int,
        default=3,
        help="times an agent that lost the world is started again (default 3)",
    )
    ro = sub.add_parser("router", help="a Zenoh router on this host (a Python session in router mode)")
    ro.add_argument("--listen", action="append", required=True, help="an endpoint to listen on (repeatable)")
    ro.add_argument("--connect", action="append", default=[], help="an endpoint to connect to (repeatable)")
    ro.add_argument("--zenoh-config", help="a Zenoh JSON5 config file to start from")
    ro.add_argument(
        "--access", help="a JSON overlay: the router's certificate and ACL (`python -m comms.tls`)"
    )


def main(args: argparse.Namespace) -> int:
    if args.command == "router":
        from experiments.router import RouterRequest, serve

        return serve(RouterRequest(tuple(args.listen), tuple(args.connect), args.zenoh_config, args.access))
    req = from_args(
        args.run, args.connect, args.ids, args.out, args.zenoh_config, args.credentials, args.restarts
    )
    problem = check_names(req)
    if problem is not None:
        print(f"rasteirinho: {problem}", file=sys.stderr)
        return 2
    say(summary(req, req.ids) + f"; logs in {req.out}")
    return supervise(req)
