"""Start one run as real OS processes (one world, one per agent), watch it, stop it cleanly.

Children get their own process group and a parent-death signal, so Ctrl-C, SIGTERM or the
launcher dying leaves no process behind; the world writes ``result.json`` atomically itself, so a
killed launcher never takes a finished result with it. The agents are forked from one template
process per run that has imported their modules already (``experiments.forkserver``). A stop
that arrives while the processes are still being started prevents the rest from starting
(tests/test_faults.py interrupts runs at random instants, start-up included).

``secure`` runs (docs/security.md) get fresh Zenoh credentials per process in ``OUT/.zenoh/``
(private, removed when the run ends) and the world enforces Zenoh access control: user names
and passwords (``secure_mode="users"``) or, over mutual TLS, certificates whose common names are
the ACL's subjects (``"certs"``, ``comms.tls``).

``remote_agents`` are not started here: the world waits for them to join from another host, and
the launcher prints the ``rasteirinho agents`` command that starts them there
(docs/multi-host.md).
"""

from __future__ import annotations

import contextlib
import json
import secrets
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from agents import fieldcache
from comms import session
from comms.osutil import Child, die_with_parent, terminate
from comms.osutil import signal_group as _signal
from experiments import forkserver
from world import maps
from world.join import PREFIX
from world.scenario import Scenario

GRACE = 2.0  # [s] between SIGTERM and SIGKILL when stopping children
WORLD_GONE = 1.0  # [s] the world may take this long to exit after an agent left because it went
TEMPLATE_EXIT_WAIT = 2.0  # [s] for a template that stopped answering to show how it ended


@dataclass(frozen=True)
class RunRequest:
    source: str  # built-in name or .toml path
    overrides: tuple[str, ...] = ()
    out: Path = Path("out")
    speed: float | None = None  # None = as fast as possible
    mode: str = "lockstep"  # or "realtime" (world.runtime): free-running, peer traffic over UDP
    run_id: str = field(default_factory=lambda: "r" + secrets.token_hex(4))
    host: str = session.LOOPBACK
    extra_world_args: tuple[str, ...] = ()
    viz_args: tuple[str, ...] = ()  # when given, a viewer bridge runs with these flags (viz.bridge)
    zenoh_config: Path | None = None  # a Zenoh JSON5 file every process starts from (TLS, say)
    secure: bool = False  # per-process Zenoh credentials and the world's access control
    secure_mode: str = "users"  # "users": user/password; "certs": mutual TLS, certificate ACL
    remote_agents: tuple[str, ...] = ()  # started elsewhere (`rasteirinho agents`), waited for here
    port: int | None = None  # the world's port; None: a free one
    join_timeout: float | None = None  # [s] for every agent to join; None: the world's default (world.join)
    rejoin_wait: float = 0.0  # [s] the run goes on when every agent not done is down, for a rejoin


@dataclass
class RunOutcome:
    status: int  # 0 completed, 1 failure, 130 interrupted
    result: dict[str, Any] | None
    message: str = ""
    processes: list[Child] = field(default_factory=list)


def cli_command(*args: str) -> list[str]:
    return [sys.executable, "-m", "experiments.cli", *args]


