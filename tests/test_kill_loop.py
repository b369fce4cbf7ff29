"""Kills at random instants while results are being written, for the two kinds of file
tests/test_faults.py leaves out: a sweep's ``runs.csv`` (a real ``rasteirinho sweep`` SIGKILLed
again and again, each time resumed, then resumed to the end; and killed just as it starts a
run's processes) and a run's ``--save`` recording (``rasteirinho run --save FILE.rrd`` with the
launcher or the viewer bridge SIGKILLed).

Each command runs under a small subreaper (``REAPER``): whatever it starts stays a descendant of
the reaper even once orphaned, so a process that escaped its parent-death signal is counted here
instead of vanishing under init. Outcome counts are printed; run with ``-s`` to see them."""

from __future__ import annotations

import contextlib
import csv
import io
import json
import os
import queue
import random
import signal
import subprocess
import sys
import threading
import time
import warnings
from collections import Counter
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest
from harness import ROOT, alive, cli, cmdline, descendants, kill_all
from rerun.chunk import RrdReader

from experiments import sweep
from viz import rrd

GONE = 3.0  # [s] the requirement: no process of a killed command left after this

REAPER = r"""
import ctypes, os, signal, subprocess, sys, threading
ctypes.CDLL(None, use_errno=True).prctl(36, 1, 0, 0, 0)  # PR_SET_CHILD_SUBREAPER: orphans come here
with open(sys.argv[1], "wb") as log:
    p = subprocess.Popen(sys.argv[2:], stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=log)
pidfd = os.pidfd_open(p.pid)  # a signal reaches this process, never a later one with its pid
print(p.pid, flush=True)

def orders():  # one signal name a line, for the command
    for line in sys.stdin:
        try:
            signal.pidfd_send_signal(pidfd, getattr(signal, line.strip()))
        except ProcessLookupError:
            pass

threading.Thread(target=orders, daemon=True).start()
while True:  # reap the command and every orphan it leaves; exit when none is left
    try:
        pid, status = os.wait()
    except ChildProcessError:
        break
    if pid == p.pid:
        print(os.waitstatus_to_exitcode(status), flush=True)
"""


class Reaped:
    """A command under ``REAPER``: its exit status, and whether anything it started outlives it."""

    def __init__(self, args: list[str], log: Path) -> None:
        self.reaper = subprocess.Popen(
            [sys.executable, "-c", REAPER, str(log), *args],
            cwd=ROOT,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
        )
        assert self.reaper.stdout is not None
        self.pid = int(self.reaper.stdout.readline())
        self.started = time.monotonic()
        self._status: queue.Queue[int] = queue.Queue()
        self.exited = threading.Event()  # the command has ended
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        assert self.reaper.stdout is not None
        for line in self.reaper.stdout:
            self._status.put(int(line))
            self.exited.set()

    def send(self, sig: str) -> None:
        assert self.reaper.stdin is not None
        with contextlib.suppress(BrokenPipeError):  # the reaper is gone: so is all the command started
            self.reaper.stdin.write(sig + "\n")
            self.reaper.stdin.flush()

    def status(self, timeout: float) -> int:
        """The command's exit status (negative: killed by that signal)."""
        return self._status.get(timeout=timeout)

    def processes(self) -> list[int]:
        """Every live process the command started (its own included while it runs)."""
        return sorted(p for p in descendants(self.reaper.pid) if alive(p))

    def left_after(self, timeout: float) -> list[str]:
        """Waits up to ``timeout`` [s] for every process of the command to end (the reaper then
        exits); the command lines of those still there."""
        try:
            self.reaper.wait(max(0.0, timeout))
            return []
        except subprocess.TimeoutExpired:
            return [" ".join(cmdline(p)) or str(p) for p in self.processes()]

    def close(self) -> None:
        kill_all(self.processes())
        assert self.reaper.stdin is not None
        with contextlib.suppress(BrokenPipeError):
            self.reaper.stdin.close()
        self.reaper.wait(10)
        self._reader.join(10)  # at the reaper's end of its output
        assert self.reaper.stdout is not None
        self.reaper.stdout.close()


