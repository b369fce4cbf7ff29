"""The ``local`` engine of ``rasteirinho compare``: a sweep stepped in-process.

The same grid, seeds, ``runs.csv`` columns and summary files as ``experiments.sweep.run_sweep``
(its ``parse_axes``, ``expand``, ``jobs``, ``columns``, ``row``, ``RunsFile`` and the summary's
``write_all``), but each member is ``experiments.local.run_local`` in one of J worker processes
instead of a world and one process per agent over Zenoh: the same trajectory (equal
``trajectory_sha256``, tests/test_baseline_planners.py checks it for a planner), without the
processes' start-up cost. Wall-clock columns (``wall_time``, ``run_wall_time``) are this
process's; ``startup_time`` is empty. Resumable like a sweep: the (values, seed) pairs already in
``runs.csv`` are skipped. The first seed's member of each point also keeps its trajectories in
``traj/<point>-s<seed>.json`` (for the compare plot, without replaying it).
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from multiprocessing import get_context
from pathlib import Path
from typing import Any

from comms.osutil import write_atomic
from experiments.status import BAD_INPUT, FAILED, INTERRUPTED


def member(
    source: str, overrides: Sequence[str], keep: bool
) -> tuple[int, dict[str, Any] | None, Any, float, str]:
    """One run in this process: (status, result, trajectories or None, wall time [s], message)."""
    from experiments.local import run_local
    from experiments.validate import validated

    t0 = time.monotonic()
    try:
        run = run_local(validated(source, overrides))
    except Exception as e:  # a planner or solver failure is the run's status 1, like a crashed process
        return FAILED, None, None, time.monotonic() - t0, f"{type(e).__name__}: {e}"
    wall = time.monotonic() - t0
    result: dict[str, Any] = dict(run.result)
    result.update(completed=True, wall_time=wall, ticks_per_s=result["ticks"] / wall if wall > 0 else None)
    traj = None
    if keep:
        traj = {a: [(round(p[0], 4), round(p[1], 4)) for p in tr] for a, tr in run.trajectories.items()}
    return 0, result, traj, wall, ""


def run_local_sweep(
    source: str, sets: Sequence[str], seeds: int, seed_base: int, jobs: int, out: Path, quiet: bool
) -> int:
    """The sweep of ``sets`` x seeds over ``source`` in ``out``; the status of ``run_sweep``."""
    from experiments.summary import summarize, write_all
    from experiments.sweep import RunsFile, columns, expand, parse_axes, row
    from experiments.sweep import jobs as job_list
    from experiments.validate import validated
    from world.scenario import ScenarioError

    file = Path(source).name if source.endswith(".toml") else f"{source}.toml"
    try:
        axes = parse_axes(sets, file)
        points = expand(axes)
        scen = {p.id: validated(source, (*p.overrides(axes), f"seed={seed_base}")) for p in points}
        ids = list(dict.fromkeys(a.id for s in scen.values() for a in s.agents))
        header = columns(axes, ids)
    except ScenarioError as e:
        print(f"rasteirinho: {e}", file=sys.stderr)
        return BAD_INPUT
    out.mkdir(parents=True, exist_ok=True)
    meta = out / "sweep.json"
    if meta.exists() and json.loads(meta.read_text()).get("scenario") != source:
        print(
            f"rasteirinho: {out} holds a sweep of another scenario; pass another --out DIR", file=sys.stderr
        )
        return BAD_INPUT
    write_atomic(meta, json.dumps({"scenario": source, "sets": list(sets), "engine": "local"}).encode())
    runs_file = RunsFile(out / "runs.csv", header)
    try:
        existing = runs_file.load()
    except ValueError as e:
        print(f"rasteirinho: {out / 'runs.csv'}: {e}; pass another --out DIR", file=sys.stderr)
        return BAD_INPUT
    done = {(*(r[a.key] for a in axes), r["seed"]) for r in existing}
    todo = [j for j in job_list(points, seeds, seed_base) if (*j.point.values, str(j.seed)) not in done]
    firsts = {
        p.id for p in points if all(v == a.values[0] for v, a in zip(p.values[1:], axes[1:], strict=True))
    }
    status = _drive(source, axes, todo, firsts, seed_base, runs_file, out, quiet, jobs, row)
    if status == INTERRUPTED:
        return status
    summaries = summarize(runs_file.load(), axes, points)
    write_all(summaries, axes, out)
    return FAILED if any(s.failed for s in summaries) else 0


def _drive(
    source: str,
    axes: Sequence[Any],
    todo: Sequence[Any],
    firsts: set[str],
    seed_base: int,
    runs_file: Any,
    out: Path,
    quiet: bool,
    jobs: int,
    row: Any,
) -> int:
    runs_file.open()
    pool = ProcessPoolExecutor(max_workers=jobs, mp_context=get_context("spawn"))
    futures: dict[Future[Any], Any] = {}
    finished, t0 = 0, time.monotonic()
    try:
        for job in todo:
            keep = job.seed == seed_base and job.point.id in firsts
            overrides = (*job.point.overrides(axes), f"seed={job.seed}")
            futures[pool.submit(member, source, overrides, keep)] = job
        pending = set(futures)
        while pending:
            done, pending = wait(pending, timeout=1.0, return_when=FIRST_COMPLETED)
            for f in done:
                job = futures[f]
                status, result, traj, wall, message = f.result()
                timing = {"run_wall_time": wall, "startup_time": None}
                runs_file.append(row(job, axes, status, result, timing, message))
                if traj is not None and result is not None:
                    data = {"sha256": result["trajectory_sha256"], "trajectories": traj}
                    write_atomic(out / "traj" / f"{job.name}.json", json.dumps(data).encode())
                finished += 1
                if not quiet:
                    print(
                        f"{out.name}: {finished}/{len(todo)} runs ({time.monotonic() - t0:.0f} s)",
                        file=sys.stderr,
                        flush=True,
                    )
    except KeyboardInterrupt:
        for f in futures:
            f.cancel()
        for proc in list(getattr(pool, "_processes", {}).values()):  # the runs in flight end now
            proc.terminate()
        pool.shutdown(wait=False, cancel_futures=True)
        runs_file.close()
        return INTERRUPTED
    pool.shutdown(wait=True)
    runs_file.close()
    return 0