class Launch:
    """One run in flight: spawns, watches and stops its processes."""

    def __init__(self, req: RunRequest, scenario: Scenario) -> None:
        self.req, self.scenario = req, scenario
        self.port = req.port or session.free_port(req.host, udp=req.mode == "realtime")
        proto = "tls" if req.secure and req.secure_mode == "certs" else "tcp"
        self.endpoint = session.endpoint(req.host, self.port, proto)
        self.remote_command: str = ""  # what to run on the other host (remote_agents)
        self.out = req.out
        self.procs: dict[str, Child] = {}
        self.template: forkserver.Template | None = None  # forks the local agents
        self.world: subprocess.Popen[bytes] | None = None
        self._stopping = threading.Event()
        self._procs_lock = threading.Lock()  # spawning vs stopping: nothing starts after a stop
        self.credentials: session.Credentials | None = None
        self._ticking = threading.Event()  # the world has reported a first tick
        self.bridge_failure: str | None = None  # the viewer bridge died before the first tick
        self.agent_failure: str | None = None  # an agent died before the first tick (world still up)

    def _popen(
        self, name: str, args: list[str], stdout: int | None = None, stdin: int | None = None
    ) -> subprocess.Popen[bytes]:
        log = open(self.out / f"{name}.log", "wb")  # noqa: SIM115 - closed by the child's exit
        try:
            return subprocess.Popen(
                args,
                stdout=stdout if stdout is not None else log,
                stderr=log,
                stdin=stdin if stdin is not None else subprocess.DEVNULL,
                start_new_session=True,
                preexec_fn=die_with_parent(),
            )
        finally:
            log.close()

    def _spawn(self, name: str, args: list[str], stdout: int | None = None) -> subprocess.Popen[bytes] | None:
        with self._procs_lock:
            if self._stopping.is_set():
                return None
            p = self._popen(name, args, stdout)
            self.procs[name] = p
            return p

    def _fork(self, name: str, args: list[str]) -> Child | None:
        """An agent, forked from the run's template (started on the first call)."""
        with self._procs_lock:
            if self._stopping.is_set():
                return None
            if self.template is None:
                args_t = [sys.executable, "-m", "experiments.forkserver"]
                proc = self._popen("forkserver", args_t, stdout=subprocess.PIPE, stdin=subprocess.PIPE)
                self.template = forkserver.Template(proc)
            p = self.template.fork(name, args, str(self.out / f"{name}.log"))
            if p is not None:
                self.procs[name] = p
            elif self.agent_failure is None:  # not stopped: the template died or did not answer
                self.agent_failure = self._template_failure(f"could not start agent {name[len('agent-') :]}")
            return p

    def _template_failure(self, what: str) -> str:
        """One line: what failed, why the template says it did (the tail of its log)."""
        t = self.template
        status = None
        if t is not None:
            try:  # its pipe ends as it exits, a moment before its status can be had: give it that
                status = t.proc.wait(timeout=TEMPLATE_EXIT_WAIT)
            except subprocess.TimeoutExpired:
                status = None  # alive, and it did not answer
        state = _describe(status) if status is not None else "did not answer"
        tail = _tail(self.out / "forkserver.log", lines=1)
        return f"{what}: the agents' template {state}" + (f": {tail}" if tail else "")

    def _snapshot(self) -> list[Child]:
        with self._procs_lock:
            return list(self.procs.values())

    def start(self) -> subprocess.Popen[bytes] | None:
        """Spawn the run's processes; None if a stop came first (then nothing more starts)."""
        self.out.mkdir(parents=True, exist_ok=True)
        fieldcache.prepare(maps.build(self.scenario).known())  # the agents' map fields, built once
        r = self.req
        ids = [a.id for a in self.scenario.agents]
        common: list[str] = ["--zenoh-config", str(r.zenoh_config)] if r.zenoh_config else []
        access: dict[str, list[str]] = {}
        unknown = sorted(set(r.remote_agents) - set(ids))
        if unknown:
            raise ValueError(f"remote agents {','.join(unknown)}: not agents of this scenario")
        if r.secure:
            creds = self._credentials(ids)
            self.credentials = creds
            access = {"world": ["--access", str(creds.world)]}
            access |= {a: ["--access", str(creds.agents[a])] for a in ids}
        world_args = [
            "world",
            r.source,
            "--run",
            r.run_id,
            "--listen",
            self.endpoint,
            "--progress",
            "--no-validate",
        ]
        world_args += ["--result", str(self.out / "result.json"), *common, *access.get("world", [])]
        for o in r.overrides:
            world_args += ["--set", o]
        if r.speed is not None:
            world_args += ["--speed", str(r.speed)]
        if r.mode != "lockstep":
            world_args += ["--mode", r.mode]
        if r.join_timeout is not None:
            world_args += ["--join-timeout", str(r.join_timeout)]
        if r.rejoin_wait > 0:
            world_args += ["--rejoin-wait", str(r.rejoin_wait)]
        world_args += list(r.extra_world_args)
        if r.viz_args:
            world_args += ["--observers", "1"]
            bridge = [sys.executable, "-m", "viz.bridge", "--run", r.run_id, "--connect", self.endpoint]
            if self.credentials is not None:  # the bridge takes one file: its credentials
                bridge += ["--zenoh-config", str(self.credentials.viewer)]
            else:
                bridge += common
            viz = self._spawn("viz", [*bridge, *r.viz_args], stdout=subprocess.PIPE)
            threading.Thread(target=self._relay_bridge, args=(viz,), daemon=True).start()
        world = self.world = self._spawn("world", cli_command(*world_args), stdout=subprocess.PIPE)
        for a in ids:
            if a in r.remote_agents:
                continue
            agent = ["agent", "--run", r.run_id, "--id", a, "--connect", self.endpoint]
            if self._fork(f"agent-{a}", [*agent, *common, *access.get(a, [])]) is None:
                break  # stopped, or the template failed (agent_failure says so)
        if self.template is not None:
            self.template.close()  # no more agents: it exits once they are all gone
        if self.agent_failure is not None:
            self.stop()
        if r.remote_agents:
            self.remote_command = remote_command(
                r.run_id, self.endpoint, r.remote_agents, r.zenoh_config, self.credentials
            )
            sys.stderr.write(
                f"rasteirinho: the world waits for agents {','.join(r.remote_agents)} at {self.endpoint}; "
                f"on their host run:\n  {self.remote_command}\n"
            )
            if self.credentials is not None:
                sys.stderr.write(
                    f"  (copy {self.credentials.directory}/agent-<id>.json there first, into the directory "
                    "--credentials names: each agent's own file only)\n"
                )
            if r.secure and r.secure_mode == "certs":
                sys.stderr.write(
                    "  or through a router on that host (copy router.json too): rasteirinho router --listen "
                    f"tls/127.0.0.1:7448 --connect {self.endpoint} --access DIR/router.json, "
                    "and the agents with --connect tls/127.0.0.1:7448\n"
                )
            sys.stderr.flush()
        return world

    def _credentials(self, ids: list[str]) -> session.Credentials:
        """Fresh per-process credentials in OUT/.zenoh: user/password or certificates."""
        r, where = self.req, self.out / ".zenoh"
        if r.secure_mode == "users":
            return session.write_credentials(where, r.run_id, ids)
        if r.secure_mode != "certs":
            raise ValueError(f"secure mode {r.secure_mode!r}: expected 'users' or 'certs'")
        from comms import tls

        hosts = [r.host, *(["localhost"] if r.host == session.LOOPBACK else [])]
        files = tls.write_certificates(where, hosts, ids, acls=tls.run_acls(r.run_id, ids))
        return session.Credentials(
            where,
            files.overlays[tls.WORLD_CN],
            {a: files.overlays[tls.agent_cn(a)] for a in ids},
            files.overlays[tls.VIEWER_CN],
        )

    def _relay_bridge(self, viz: subprocess.Popen[bytes]) -> None:
        """Relay the bridge's output; if it dies before the first tick, the world (waiting for
        it to join) would wait ``join_timeout`` in vain: stop the run and say why."""
        _relay(viz, self.out / "viz.out")
        status = viz.wait()
        if not self._ticking.is_set() and not self._stopping.is_set():
            tail = _tail(self.out / "viz.log")
            self.bridge_failure = f"the viewer bridge {_describe(status)} before the run started" + (
                f": {tail}" if tail else f"; see {self.out / 'viz.log'}"
            )
            self.stop()

    def watch(self, on_progress: Callable[[float], None] | None = None) -> RunOutcome:
        world = self.world
        if world is None:  # stopped before the world was started
            self._reap(timeout=GRACE)
            return RunOutcome(130, None, "interrupted", self._snapshot())
        assert world.stdout is not None
        threading.Thread(target=self._watch_joining, args=(world,), daemon=True).start()
        for line in world.stdout:  # "t <sim time>" lines until the world exits
            parts = line.split()
            if len(parts) == 2 and parts[0] == b"t":
                self._ticking.set()
                if on_progress:
                    on_progress(float(parts[1]))
        status = world.wait()
        # agents leave by themselves when the world goes (within ~0.3 s); one that never reached
        # it (the world died starting up) would keep trying: stop it
        self._reap(timeout=1.0, then=signal.SIGTERM)
        self._end_template(GRACE)  # it has reaped them all: it ends too
        self._remove_partial()
        result_path = self.out / "result.json"
        result = json.loads(result_path.read_text()) if result_path.exists() else None
        procs = self._snapshot() + ([self.template.proc] if self.template is not None else [])
        if self.bridge_failure is not None:
            return RunOutcome(1, result, self.bridge_failure, procs)
        if self.agent_failure is not None:
            return RunOutcome(1, result, self.agent_failure, procs)
        if self._stopping.is_set():
            return RunOutcome(130, result, "interrupted", procs)
        others = {n: p.returncode for n, p in self.procs.items() if n != "world"}
        if status != 0 or result is None:
            said = _said(self.out / "world.log")
            if said:  # the world's own one-line account (a join timeout): that is the message
                return RunOutcome(1, result, said, procs)
            tail = _tail(self.out / "world.log")
            msg = f"world {_describe(status)}; agents exited with {others}"
            return RunOutcome(1, result, f"{msg}: {tail}" if tail else msg, procs)
        bad = {n: rc for n, rc in others.items() if rc not in (0, None)}
        msg = f"agents exited with {bad}" if bad else ""
        return RunOutcome(0, result, msg, procs)

    def _watch_joining(self, world: subprocess.Popen[bytes]) -> None:
        """Until the first tick: an agent process that ends while the world still waits for it
        would cost the whole join timeout; stop the run at once and say which and why."""
        while not self._ticking.wait(0.1) and not self._stopping.is_set() and world.poll() is None:
            for name, p in list(self.procs.items()):
                status = p.poll() if name.startswith("agent-") else None
                if status is not None and not self._world_ends(world) and not self._ticking.is_set():
                    tail = _tail(self.out / f"{name}.log", lines=1)
                    self.agent_failure = (
                        f"agent {name[len('agent-') :]} {_describe(status)} before joining"
                        + (f": {tail}" if tail else f"; see {self.out / (name + '.log')}")
                    )
                    self.stop()
                    return

    @staticmethod
    def _world_ends(world: subprocess.Popen[bytes]) -> bool:
        """The world exits within ``WORLD_GONE``: an agent that has just left saw it go (a world
        that gives up on a join withdraws its token, then takes a moment to exit), and the world's
        own account is the run's."""
        with contextlib.suppress(subprocess.TimeoutExpired):
            world.wait(WORLD_GONE)
        return world.poll() is not None

    def _reap(self, timeout: float, then: int | None = None) -> None:
        """Wait up to ``timeout`` [s] for every child; then signal ``then`` and wait ``GRACE``;
        then kill what is left."""
        deadline = time.monotonic() + timeout
        for p in self._snapshot():
            with contextlib.suppress(subprocess.TimeoutExpired):
                p.wait(max(0.0, deadline - time.monotonic()))
        if then is not None:
            left = [p for p in self._snapshot() if p.poll() is None]
            for p in left:
                _signal(p, then)
            deadline = time.monotonic() + GRACE
            for p in left:
                with contextlib.suppress(subprocess.TimeoutExpired):
                    p.wait(max(0.0, deadline - time.monotonic()))
        self.kill_all()

    def _end_template(self, timeout: float) -> None:
        """The template, after its children: it exits once they are reaped; else it is killed."""
        t = self.template
        if t is None:
            return
        t.close()
        with contextlib.suppress(subprocess.TimeoutExpired):
            t.proc.wait(timeout)
        if t.proc.poll() is None:
            _signal(t.proc, signal.SIGKILL)
            t.proc.wait()

    def stop(self) -> None:
        """Ask every child to stop (SIGTERM), then kill what is left after a grace period."""
        with self._procs_lock:
            self._stopping.set()
            procs = list(self.procs.values())
        terminate(procs, GRACE)
        self.kill_all()

    def kill_all(self) -> None:
        for p in self._snapshot():
            if p.poll() is None:
                _signal(p, signal.SIGKILL)
                p.wait()
        self._end_template(GRACE)

    def _remove_partial(self) -> None:
        """A world killed while writing leaves its temporary file (never a partial result.json)."""
        for tmp in self.out.glob(".result.json.*.tmp"):
            with contextlib.suppress(OSError):
                tmp.unlink()

    def cleanup(self) -> None:
        """Remove this run's credentials (a finished run needs them no more) and partial files."""
        if self.credentials is not None:
            shutil.rmtree(self.credentials.directory, ignore_errors=True)
        self._remove_partial()