def _kill_and_count(tree: Reaped) -> tuple[int, float, list[str]]:
    """SIGKILL the command; (its status, seconds until all it started was gone, what was not)."""
    t0 = time.monotonic()
    tree.send("SIGKILL")
    status = tree.status(15)
    left = tree.left_after(GONE - (time.monotonic() - t0))
    return status, time.monotonic() - t0, left


# ------------------------------------------------------------------------------------- runs.csv

SWEEP = ("t3", "--set", "comms.pose.loss=0,0.5,1", "--set", "duration=2", "--seeds", "1", "--jobs", "2")
POINTS = ["p00", "p01", "p02"]
JOBS = 3  # 3 points x 1 seed, 2 at a time
HEADER = sweep.columns(sweep.parse_axes(["comms.pose.loss=0,0.5,1", "duration=2"], "t3.toml"), ["a", "b"])


def _sweep(out: Path) -> list[str]:
    return cli("sweep", *SWEEP, "--out", str(out), "--quiet")


def _key(row: dict[str, str]) -> tuple[tuple[str, str], ...]:
    return tuple(sorted((k, v) for k, v in row.items() if not sweep.wall_column(k)))


def _on_disk(out: Path) -> tuple[bytes, list[dict[str, str]]]:
    """runs.csv as the disk holds it: every line whole, the header's, or a row of as many cells."""
    path = out / "runs.csv"
    if not path.exists():
        return b"", []
    data = path.read_bytes()
    assert not data or data.endswith(b"\n"), f"a torn last line: {data[-120:]!r}"
    lines = list(csv.reader(io.StringIO(data.decode("utf-8"))))
    if not lines:
        return data, []
    assert lines[0] == HEADER, lines[0]
    for line in lines[1:]:
        assert len(line) == len(HEADER), f"a row of {len(line)} cells, not {len(HEADER)}: {line}"
    rows = [dict(zip(HEADER, line, strict=True)) for line in lines[1:]]
    keys = [(r["point"], r["seed"]) for r in rows]
    assert len(set(keys)) == len(keys), f"a run written twice: {keys}"
    return data, rows


def _check_others(out: Path, rows: int) -> None:
    """summary.csv and every run's result.json: absent or whole."""
    summary = out / "summary.csv"
    if summary.exists():
        with open(summary, newline="") as f:
            lines = list(csv.DictReader(f))
        assert [s["point"] for s in lines] == POINTS and [s["runs"] for s in lines] == ["1"] * JOBS
        assert rows == JOBS, "a summary before every row was in runs.csv"
    for result in (out / "runs").glob("*/result.json"):
        assert {"completed", "trajectory_sha256"} <= json.loads(result.read_text()).keys()


# when to kill: a random pause after a random moment of the sweep, whatever the machine's load
ANCHORS = {
    "start": 3.0,  # [s] after it started: its start-up, or the summary of a sweep with nothing left
    "run": 1.5,  # after a run's world appeared: mid-run, and the rows at its end
    "row": 0.5,  # after runs.csv gained a row: the next rows, the summary, the exit
}
SPAWN = 0.03  # [s] after a run's world appeared: while that run's agents are being started


def _lines(path: Path) -> int:
    try:
        return path.read_bytes().count(b"\n")
    except FileNotFoundError:
        return 0


def _anchored_kill(tree: Reaped, out: Path, anchor: str, pause: float) -> tuple[int, float, list[str]]:
    lines = max(1, _lines(out / "runs.csv"))  # the header, once there
    while not tree.exited.is_set():
        if anchor == "start":
            break
        if anchor == "run" and any("world" in cmdline(p) for p in tree.processes()):
            break
        if anchor == "row" and _lines(out / "runs.csv") > lines:
            break
        time.sleep(0.01)
    time.sleep(pause)
    return _kill_and_count(tree)


