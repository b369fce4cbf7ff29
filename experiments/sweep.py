"""Parameter sweeps: a grid of ``--set`` values × seeds, each run an isolated set of processes.

``rasteirinho sweep SCENARIO --set KEY=V1,V2 ... --seeds N --jobs J --out DIR``:

- the grid (``experiments.grid``) is the cartesian product of every key's values; each point runs
  with seeds ``seed_base .. seed_base + N - 1`` (the override ``seed=<s>``); every point is
  validated before anything runs;
- each run is one ``launcher.Launch`` in ``DIR/runs/<point>-s<seed>/``, J at a time (threads
  driving subprocesses), or with ``--local`` one ``experiments.local.run_local`` in a pool process;
  with ``--scheduler tcp://HOST:PORT`` (or ``local:N``) each run, either kind, on a Dask worker
  (``experiments.cluster``), its files sent back into the same run directory;
- one row per finished run (status 0 or 1; ``experiments.runs``) goes to ``DIR/runs.csv``,
  appended, flushed and fsynced under a lock, so a crash or Ctrl-C loses no finished row; an
  interrupted run writes nothing; a resumed sweep (same DIR) skips the (point values, seed) pairs
  already there and repairs a torn last line;
- at the end ``DIR/summary.csv``, ``effects.csv``, ``conclusions.txt``, ``DIR/plot-<key>.png`` per
  swept key, and a table (``experiments.summary``): per point each rate with its Wilson interval
  and each mean with its Student-t interval over the runs that completed (status 0), and the tests
  of every swept key's effect;
- ``--until-width W --max-seeds M``: after each batch of N seeds, another batch while some point's
  widest rate interval is wider than W, up to M seeds per point (sequential, deterministic seeds).
"""

from __future__ import annotations

import contextlib
import json
import math
import multiprocessing as mp
import signal
import sys
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import Future, ThreadPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from comms.osutil import die_with_parent, write_atomic
from experiments.cluster import ClusterError
from experiments.grid import Axis, Job, Point, expand, jobs, parse_axes, split_values
from experiments.runs import (
    AGENT_METRICS,
    NET_METRICS,
    TIMING,
    TOP_METRICS,
    WALL_COLUMNS,
    RunsFile,
    aggregates,
    cell,
    columns,
    row,
    wall_column,
)  # fmt: skip
from experiments.status import FAILED, INTERRUPTED, bad_input
from experiments.summary import RATES, PointSummary, print_table, summarize, write_all
from world.scenario import Scenario, ScenarioError

_cell = cell  # the cell text of one value in runs.csv (kept under its old name for callers)
__all__ = [
    "AGENT_METRICS", "NET_METRICS", "TIMING", "TOP_METRICS", "WALL_COLUMNS", "Axis", "Job", "Point",
    "RunsFile", "SweepSpec", "aggregates", "columns", "expand", "jobs", "parse_axes", "row", "run_sweep",
    "split_values", "wall_column",
]  # fmt: skip


# ---------------------------------------------------------------------------------------- running


@dataclass(frozen=True)
class SweepSpec:
    source: str  # built-in scenario name or .toml path
    sets: tuple[str, ...]  # KEY=V1,V2,... texts
    seeds: int
    out: Path
    seed_base: int = 0
    jobs: int = 1
    quiet: bool = False
    save_recordings: bool = False  # each run also writes <run dir>/run.rrd through a viewer bridge
    until_width: float | None = None  # add batches of `seeds` seeds while a rate interval is wider
    local: bool = False  # each run in-process (experiments.local: same trajectory hash, no Zenoh)
    max_seeds: int = 0  # the most seeds per point with until_width
    scheduler: str | None = None  # tcp://HOST:PORT or local:N: each run on a Dask worker


