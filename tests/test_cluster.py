"""Sweeps on a Dask cluster (``sweep --scheduler``): a LocalCluster's rows are the local sweep's,
and a scheduler and two workers started as separate processes on loopback run a sweep whose
rows are the in-process runs', even when a worker is killed in the middle of a run (its run is
retried on the other worker, and no row is written twice). A sweep whose version differs from
the workers' is refused in one line. Small runs of t3 (``--local`` members), never timed."""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from harness import ROOT

from comms import session
from experiments import cluster
from experiments.local import run_local
from experiments.runs import wall_column
from experiments.sweep import SweepSpec, run_sweep
from world.scenario import load_scenario

DASK = Path(sys.executable).parent / "dask"
SETS = ("duration=4",)  # one point x 3 seeds: 3 short runs of t3


def _rows(out: Path) -> list[dict[str, str]]:
    with open(out / "runs.csv", newline="") as f:
        return list(csv.DictReader(f))


def _by_run(rows: list[dict[str, str]]) -> dict[tuple[str, str], dict[str, str]]:
    keyed = {(r["point"], r["seed"]): r for r in rows}
    assert len(keyed) == len(rows), "a run has two rows"
    return keyed


def test_local_cluster_sweep_gives_the_local_sweeps_rows(tmp_path: Path) -> None:
    """``--scheduler local:2`` (two worker processes) against the plain ``--local`` sweep: every
    column but the wall times equal, each run's result.json written here."""
    mine = SweepSpec("t3", SETS, seeds=3, out=tmp_path / "here", local=True, quiet=True)
    theirs = SweepSpec("t3", SETS, 3, tmp_path / "dask", local=True, quiet=True, scheduler="local:2")
    assert run_sweep(mine) == 0
    assert run_sweep(theirs) == 0
    here, there = _by_run(_rows(mine.out)), _by_run(_rows(theirs.out))
    assert sorted(here) == sorted(there) == [("p00", s) for s in ("0", "1", "2")]
    assert len({r["trajectory_sha256"] for r in there.values()}) == 3  # three different runs
    for key, row in here.items():
        assert row["status"] == "0"
        assert {c: v for c, v in there[key].items() if not wall_column(c)} == {
            c: v for c, v in row.items() if not wall_column(c)
        }, key
        assert (theirs.out / "runs" / f"{key[0]}-s{key[1]}" / "result.json").is_file()


def test_another_version_is_one_line() -> None:
    """``check_versions`` against an in-process cluster: a worker whose version is not the
    sweep's is named in one line."""
    from distributed import Client, LocalCluster

    with LocalCluster(n_workers=1, processes=False, dashboard_address=None) as lc, Client(lc) as client:
        remote = cluster.Remote(client, None, lc.scheduler_address)
        cluster.check_versions(remote, wait=10.0)  # the same version: accepted
        with pytest.raises(cluster.ClusterError) as e:
            cluster.check_versions(remote, wait=10.0, mine="rasteirinho 0.0.1 (Python 3.11)")
    said = str(e.value)
    assert "\n" not in said and said.startswith("dask worker inproc://")
    assert f"has {cluster.project_version()}, this sweep rasteirinho 0.0.1" in said


def _spawn(args: list[str], log: Path) -> subprocess.Popen[bytes]:
    with open(log, "wb") as f:
        return subprocess.Popen(
            args, cwd=ROOT, stdin=subprocess.DEVNULL, stdout=f, stderr=f, start_new_session=True
        )


def _end(p: subprocess.Popen[bytes]) -> None:
    if p.poll() is None:
        os.killpg(p.pid, signal.SIGKILL)  # its session: a worker's nanny and the worker itself
    p.wait()


Cluster = tuple[str, list[subprocess.Popen[bytes]]]  # the scheduler's address, the workers


@pytest.fixture(scope="module")
def scheduler(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Cluster]:
    """``dask scheduler`` and two ``dask worker ... --nthreads 1`` on 127.0.0.1, all ended
    (their whole sessions) at the end, whatever happened."""
    logs = tmp_path_factory.mktemp("dask")
    address = f"tcp://127.0.0.1:{session.free_port()}"
    port = address.rsplit(":", 1)[1]
    procs = [_spawn([str(DASK), "scheduler", "--host", "127.0.0.1", "--port", port, "--no-dashboard"],
                    logs / "scheduler.log")]  # fmt: skip
    try:
        for i in range(2):
            args = [str(DASK), "worker", address, "--nthreads", "1", "--host", "127.0.0.1", "--no-dashboard"]
            procs.append(_spawn(args, logs / f"worker{i}.log"))
        yield address, procs[1:]
    finally:
        for p in procs:
            _end(p)