def remote_command(
    run_id: str,
    endpoint: str,
    ids: Sequence[str],
    zenoh_config: Path | None = None,
    credentials: session.Credentials | None = None,
) -> str:
    """The ``rasteirinho agents`` command line that starts ``ids`` on another host."""
    words = ["rasteirinho", "agents", "--run", run_id, "--connect", endpoint, "--ids", ",".join(ids)]
    if zenoh_config is not None:
        words += ["--zenoh-config", str(zenoh_config)]
    if credentials is not None:
        words += ["--credentials", str(credentials.directory)]
    return " ".join(words)


def _describe(status: int) -> str:
    if status < 0:
        with contextlib.suppress(ValueError):
            return f"was killed by {signal.Signals(-status).name}"
    return f"exited with status {status}"


def _relay(p: subprocess.Popen[bytes], copy: Path) -> None:
    """The bridge's stdout (the web viewer's URL) reaches the user's terminal, and a file."""
    assert p.stdout is not None
    with open(copy, "wb") as f:
        for line in p.stdout:
            f.write(line)
            f.flush()
            sys.stderr.write(f"viewer: {line.decode(errors='replace')}")
            sys.stderr.flush()


def _said(path: Path) -> str:
    """The world's last own failure line in its log (``world.join.PREFIX``), without the prefix."""
    try:
        text = path.read_text(errors="replace").splitlines()
    except OSError:
        return ""
    mine = [line[len(PREFIX) :].strip() for line in text if line.startswith(PREFIX)]
    return mine[-1] if mine else ""