def _sweep_chain(out: Path, kills: int, rng: random.Random, reference: list) -> list[tuple]:
    """Kill the same sweep ``kills`` times at random instants (each start resumes the last), then
    let it finish; checks the disk after every kill."""
    outcomes = []
    before = b""
    for i in range(kills):
        # once every row is in, a resumed sweep only rewrites its summary: kill it at that
        anchor = rng.choice(sorted(ANCHORS)) if before.count(b"\n") <= JOBS else "start"
        pause = rng.uniform(0.0, ANCHORS[anchor])
        tree = Reaped(_sweep(out), out.parent / f"{out.name}-{i}.stderr")
        try:
            status, took, left = _anchored_kill(tree, out, anchor, pause)
        finally:
            tree.close()
        assert not left, f"still running {GONE} s after the sweep was killed: {left}"
        assert status in (-signal.SIGKILL, 0), status  # 0: it had finished
        data, rows = _on_disk(out)
        assert data.startswith(before), "rows already written were changed"
        assert Counter(_key(r) for r in rows) <= Counter(reference), "a row unlike the reference's"
        _check_others(out, len(rows))
        summary = (out / "summary.csv").exists()
        outcomes.append((anchor, round(pause, 2), status, len(rows), summary, round(took, 2)))
        before = data
    tree = Reaped(_sweep(out), out.parent / f"{out.name}-end.stderr")
    try:
        status = tree.status(180)
        left = tree.left_after(GONE)
    finally:
        tree.close()
    assert status == 0 and not left, (status, left, (out.parent / f"{out.name}-end.stderr").read_text())
    data, rows = _on_disk(out)
    assert data.startswith(before)
    assert sorted(_key(r) for r in rows) == reference  # order aside, the uninterrupted sweep's rows
    _check_others(out, len(rows))
    return outcomes


def test_sweep_killed_at_random_instants_keeps_runs_csv_whole_and_resumes(tmp_path: Path) -> None:
    ref = Reaped(_sweep(tmp_path / "ref"), tmp_path / "ref.stderr")
    try:
        assert ref.status(180) == 0, (tmp_path / "ref.stderr").read_text()
        assert not ref.left_after(GONE)
    finally:
        ref.close()
    data, rows = _on_disk(tmp_path / "ref")
    assert len(rows) == JOBS and all(r["status"] == "0" for r in rows)
    reference = sorted(_key(r) for r in rows)
    # the check tells a torn last line, and a row short of a cell
    bad = tmp_path / "bad"
    bad.mkdir()
    for torn in (data[:-1], data[: data.rindex(b",")] + b"\n"):
        (bad / "runs.csv").write_bytes(torn)
        with pytest.raises(AssertionError):
            _on_disk(bad)
    rng = random.Random(17)
    chains = [(tmp_path / f"c{i}", kills, random.Random(rng.random())) for i, kills in enumerate((7, 7, 6))]
    with ThreadPoolExecutor(3) as pool:
        results = list(pool.map(lambda c: _sweep_chain(*c, reference), chains))
    outcomes = [o for chain in results for o in chain]
    assert len(outcomes) >= 20
    finished = sum(o[2] == 0 for o in outcomes)
    rows_left = Counter(o[3] for o in outcomes)
    summaries = sum(o[4] for o in outcomes)
    slowest = max(o[5] for o in outcomes)
    print(f"\n{len(outcomes)} sweep kills: {len(outcomes) - finished} mid-sweep, {finished} after it had "
          f"finished; rows on disk after the kill: {dict(sorted(rows_left.items()))} (rows: kills), "
          f"{summaries} with a summary.csv; every process gone within {slowest:.2f} s of the kill; each "
          f"chain then resumed to the reference's {JOBS} rows")  # fmt: skip
    for i, chain in enumerate(results):
        print(f"  chain {i} (after, pause s, status, rows, summary, s to gone): {chain}")


def _spawn_kill_trial(out: Path, rng: random.Random) -> list[str]:
    tree = Reaped(_sweep(out), out.parent / f"{out.name}.stderr")
    try:
        status, _, left = _anchored_kill(tree, out, "run", rng.uniform(0.0, SPAWN))
    finally:
        tree.close()
    assert status == -signal.SIGKILL
    _on_disk(out)
    _check_others(out, 0)
    return left