class _Runner:
    """Runs jobs from worker threads; ``stop()`` (main thread) ends in-flight runs via their Launch."""

    def __init__(self, spec: SweepSpec, axes: Sequence[Axis], scenarios: Mapping[str, Scenario]) -> None:
        self.spec, self.axes, self.scenarios = spec, axes, scenarios
        self.stopping = threading.Event()
        self._lock = threading.Lock()
        self._spawn_lock = threading.Lock()  # Launch forks with a preexec_fn: not two threads at once
        self.inflight: dict[str, Any] = {}  # job name -> launcher.Launch
        self.fraction: dict[str, float] = {}  # job name -> sim time done / duration, while running
        self.runs_file: RunsFile | None = None
        self.remote = None  # --scheduler: the Dask client every run goes through
        if spec.scheduler is not None:
            from experiments import cluster

            self.remote = cluster.connect(spec.scheduler)  # ClusterError: one line, exit 2
        # --local: a fork pool started before any thread (forking a threaded process is unsafe)
        self.pool = (
            mp.get_context("fork").Pool(spec.jobs, _pool_setup, (die_with_parent(),))
            if spec.local and self.remote is None
            else None
        )
        # runs in flight: --jobs here; on a cluster every worker thread's worth, queued there
        self.jobs = spec.jobs if self.remote is None else max(spec.jobs, 2 * self.remote.threads())

    def execute(self, job: Job) -> int | None:
        """Run one job (retrying once a run that failed before its first tick, e.g. a port clash);
        None when the sweep stopped before it began."""
        for attempt in range(2):
            if self.stopping.is_set():
                return None
            status, result, timing, message = self._launch(job)
            if status != FAILED or timing["startup_time"] is not None or attempt == 1:
                break
        if status in (0, FAILED):
            assert self.runs_file is not None
            self.runs_file.append(row(job, self.axes, status, result, timing, message))
        return status

    def _launch(self, job: Job) -> tuple[int, dict[str, Any] | None, dict[str, Any], str]:
        from experiments import launcher

        scenario = self.scenarios[job.point.id]
        out = self.spec.out / "runs" / job.name
        with contextlib.suppress(FileNotFoundError):
            (out / "result.json").unlink()  # an interrupted earlier attempt's must not be read
        overrides = (*job.point.overrides(self.axes), f"seed={job.seed}")
        if self.remote is not None:
            return self._remote(job, out, overrides)
        if self.pool is not None:
            return self._local(out, overrides)
        viz = ("--save", str((out / "run.rrd").resolve())) if self.spec.save_recordings else ()
        req = launcher.RunRequest(source=self.spec.source, overrides=overrides, out=out, viz_args=viz)
        launch = launcher.Launch(req, scenario)
        t0 = time.monotonic()
        first: list[float] = []

        def on_progress(t: float) -> None:
            if not first:
                first.append(time.monotonic() - t0)
            self.fraction[job.name] = min(1.0, t / scenario.duration) if scenario.duration > 0 else 1.0

        self.fraction[job.name] = 0.0
        try:
            with self._spawn_lock:
                launch.start()
            with self._lock:
                late = self.stopping.is_set()
                if not late:
                    self.inflight[job.name] = launch
            if late:  # stop() ran between our check and start(): it could not see this launch
                launch.stop()
            outcome = launch.watch(on_progress)
        finally:
            launch.kill_all()
            with self._lock:
                self.inflight.pop(job.name, None)
            self.fraction.pop(job.name, None)
        timing = {"run_wall_time": time.monotonic() - t0, "startup_time": first[0] if first else None}
        return outcome.status, outcome.result, timing, outcome.message

    def _local(self, out: Path, overrides: tuple[str, ...]) -> tuple[int, dict[str, Any] | None, dict, str]:
        """One run in a pool process: the world's Sim and the agents' pipelines in lockstep."""
        assert self.pool is not None
        t0 = time.monotonic()
        pending = self.pool.apply_async(_local_run, (self.spec.source, overrides))
        while not pending.ready():
            if self.stopping.is_set():
                return INTERRUPTED, None, {}, ""
            pending.wait(0.2)
        timing = {"run_wall_time": time.monotonic() - t0, "startup_time": 0.0}
        try:
            result = pending.get()
        except Exception as e:  # the run itself failed: a row with status 1 and the reason
            return FAILED, None, timing, f"{type(e).__name__}: {e}"
        out.mkdir(parents=True, exist_ok=True)
        write_atomic(out / "result.json", json.dumps(result, indent=1).encode())
        return 0, result, timing, ""

    def _remote(self, job: Job, out: Path, overrides: tuple[str, ...]) -> tuple[int, dict | None, dict, str]:
        """One run on a Dask worker (experiments.cluster), its files written back under ``out``."""
        from experiments.cluster import RemoteRun

        assert self.remote is not None
        source = self.spec.source
        text = Path(source).read_text(encoding="utf-8") if source.endswith(".toml") else None
        req = RemoteRun(job.name, source, text, overrides, self.spec.local, self.spec.save_recordings,
                        self.remote.version)  # fmt: skip
        return self.remote.run(req, out, self.stopping)

    def close(self) -> None:
        if self.pool is not None:
            self.pool.terminate()
            self.pool.join()
        if self.remote is not None:
            self.remote.close()

    def stop(self) -> None:
        if self.pool is not None:
            self.pool.terminate()
        if self.remote is not None:
            self.remote.cancel()
        with self._lock:
            self.stopping.set()
            launches = list(self.inflight.values())
        threads = [threading.Thread(target=la.stop, daemon=True) for la in launches]
        for t in threads:
            t.start()
        for t in threads:
            t.join()


