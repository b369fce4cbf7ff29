"""Sweeps on a Dask cluster: ``rasteirinho sweep ... --scheduler tcp://HOST:8786`` or ``local:N``.

Whole runs go to Dask workers, never single agents: each (grid point, seed) run is one task that
runs on a worker exactly as ``rasteirinho sweep`` runs it here (its own world and agent processes
in a temporary directory there, or in-process with ``--local``) and sends back its status, its
``result.json`` and the files the run wrote. The sweep (``experiments.sweep``) still writes every
row itself, once per finished run, to ``runs.csv``, and the run's files to
``DIR/runs/<point>-s<seed>/``: resume, the summary and the plots do not know where a run ran.

- ``connect`` opens the client (``local:N`` first starts a ``LocalCluster`` of N one-thread
  worker processes), waits for a worker, and checks that every worker runs this version of
  rasteirinho on this Python minor version; a mismatch is one line (``ClusterError``, exit 2).
  A task checks the version again on the worker that runs it, so a worker that joins later with
  another version fails its tasks with that line instead of running them.
- A worker that dies mid-run (killed, its host gone): the scheduler gives its tasks to another
  worker (Dask's own rescheduling, up to ``distributed.scheduler.allowed-failures`` times). A
  future has one result, so a run gives one row, whichever worker finished it.
- A scenario given as a ``.toml`` path travels as its text: a worker uses the file at the same
  path if it holds the same text (a shared file system), else a copy in its temporary directory.
- Ctrl-C cancels the sweep's tasks; a run already started on a worker finishes there and its
  result is dropped (nothing is written for it here).
"""

from __future__ import annotations

import contextlib
import json
import shutil
import socket
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any

from comms.osutil import write_atomic
from experiments.status import FAILED, INTERRUPTED

WAIT_FOR_WORKERS = 60.0  # [s] a sweep waits this long for its first worker
CONNECT_TIMEOUT = 10.0  # [s] to reach the scheduler
_SPAWN = threading.Lock()  # Launch forks with a preexec_fn: not two of a worker's threads at once


class ClusterError(Exception):
    """A scheduler that cannot be reached or started, no worker, or a version mismatch: one line."""


def project_version() -> str:
    """What must be equal on the sweep's host and every worker: rasteirinho's and Python's versions."""
    try:
        mine = metadata.version("rasteirinho")
    except metadata.PackageNotFoundError:
        mine = "not installed"
    return f"rasteirinho {mine} (Python {sys.version_info.major}.{sys.version_info.minor})"


@dataclass(frozen=True)
class RemoteRun:
    """One (grid point, seed) run as a task carries it."""

    name: str  # <point>-s<seed>: the run directory's name
    source: str  # built-in scenario name or the .toml path on the sweep's host
    toml_text: str | None  # that file's text (None for a built-in scenario)
    overrides: tuple[str, ...]  # the point's --set values and seed=<s>
    local: bool  # in-process (experiments.local) rather than its own processes
    save_recordings: bool
    version: str  # project_version() on the sweep's host


@dataclass(frozen=True)
class RemoteOutcome:
    status: int  # 0 done, 1 failed (a row either way)
    result: dict[str, Any] | None  # result.json's contents
    timing: dict[str, Any]  # run_wall_time, startup_time [s], measured on the worker
    message: str
    files: dict[str, bytes] = field(default_factory=dict)  # what the run wrote (not result.json)
    host: str = ""  # the worker's host name


def _scenario_path(req: RemoteRun, tmp: Path) -> str:
    if req.toml_text is None:
        return req.source
    p = Path(req.source)
    with contextlib.suppress(OSError, UnicodeDecodeError):
        if p.is_file() and p.read_text(encoding="utf-8") == req.toml_text:
            return req.source
    copy = tmp / p.name
    copy.write_text(req.toml_text, encoding="utf-8")
    return str(copy)


def run_on_worker(req: RemoteRun) -> RemoteOutcome:
    """The task: one run on this worker, as ``rasteirinho sweep`` runs it on one host."""
    here = project_version()
    if here != req.version:
        raise ClusterError(f"worker {socket.gethostname()} has {here}, the sweep {req.version}: "
                           "install the same version on every worker")  # fmt: skip
    with tempfile.TemporaryDirectory(prefix="rasteirinho-task-") as d:
        source = _scenario_path(req, Path(d))
        if req.local:
            return _local(source, req.overrides)
        out = Path(d) / req.name
        for attempt in range(2):  # as the sweep does: once more when it failed before a first tick
            status, result, timing, message = _processes(source, req, out)
            if status != FAILED or timing["startup_time"] is not None or attempt == 1:
                break
        files = {
            str(p.relative_to(out)): p.read_bytes()
            for p in sorted(out.rglob("*"))
            if p.is_file() and p.name != "result.json"
        }
        return RemoteOutcome(status, result, timing, message, files, socket.gethostname())


def _local(source: str, overrides: tuple[str, ...]) -> RemoteOutcome:
    from experiments.sweep import _local_run

    t0 = time.monotonic()
    try:
        result = _local_run(source, overrides)
    except Exception as e:  # the run itself failed: a row with status 1 and the reason
        timing = {"run_wall_time": time.monotonic() - t0, "startup_time": 0.0}
        return RemoteOutcome(FAILED, None, timing, f"{type(e).__name__}: {e}", host=socket.gethostname())
    timing = {"run_wall_time": time.monotonic() - t0, "startup_time": 0.0}
    return RemoteOutcome(0, result, timing, "", host=socket.gethostname())