def test_sweep_killed_as_it_starts_a_run_leaves_no_process(tmp_path: Path) -> None:
    """The instant of the loop above most likely to orphan a process: a run's processes being
    started (a child forked just before the sweep died must still end with it)."""
    rng = random.Random(29)
    trials = [(tmp_path / f"k{i}", random.Random(rng.random())) for i in range(12)]
    with ThreadPoolExecutor(3) as pool:
        lefts = list(pool.map(lambda t: _spawn_kill_trial(*t), trials))
    leaked = [left for left in lefts if left]
    print(f"\n{len(lefts)} sweep kills as a run starts: {len(leaked)} left processes running {GONE} s later")
    for left in leaked:
        print(f"  {left}")
    assert not leaked


# ----------------------------------------------------------------------------------- recordings

RUN = ("run", "t3", "--quiet", "--duration", "3")
_READING = threading.Lock()  # warnings filters are process-wide


def _complete_recording(path: Path) -> rrd.Recording:
    """The recording in ``path`` if it is whole: the reader takes a file cut at a chunk boundary
    with only a warning ("no footer/manifest"), so any warning fails, the footer's manifest must
    load and every chunk must decode."""
    with _READING, warnings.catch_warnings():
        warnings.simplefilter("error")
        reader = RrdReader(str(path))
        (store,) = reader.recordings()
        reader.store(store=store)
        rec = rrd.read(path)
    assert rec.application_id == "rasteirinho" and rec.blueprints == 1
    # the bridge's last words, logged right before it finalizes the file
    notes = [t[0] for t in rec["events"].column("TextLog:text")] if "events" in rec else []
    assert any(n.startswith("bridge: ") and "frames received" in n for n in notes), notes[-3:]
    return rec


def _holds_the_whole_run(rec: rrd.Recording, result: dict) -> None:
    assert rec.recording_id == result["run"] and result["completed"]
    poses = rec["world/agents/poses"]
    assert poses.ticks()[-1] == result["ticks"] and poses.sim_time()[-1] == pytest.approx(result["sim_time"])


def _run_id(args: list[str]) -> set[str]:
    return {args[i + 1] for i, a in enumerate(args[:-1]) if a == "--run"}


def _run_ids(pids: list[int]) -> set[str]:
    return {r for p in pids for r in _run_id(cmdline(p))}


def _find_bridge(tree: Reaped, run_ids: set[str]) -> tuple[int, int] | None:
    """The viewer bridge's (pid, pidfd) once it is there; None if the run ended first."""
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        for p in tree.processes():
            if "viz.bridge" in cmdline(p):  # (a child between fork and exec shows its parent's)
                try:
                    fd = os.pidfd_open(p)
                except ProcessLookupError:
                    continue
                args = cmdline(p)
                if "viz.bridge" in args:  # the pidfd is that process's
                    run_ids |= _run_id(args)
                    return p, fd
                os.close(fd)
        if tree.reaper.poll() is not None:
            return None
        time.sleep(0.01)
    raise TimeoutError("no viewer bridge within 60 s")