def _tail(path: Path, lines: int = 3) -> str:
    try:
        text = path.read_text(errors="replace").strip().splitlines()
    except OSError:
        return ""
    return " | ".join(text[-lines:])


def run(
    req: RunRequest, scenario: Scenario, on_progress: Callable[[float], None] | None = None
) -> RunOutcome:
    """Launch, watch and clean up one run; SIGINT/SIGTERM stop it with no process left."""
    launch = Launch(req, scenario)
    previous: dict[int, Any] = {}

    def handler(signum: int, frame: object) -> None:
        threading.Thread(target=launch.stop, daemon=True).start()

    in_main = threading.current_thread() is threading.main_thread()
    if in_main:
        for sig in (signal.SIGINT, signal.SIGTERM):
            previous[sig] = signal.signal(sig, handler)
    try:
        launch.start()
        return launch.watch(on_progress)
    finally:
        launch.kill_all()
        launch.cleanup()
        if in_main:
            for signum, h in previous.items():
                signal.signal(signum, h)


def summarize(result: dict[str, Any]) -> list[tuple[str, Sequence[object]]]:
    """Rows of the metrics table: (agent id, values in ``COLUMNS`` order)."""
    rows: list[tuple[str, Sequence[object]]] = []
    for aid, m in result["agents"].items():
        rows.append((aid, [m[c] for c, _ in COLUMNS]))
    return rows


COLUMNS = (
    ("arrived", "arrived"),
    ("time_to_goal", "time to goal [s]"),
    ("path_length", "path [m]"),
    ("min_clearance", "min clearance [m]"),
    ("min_agent_distance", "min agent dist [m]"),
    ("collisions", "collisions"),
    ("iae", "IAE [m s]"),
    ("avg_speed", "avg speed [m/s]"),
    ("loc_rmse", "loc RMSE [m]"),
)