def _pool_setup(with_parent: Callable[[], None]) -> None:
    """A ``--local`` pool process dies with the sweep, and leaves Ctrl-C to it: the sweep stops
    the pool, so an interrupted run never becomes a failed row."""
    with_parent()
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)  # not the sweep's handler, which only sets a flag


def _local_run(source: str, overrides: tuple[str, ...]) -> dict[str, Any]:
    """A pool process's job (``--local``): the run's result.json contents."""
    from experiments.local import run_local
    from world.scenario import load_scenario

    t0 = time.monotonic()
    result = run_local(load_scenario(source, overrides)).result
    return {**result, "mode": "local", "completed": True, "wall_time": time.monotonic() - t0}


def _prepare(spec: SweepSpec) -> tuple[list[Axis], list[Point], dict[str, Scenario]]:
    """Parse and validate every grid point (raises ScenarioError, one line)."""
    from experiments.validate import validated

    file = Path(spec.source).name if spec.source.endswith(".toml") else f"{spec.source}.toml"
    axes = parse_axes(spec.sets, file)
    points = expand(axes)
    scenarios = {p.id: validated(spec.source, (*p.overrides(axes), f"seed={spec.seed_base}")) for p in points}
    return axes, points, scenarios


def run_sweep(spec: SweepSpec) -> int:
    """The whole sweep; exit status 0 done, 1 some run failed, 2 bad input, 130 interrupted."""
    try:
        return _sweep(spec)
    except KeyboardInterrupt:  # outside the runs (validating, summarizing): nothing to stop
        print("rasteirinho: sweep interrupted", file=sys.stderr)
        return INTERRUPTED


def _sweep(spec: SweepSpec) -> int:
    if spec.seeds < 1:
        return bad_input(f"--seeds must be at least 1, not {spec.seeds}")
    if spec.jobs < 1:
        return bad_input(f"--jobs must be at least 1, not {spec.jobs}")
    if spec.until_width is not None and not 0.0 < spec.until_width < 1.0:
        return bad_input(f"--until-width must be a rate interval width in (0, 1), not {spec.until_width}")
    if spec.until_width is not None and spec.max_seeds < spec.seeds:
        return bad_input(f"--max-seeds ({spec.max_seeds}) must be at least --seeds ({spec.seeds})")
    try:
        axes, points, scenarios = _prepare(spec)
        agent_ids = list(dict.fromkeys(a.id for s in scenarios.values() for a in s.agents))
        header = columns(axes, agent_ids)
    except ScenarioError as e:
        return bad_input(str(e))
    out = spec.out
    try:
        out.mkdir(parents=True, exist_ok=True)
        meta = out / "sweep.json"
        if meta.exists() and json.loads(meta.read_text()).get("scenario") != spec.source:
            return bad_input(f"{out} holds a sweep of another scenario; pass another --out DIR")
        write_atomic(meta, json.dumps({"scenario": spec.source, "sets": list(spec.sets)}).encode())
        runs_file = RunsFile(out / "runs.csv", header)
        existing = runs_file.load()
    except ValueError as e:
        return bad_input(f"{out / 'runs.csv'}: {e}; pass another --out DIR or the same --set keys")
    except OSError as e:
        return bad_input(
            f"{out}: cannot write there ({e.strerror}); pass --out DIR with a writable directory"
        )
    try:
        runner = _Runner(spec, axes, scenarios)
    except ClusterError as e:  # --scheduler: unreachable, no worker, another version
        return bad_input(str(e))
    try:
        return _batches(spec, axes, points, runs_file, existing, runner)
    finally:
        runner.close()