def _recording_trial(out: Path, mode: str, old: bytes | None, rng: random.Random) -> tuple[str, str, str]:
    """One run with --save, its launcher or its bridge SIGKILLed; returns (mode, what was
    killed, the file's state and whether the killed bridge left its partial file)."""
    out.mkdir(parents=True)
    path = out / "rec.rrd"
    if old is not None:
        path.write_bytes(old)
    old_ino = path.stat().st_ino if old is not None else None
    log = out.parent / f"{out.name}.stderr"
    tree = Reaped(cli(*RUN, "--save", str(path), "--out", str(out)), log)
    run_ids: set[str] = set()
    bridge: tuple[int, int] | None = None
    killed = "nothing"
    try:
        if mode == "launcher":
            deadline = tree.started + rng.uniform(0.0, 3.5)  # start-up, the run, the file's finish
            while time.monotonic() < deadline:
                run_ids |= _run_ids(tree.processes())
                time.sleep(0.01)
            status, _, left = _kill_and_count(tree)
            killed = "launcher" if status == -signal.SIGKILL else "nothing"
        else:
            bridge = _find_bridge(tree, run_ids)
            if bridge is not None:
                pid, fd = bridge
                if mode == "bridge":  # from when it starts writing: the run, the file's finish
                    deadline = time.monotonic() + 30
                    while (
                        alive(pid)
                        and not list(out.glob(".rec.rrd.*.partial"))
                        and time.monotonic() < deadline
                    ):
                        time.sleep(0.005)
                    time.sleep(rng.uniform(0.0, 1.5))
                else:  # "at-rename": the moment a new file is moved into place
                    deadline = time.monotonic() + 60
                    while alive(pid) and time.monotonic() < deadline:
                        if path.exists() and path.stat().st_ino != old_ino:
                            break
                        time.sleep(0.001)
                if alive(pid):
                    killed = "bridge"
                try:
                    signal.pidfd_send_signal(fd, signal.SIGKILL)
                except ProcessLookupError:
                    killed = "nothing"
                finally:
                    os.close(fd)
            status = tree.status(15)  # a bridge killed before the first tick ends the run at once too
            left = tree.left_after(GONE)
    finally:
        tree.close()
    assert not left, f"still running {GONE} s after the end: {left}"
    # nothing but the target and, from a bridge killed while writing, its own partial file
    partial = f".rec.rrd.{bridge[0]}.partial" if bridge and killed.startswith("bridge") else None
    extra = {p.name for p in out.iterdir() if "rrd" in p.name} - {"rec.rrd", partial}
    assert not extra, f"left behind: {extra} ({killed})"
    left_partial = partial is not None and (out / partial).exists()
    result_path = out / "result.json"
    result = json.loads(result_path.read_text()) if result_path.exists() else None
    if not path.exists():
        assert old is None, "the old recording was removed"
        state = "absent"
    elif path.stat().st_ino == old_ino:
        assert path.read_bytes() == old, "the old recording was changed in place"
        state = "old"
    else:
        rec = _complete_recording(path)
        run_ids |= {result["run"]} if result else set()
        assert rec.recording_id in run_ids, (rec.recording_id, run_ids)  # this run's
        state = "new, shorter"
        if status == 0:  # the run ended by itself: the recording holds all of it
            assert result is not None
            _holds_the_whole_run(rec, result)
            state = "new, whole run"
    if status == 0 and killed == "nothing":
        assert state == "new, whole run", state
    if status == 1:  # the bridge died before the first tick: the launcher stops the run and says why
        assert killed == "bridge", (killed, log.read_text())
        assert "the viewer bridge was killed by SIGKILL before the run started" in log.read_text()
        state += ", run ended before its first tick"
    assert status in (0, 1, -signal.SIGKILL, 130), (status, log.read_text())
    return mode, killed, state + (" (+ its .partial)" if left_partial else "")


def test_recording_killed_at_random_instants_is_old_absent_or_complete(tmp_path: Path) -> None:
    ref_out = tmp_path / "ref"
    ref = Reaped(cli(*RUN, "--save", str(ref_out / "rec.rrd"), "--out", str(ref_out)), tmp_path / "ref.log")
    try:
        assert ref.status(120) == 0
        assert not ref.left_after(GONE)
    finally:
        ref.close()
    old = (ref_out / "rec.rrd").read_bytes()
    ref_result = json.loads((ref_out / "result.json").read_text())
    _holds_the_whole_run(_complete_recording(ref_out / "rec.rrd"), ref_result)
    # the check tells a cut file: at a chunk boundary (the footer gone), or inside a chunk
    for cut in (len(old) - 1, len(old) // 2):
        (tmp_path / "cut.rrd").write_bytes(old[:cut])
        with pytest.raises((Warning, RuntimeError, ValueError)):
            _complete_recording(tmp_path / "cut.rrd")
    rng = random.Random(23)
    modes = ("launcher", "bridge", "at-rename")
    trials = [
        (tmp_path / f"r{i}", modes[i % 3], old if (i // 3) % 2 else None, random.Random(rng.random()))
        for i in range(21)
    ]
    with ThreadPoolExecutor(3) as pool:
        outcomes = list(pool.map(lambda t: _recording_trial(*t), trials))
    print(f"\n{len(outcomes)} recording kills (mode, killed, file):")
    for (mode, killed, state), n in sorted(Counter(outcomes).items()):
        print(f"  {mode:9} {killed:15} {state:32} x{n}")
    assert len(outcomes) >= 20
    assert {o[1] for o in outcomes} >= {"launcher", "bridge"}  # the loop did kill, both ways