def test_sweep_on_separate_worker_processes_survives_a_killed_worker(
    scheduler: Cluster, tmp_path: Path
) -> None:
    """The sweep CLI against the scheduler; as soon as a worker is in the middle of a run, its
        whole process group is killed: that run is done again on the other worker, each run has
        one row, and every row's hash is the in-process run's; the same command again resumes (runs
    nothing, writes nothing)."""
    from distributed import Client

    address, workers = scheduler
    out = tmp_path / "sweep"
    duration = "20"  # [s] simulated: long enough to be caught running
    args = [sys.executable, "-m", "experiments.cli", "sweep", "t3", f"--set=duration={duration}"]
    args += ["--seeds", "3", "--local", "--quiet", "--scheduler", address, "--out", str(out)]
    with Client(address, timeout=30) as client:
        client.wait_for_workers(2, timeout=60)
        pids = {pid: a for a, pid in client.run(os.getpid).items()}
        sweep = _spawn(args, tmp_path / "sweep.log")
        try:
            killed = None
            deadline = time.monotonic() + 120
            while killed is None and sweep.poll() is None and time.monotonic() < deadline:
                for addr, keys in client.run(cluster.running).items():
                    if keys:
                        pid = next(p for p, a in pids.items() if a == addr)
                        group = os.getpgid(pid)
                        victim = next(w for w in workers if w.pid == group)
                        _end(victim)
                        killed = keys[0]
                        break
                time.sleep(0.05)
            assert killed is not None, "no worker was ever seen running"
            assert sweep.wait(180) == 0, (tmp_path / "sweep.log").read_text()
        finally:
            _end(sweep)
    before = (out / "runs.csv").read_bytes()
    again = subprocess.run(args, capture_output=True, text=True, timeout=120, stdin=subprocess.DEVNULL)
    assert again.returncode == 0, again.stderr  # resumed: every run already there, none again
    assert (out / "runs.csv").read_bytes() == before
    rows = _by_run(_rows(out))
    assert sorted(rows) == [("p00", s) for s in ("0", "1", "2")]
    assert all(r["status"] == "0" for r in rows.values())
    assert len({r["trajectory_sha256"] for r in rows.values()}) == 3
    point, seed = killed.split("-s")
    again_here = run_local(load_scenario("t3", (f"duration={duration}", f"seed={seed}"))).result
    assert rows[(point, seed)]["trajectory_sha256"] == again_here["trajectory_sha256"]


def test_a_sweep_of_another_version_is_refused_in_one_line(scheduler: Cluster, tmp_path: Path) -> None:
    """The sweep's host sees another rasteirinho version (an installed package's metadata found
    first on its path) than the workers: exit 2, one line, no run started, nothing written."""
    address, _ = scheduler
    fake = tmp_path / "site" / "rasteirinho-9.9.9.dist-info"
    fake.mkdir(parents=True)
    (fake / "METADATA").write_text("Metadata-Version: 2.1\nName: rasteirinho\nVersion: 9.9.9\n")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(tmp_path / "site"), str(ROOT)])}
    p = subprocess.run(
        [sys.executable, "-m", "experiments.cli", "sweep", "t3", "--seeds", "1", "--local", "--quiet",
         "--scheduler", address, "--out", str(tmp_path / "sweep")],
        capture_output=True, text=True, env=env, cwd=tmp_path, timeout=120, stdin=subprocess.DEVNULL,
    )  # fmt: skip
    lines = p.stderr.strip().splitlines()
    assert p.returncode == 2, p.stderr
    assert len(lines) == 1 and lines[0].startswith("rasteirinho: dask worker tcp://127.0.0.1:"), p.stderr
    assert "this sweep rasteirinho 9.9.9 (Python" in lines[0]
    assert not (tmp_path / "sweep" / "runs").exists()