def _processes(source: str, req: RemoteRun, out: Path) -> tuple[int, dict[str, Any] | None, dict, str]:
    from experiments import launcher
    from world.scenario import load_scenario

    shutil.rmtree(out, ignore_errors=True)
    scenario = load_scenario(source, req.overrides)
    viz = ("--save", str((out / "run.rrd").resolve())) if req.save_recordings else ()
    run = launcher.RunRequest(source=source, overrides=req.overrides, out=out, viz_args=viz)
    launch = launcher.Launch(run, scenario)
    t0 = time.monotonic()
    first: list[float] = []
    try:
        with _SPAWN:
            launch.start()
        outcome = launch.watch(lambda t: first.append(time.monotonic() - t0) if not first else None)
    finally:
        launch.kill_all()
        launch.cleanup()
    timing = {"run_wall_time": time.monotonic() - t0, "startup_time": first[0] if first else None}
    return outcome.status, outcome.result, timing, outcome.message


def running(dask_worker: Any) -> list[str]:
    """For ``client.run(running)``: the names of the runs this worker is executing now (a
    task's key is ``<run name>-<ns>``)."""
    return [str(ts.key).rsplit("-", 1)[0] for ts in dask_worker.state.executing]


class Remote:
    """The sweep's side: a Dask client (and the LocalCluster of ``local:N``)."""

    def __init__(self, client: Any, cluster: Any | None, address: str) -> None:
        self.client, self.cluster, self.address = client, cluster, address
        self.version = project_version()
        self._lock = threading.Lock()
        self._futures: set[Any] = set()

    def threads(self) -> int:
        """Worker threads in the cluster now (at least 1)."""
        workers = self.client.scheduler_info(n_workers=-1)["workers"].values()
        return max(1, sum(int(w.get("nthreads", 1)) for w in workers))

    def run(self, req: RemoteRun, out: Path, stopping: threading.Event) -> tuple[int, dict | None, dict, str]:
        """Submit one run, wait for it (or for ``stopping``), write its files under ``out``."""
        future = self.client.submit(run_on_worker, req, key=f"{req.name}-{time.time_ns()}", pure=False)
        with self._lock:
            self._futures.add(future)
        try:
            while not stopping.is_set():
                with contextlib.suppress(TimeoutError):
                    got: RemoteOutcome = future.result(timeout=0.2)
                    break
            else:
                future.cancel()
                return INTERRUPTED, None, {}, ""
        finally:
            with self._lock:
                self._futures.discard(future)
        out.mkdir(parents=True, exist_ok=True)
        for name, data in got.files.items():
            (out / name).parent.mkdir(parents=True, exist_ok=True)
            (out / name).write_bytes(data)
        if got.result is not None:
            write_atomic(out / "result.json", json.dumps(got.result, indent=1).encode())
        return got.status, got.result, got.timing, got.message

    def cancel(self) -> None:
        with self._lock:
            futures = list(self._futures)
        if futures:
            self.client.cancel(futures)

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self.client.close()
        if self.cluster is not None:
            with contextlib.suppress(Exception):
                self.cluster.close()


def connect(scheduler: str, wait: float = WAIT_FOR_WORKERS) -> Remote:
    """``tcp://HOST:PORT`` (a running ``dask scheduler``) or ``local:N`` (a LocalCluster here);
    ClusterError (one line) when it cannot be reached, has no worker, or runs another version."""
    try:
        from distributed import Client, LocalCluster
    except ImportError as e:
        raise ClusterError(f"--scheduler needs dask[distributed]: {e}") from e
    cluster = None
    if scheduler.startswith("local:"):
        try:
            n = int(scheduler.removeprefix("local:"))
        except ValueError:
            n = 0
        if n < 1:
            raise ClusterError(f"--scheduler {scheduler}: local:N needs N >= 1 workers, e.g. local:2")
        try:
            cluster = LocalCluster(
                n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None, host="127.0.0.1"
            )
        except (OSError, RuntimeError, TimeoutError) as e:
            raise ClusterError(f"--scheduler {scheduler}: the local Dask cluster did not start: {e}") from e
        address = cluster.scheduler_address
    elif "://" in scheduler:
        address = scheduler
    else:
        raise ClusterError(f"--scheduler {scheduler}: give tcp://HOST:PORT (a dask scheduler) or local:N")
    try:
        client = Client(cluster if cluster is not None else address, timeout=CONNECT_TIMEOUT)
    except (OSError, TimeoutError) as e:
        if cluster is not None:
            cluster.close()
        raise ClusterError(f"cannot reach the dask scheduler at {address}: {e}") from e
    remote = Remote(client, cluster, address)
    try:
        check_versions(remote, wait)
    except BaseException:
        remote.close()
        raise
    return remote


def check_versions(remote: Remote, wait: float = WAIT_FOR_WORKERS, mine: str | None = None) -> None:
    """Every worker now connected runs ``mine`` (default: this host's project_version())."""
    mine = mine or remote.version
    try:
        remote.client.wait_for_workers(1, timeout=wait)
    except TimeoutError as e:
        raise ClusterError(f"no dask worker joined the scheduler at {remote.address} within {wait:.0f} s; "
                           f"start one with: dask worker {remote.address} --nthreads 1") from e  # fmt: skip
    theirs: dict[str, str] = remote.client.run(project_version)
    bad = {w: v for w, v in theirs.items() if v != mine}
    if bad:
        w, v = sorted(bad.items())[0]
        more = f" (and {len(bad) - 1} more)" if len(bad) > 1 else ""
        raise ClusterError(f"dask worker {w}{more} has {v}, this sweep {mine}: "
                           "install the same version on every worker")  # fmt: skip