def _batches(
    spec: SweepSpec, axes: Sequence[Axis], points: Sequence[Point], runs_file: RunsFile,
    existing: list[dict[str, str]], runner: _Runner,
) -> int:  # fmt: skip
    out = spec.out
    seeds, errors = spec.seeds, []
    while True:
        done_keys = {(*(r[a.key] for a in axes), r["seed"]) for r in existing}
        all_jobs = jobs(points, seeds, spec.seed_base)
        todo = [j for j in all_jobs if (*j.point.values, str(j.seed)) not in done_keys]
        runs_file.open()
        runner.runs_file = runs_file
        try:
            status, batch_errors = _drive(runner, todo, skipped=len(all_jobs) - len(todo))
        finally:
            runs_file.close()
        errors += batch_errors
        if status == INTERRUPTED:
            print(f"rasteirinho: sweep interrupted; finished runs are in {out / 'runs.csv'}, "
                  "rerun the same command to resume", file=sys.stderr)  # fmt: skip
            return INTERRUPTED
        existing = runs_file.load()
        more = _more_seeds(spec, seeds, summarize(existing, axes, points))
        if not more:
            break
        seeds = more
    summaries = summarize(existing, axes, points)
    plots, found = write_all(summaries, axes, out)
    if not spec.quiet:
        print_table(summaries, axes, f"{spec.source}: {len(points)} point(s) × {seeds} seed(s)")
        for line in found:
            print(line)
        print(f"rows in {out / 'runs.csv'}, summary in {out / 'summary.csv'}, tests in "
              f"{out / 'effects.csv'}, {len(plots)} plot(s) in {out}")  # fmt: skip
    failed = sum(s.failed for s in summaries)
    for e in errors:
        print(f"rasteirinho: {e}", file=sys.stderr)
    if failed:
        print(f"rasteirinho: {failed} run(s) failed (status 1); see their world.log under {out / 'runs'}",
              file=sys.stderr)  # fmt: skip
    return FAILED if failed or errors else 0


def _more_seeds(spec: SweepSpec, seeds: int, summaries: Sequence[PointSummary]) -> int | None:
    """Sequential sweeps (``--until-width W``): while some point's widest rate interval is wider
    than W, the next batch of ``--seeds`` seeds (deterministic: they continue from the last one),
    up to ``--max-seeds``. None when the sweep is done."""
    if spec.until_width is None or seeds >= spec.max_seeds:
        return None
    widest = max((s.metrics[m].width for s in summaries for m in RATES if s.metrics[m].n), default=math.inf)
    if widest <= spec.until_width:
        return None
    if not spec.quiet:
        last = spec.seed_base + min(spec.max_seeds, seeds + spec.seeds) - 1
        print(f"widest rate interval {widest:.2f} > {spec.until_width}: adding seeds "
              f"{spec.seed_base + seeds}..{last}", file=sys.stderr)  # fmt: skip
    return min(spec.max_seeds, seeds + spec.seeds)


def _drive(runner: _Runner, todo: Sequence[Job], skipped: int) -> tuple[int, list[str]]:
    """Run the jobs J at a time under a progress bar; SIGINT/SIGTERM stop them (status 130)."""
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    requested = threading.Event()

    def handler(signum: int, frame: object) -> None:
        requested.set()  # the loop below does the stopping: no locks taken in a signal handler

    in_main = threading.current_thread() is threading.main_thread()
    previous = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)} if in_main else {}
    done = 0
    errors: list[str] = []
    columns = (
        TextColumn("[bold]sweep"),
        BarColumn(),
        TextColumn("{task.fields[done]}/{task.total:.0f} done, {task.fields[running]} running, "
                   "{task.fields[left]} left{task.fields[skipped]}"),
        TimeElapsedColumn(),
        TextColumn("ETA"),
        TimeRemainingColumn(),
    )  # fmt: skip
    progress = Progress(*columns, console=Console(stderr=True), disable=runner.spec.quiet)
    note = f" ({skipped} already in runs.csv)" if skipped else ""
    pool = ThreadPoolExecutor(max_workers=runner.jobs, thread_name_prefix="sweep")
    try:
        with progress:
            n = len(todo)
            task = progress.add_task("sweep", total=n, done=0, running=0, left=n, skipped=note)
            futures: dict[Future[int | None], Job] = {pool.submit(runner.execute, j): j for j in todo}
            pending = set(futures)
            while pending:
                finished, pending = wait(pending, timeout=0.2)
                for f in finished:
                    if f.cancelled():
                        continue
                    exc = f.exception()
                    if exc is not None:
                        errors.append(f"{futures[f].name}: {exc!r}")
                    elif f.result() in (0, FAILED):
                        done += 1
                if requested.is_set() and not runner.stopping.is_set():
                    for f in pending:
                        f.cancel()
                    runner.stop()
                running = len(runner.fraction)
                progress.update(
                    task,
                    completed=done + sum(runner.fraction.values()),
                    done=done,
                    running=running,
                    left=max(0, len(todo) - done - running),
                )
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
        for s, h in previous.items():
            signal.signal(s, h)
    return (INTERRUPTED if requested.is_set() else 0), errors
