"""Process faults with real processes and real signals: a killed agent is noticed and
stopped and can rejoin, a killed world takes every agent with it, a stopped agent is held then
stopped and catches up, and interrupts or kills at random instants leave no process and no
half-written result. Figures (detection times) are printed; run with ``-s`` to see them."""

from __future__ import annotations

import contextlib
import json
import os
import random
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import zenoh
from harness import ROOT, ManualRun, TruthLog, alive, cli, cmdline, descendants, kill_all, popen, wait_gone

from comms import messages
from comms.keys import Keys

DT = 0.1  # [s] t3's control period


def _events(result: dict, agent: str, kind: str) -> list[dict]:
    return [e for e in result["events"] if e["agent"] == agent and e["event"] == kind]


def _still(poses: dict[int, dict], agent: str, ticks: range, tol: float = 1e-6) -> bool:
    seen = [poses[k][agent] for k in ticks if k in poses]
    assert len(seen) >= len(ticks) // 2, "the truth listener missed most of those ticks"
    return all(abs(p[0] - seen[0][0]) <= tol and abs(p[1] - seen[0][1]) <= tol for p in seen)


class _PeerView:
    """Agent b's telemetry: which peers it knows, per tick."""

    def __init__(self, z: zenoh.Session, run: str, agent: str) -> None:
        self.peers: dict[int, set[str]] = {}
        self._sub = z.declare_subscriber(Keys(run).telemetry(agent), self._on)

    def _on(self, sample: zenoh.Sample) -> None:
        m = messages.decode(sample.payload.to_bytes(), messages.Telemetry)
        self.peers[m.tick] = set(m.data["peers"])


def _kill_a_then_restart(run: ManualRun, meanwhile: Callable[[], None] = lambda: None) -> tuple[float, dict]:
    """SIGKILL agent a at 3 s of sim, start it again by hand 1.5 s of wall time later (after
    ``meanwhile``); returns the kill's wall time and the run's result."""
    run.wait_sim(3.0)
    t_kill = time.time()
    run.agents["a"].kill()
    run.agents["a"].wait()
    time.sleep(1.5)
    meanwhile()
    again = run.spawn_agent("a", tag="-again")
    result = run.finish()
    assert again.wait(10) == 0 and run.world.returncode == 0
    return t_kill, result


def test_killed_agent_is_stopped_then_rejoins(tmp_path: Path) -> None:
    run = ManualRun(tmp_path, world_args=["--speed", "2", "--duration", "20"])
    truth = TruthLog(run.run, run.endpoint)
    view = _PeerView(truth._z, run.run, "b")
    resumes: list[dict] = []

    def ask_config() -> None:  # what a rejoining agent will be told
        replies = [r.ok for r in truth._z.get(Keys(run.run).config("a"), timeout=5.0) if r.ok is not None]
        resumes.append(messages.decode(replies[0].payload.to_bytes(), messages.Config).agent["resume"])

    try:
        t_kill, result = _kill_a_then_restart(run, ask_config)  # 3 s of sim down: > b's peer TTL (2 s)
        (resume,) = resumes
    finally:
        truth.close()
        run.close()
    assert result["completed"] and result["ticks"] == 200
    (crash,) = _events(result, "a", "crashed")
    (rejoin,) = _events(result, "a", "rejoined")
    detection = crash["wall"] - t_kill
    print(f"\nagent SIGKILL -> world marks it crashed: {detection * 1000:.1f} ms wall (tick {crash['tick']})")
    assert detection < 1.0
    c, r = crash["tick"], rejoin["tick"]
    assert result["agents"]["a"]["crashed_at"] == c
    assert c < resume["tick"] < r and resume["seq"] >= 0
    assert resume["pose"] == list(truth.poses[resume["tick"]]["a"])  # the true pose, not an estimate
    # the motor watchdog stopped the robot; the other kept driving and answering every tick
    assert _still(truth.poses, "a", range(c + 1, r))
    assert not _still(truth.poses, "b", range(c + 1, r))
    assert result["commands"]["b"] == result["ticks"]
    assert result["late_commands"] == 0
    # b stops hearing a: it forgets a once a's last pose is older than its time-to-live
    forgot = [k for k, peers in view.peers.items() if c + 25 <= k < r and "a" not in peers]
    assert forgot, "b kept believing in a dead peer"
    assert "a" in view.peers[c - 2]
    # after the rejoin a drives again (fresh estimator from the true pose)
    assert not _still(truth.poses, "a", range(r, result["ticks"]))


def test_killed_agent_is_stopped_then_rejoins_in_realtime_mode(tmp_path: Path) -> None:
    """The same crash and rejoin with nobody waiting for anybody: the world free-runs on the
    wall clock and the agents' peer traffic goes over UDP."""
    run = ManualRun(tmp_path, world_args=["--mode", "realtime", "--speed", "2", "--duration", "20"])
    truth = TruthLog(run.run, run.endpoint)
    try:
        t_kill, result = _kill_a_then_restart(run)
    finally:
        truth.close()
        run.close()
    assert result["mode"] == "realtime" and result["completed"]
    (crash,) = _events(result, "a", "crashed")
    (rejoin,) = _events(result, "a", "rejoined")
    assert crash["wall"] - t_kill < 1.0
    c, r = crash["tick"], rejoin["tick"]
    assert c + 20 < r  # 1.5 s of wall at speed 2: some 30 ticks without a
    assert _still(truth.poses, "a", range(c + 2, r))  # stopped by the watchdog meanwhile
    assert not _still(truth.poses, "b", range(c + 2, r))  # b drove on, nobody waited
    assert not _still(truth.poses, "a", range(r + 1, result["ticks"]))  # a drives again
    assert result["agents"]["a"]["net"]["transport"]["links"][0]["reliability"] == "BestEffort"


def _launcher(args: list[str]) -> subprocess.Popen[str]:
    """A ``rasteirinho`` command in the background, its stderr kept for the assertions."""
    return subprocess.Popen(
        args, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, cwd=ROOT
    )


def test_killed_world_ends_every_agent_and_the_launcher_fails(tmp_path: Path) -> None:
    p = _launcher(cli("run", "t3", "--quiet", "--speed", "1", "--out", str(tmp_path)))
    try:
        deadline = time.monotonic() + 30
        kids: set[int] = set()
        world: list[int] = []
        agents: list[int] = []
        while time.monotonic() < deadline and (len(world) != 1 or len(agents) != 2):
            kids = descendants(p.pid)  # the world, the agents' template, the agents (once titled)
            world = [k for k in kids if "world" in cmdline(k)]
            agents = [k for k in kids if "agent" in cmdline(k)]
            time.sleep(0.05)
        time.sleep(2.5)  # mid-run
        assert len(world) == 1 and len(agents) == 2
        t0 = time.monotonic()
        kill_all(world)
        exits: dict[int, float] = {}
        while time.monotonic() - t0 < 5 and len(exits) < 2:
            for a in agents:
                if a not in exits and not alive(a):
                    exits[a] = time.monotonic() - t0
            time.sleep(0.005)
        _, err = p.communicate(timeout=15)
    finally:
        kill_all(sorted(descendants(p.pid)))
    print(f"\nworld SIGKILL -> agents exit after {sorted(round(s, 3) for s in exits.values())} s")
    assert len(exits) == 2 and max(exits.values()) < 3.0
    assert p.returncode == 1
    # the launcher says what happened; each agent left by itself with status 1
    assert "world was killed by SIGKILL" in err and "'agent-a': 1" in err and "'agent-b': 1" in err, err
    assert not wait_gone(sorted(kids), 3.0)
    assert not (tmp_path / "result.json").exists()


def test_stalled_agent_is_held_then_stopped_and_catches_up(tmp_path: Path) -> None:
    world = ["--speed", "5", "--duration", "40", "--lockstep-timeout", "0.5", "--hold-limit", "1.0"]
    run = ManualRun(tmp_path, world_args=world)
    truth = TruthLog(run.run, run.endpoint)
    try:
        run.wait_sim(4.0)
        run.agents["a"].send_signal(signal.SIGSTOP)
        time.sleep(3.0)  # 15 s of sim
        run.agents["a"].send_signal(signal.SIGCONT)
        result = run.finish()
        assert run.agents["a"].wait(10) == 0 and run.agents["b"].wait(10) == 0
    finally:
        truth.close()
        run.close()
    assert result["completed"] and result["ticks"] == 400
    (stall,) = _events(result, "a", "stalled")
    (resume,) = _events(result, "a", "resumed")
    s, r = stall["tick"], resume["tick"]
    hold = round(1.0 / DT)
    print(f"\nstalled at tick {s}, resumed at tick {r}; {result['late_commands']} late commands")
    assert r - s > 100
    assert result["late_commands"] >= r - s
    assert result["commands"]["a"] + result["late_commands"] == result["ticks"]
    # held for hold_limit (it was driving: it kept moving), then stopped until it answered again
    assert not _still(truth.poses, "a", range(s, s + hold))
    assert _still(truth.poses, "a", range(s + hold + 1, r))
    assert not _still(truth.poses, "a", range(r, result["ticks"]))


def test_world_stopped_while_awaiting_the_agents_leaving_writes_its_result_at_once(tmp_path: Path) -> None:
    """Its ticks done, the world waits for the agents to leave and for their final Stats; a stop
    then (the launcher's SIGTERM, which it follows with a SIGKILL after its grace period) must
    not wait those out: the result goes to disk at once. Agent a, frozen, never leaves."""
    world = ["--speed", "2", "--duration", "2", "--lockstep-timeout", "0.3", "--hold-limit", "0.5"]
    run = ManualRun(tmp_path, world_args=world)
    try:
        run.wait_sim(0.5)
        run.agents["a"].send_signal(signal.SIGSTOP)
        assert run.agents["b"].wait(60) == 0  # it left: the world's ticks are done
        t0 = time.monotonic()
        run.world.send_signal(signal.SIGTERM)
        with contextlib.suppress(subprocess.TimeoutExpired):
            run.world.wait(10)
        took = time.monotonic() - t0
        result = json.loads(run.result_path.read_text())
    finally:
        run.close()
    print(f"\nthe world ended {took:.2f} s after its SIGTERM")
    # unstopped it waits 3 s for a to leave, then 2 s for a's final Stats
    assert took < 2.0, took
    assert result["completed"] and result["ticks"] == 20


def _watch_tree(root: int, stop: threading.Event, seen: set[int]) -> None:
    """Record every descendant of ``root`` until ``stop`` (they are re-parented once it exits)."""
    while not stop.is_set():
        seen |= descendants(root)
        time.sleep(0.01)


def _check_result(out: Path) -> str:
    """'absent' or 'complete'; anything else fails."""
    assert not list(out.glob(".result.json.*")), "a partial file was left behind"
    path = out / "result.json"
    if not path.exists():
        return "absent"
    result = json.loads(path.read_text())  # raises on a half-written file
    assert {"trajectory_sha256", "agents", "events", "completed"} <= result.keys()
    return "complete"


def _interrupt_trial(out: Path, rng: random.Random, sig: int) -> tuple[str, int, float]:
    log = out.parent / f"{out.name}.stderr"
    p = popen(
        cli("run", "t3", "--quiet", "--duration", "6", "--out", str(out)), log=log, stdout=subprocess.DEVNULL
    )
    seen: set[int] = set()
    stop = threading.Event()
    watcher = threading.Thread(target=_watch_tree, args=(p.pid, stop, seen), daemon=True)
    watcher.start()
    delay = rng.uniform(0.0, 3.0)
    time.sleep(delay)
    p.send_signal(sig)
    t0 = time.monotonic()
    try:
        p.wait(10)
    finally:
        stop.set()
        watcher.join()
    left = wait_gone(sorted(seen), max(0.0, 3.0 - (time.monotonic() - t0)))
    kill_all(left)
    assert not left, f"{len(left)} processes outlived the interrupt by 3 s"
    state = _check_result(out)
    # 130; 0 if the run was over; otherwise only while Python itself had no handler yet (still
    # starting: killed by the signal, or "Fatal Python error" if it hit the site import) or none
    # any more (exiting after a finished run)
    early = not seen and (p.returncode in (-2, -15) or b"Fatal Python error" in log.read_bytes())
    late = p.returncode in (-2, -15) and state == "complete"
    assert p.returncode in (0, 130) or early or late, (p.returncode, seen, state, log.read_text())
    return state, p.returncode, delay


def test_interrupt_at_random_instants_leaves_nothing_behind(tmp_path: Path) -> None:
    rng = random.Random(7)
    trials = [
        (tmp_path / f"t{i}", random.Random(rng.random()), (signal.SIGINT, signal.SIGTERM)[i % 2])
        for i in range(20)
    ]
    with ThreadPoolExecutor(3) as pool:
        outcomes = list(pool.map(lambda t: _interrupt_trial(*t), trials))
    states = [o[0] for o in outcomes]
    print(
        f"\n{len(outcomes)} interrupts: {states.count('absent')} absent, {states.count('complete')} complete"
    )
    assert len(outcomes) == 20


def _world_kill_trial(out: Path, rng: random.Random) -> tuple[str, int]:
    p = popen(cli("run", "t3", "--quiet", "--duration", "5", "--out", str(out)), stdout=subprocess.DEVNULL)
    seen: set[int] = set()
    stop = threading.Event()
    watcher = threading.Thread(target=_watch_tree, args=(p.pid, stop, seen), daemon=True)
    watcher.start()
    try:
        world: list[int] = []
        while not world and p.poll() is None:
            world = [k for k in set(seen) if "world" in cmdline(k)]
            time.sleep(0.01)
        time.sleep(rng.uniform(0.0, 3.0))  # its start-up, the run, its end (the result being written)
        kill_all(world)
        p.wait(15)
    finally:
        stop.set()
        watcher.join()
    left = wait_gone(sorted(seen), 3.0)
    kill_all(left)
    assert not left
    state = _check_result(out)
    # killed before its result: status 1; after (while closing Zenoh): 1 too, with the result there
    assert p.returncode == 1 or (p.returncode == 0 and state == "complete"), (p.returncode, state)
    return state, p.returncode


def test_world_killed_at_random_instants_leaves_no_partial_result(tmp_path: Path) -> None:
    rng = random.Random(11)
    trials = [(tmp_path / f"w{i}", random.Random(rng.random())) for i in range(20)]
    with ThreadPoolExecutor(3) as pool:
        outcomes = list(pool.map(lambda t: _world_kill_trial(*t), trials))
    states = [o[0] for o in outcomes]
    print(
        f"\n{len(outcomes)} world kills: {states.count('absent')} absent, {states.count('complete')} complete"
    )
    assert len(outcomes) == 20


WRITER = """
import json, sys
from pathlib import Path
from comms.osutil import write_atomic
path = Path(sys.argv[1])
print("ready", flush=True)
i = 0
while True:  # ever new complete results, about 300 kB each, until killed
    write_atomic(path, json.dumps({"i": i, "trajectory_sha256": str(i) * 64, "pad": ["x" * 100] * 3000}))
    i += 1
"""


def _writer_kill_trial(out: Path, rng: random.Random) -> int:
    out.mkdir()
    p = popen([sys.executable, "-c", WRITER, str(out / "result.json")], stdout=subprocess.PIPE)
    assert p.stdout is not None and p.stdout.readline() == b"ready\n"
    time.sleep(rng.uniform(0.0, 0.3))
    p.kill()
    p.wait()
    path = out / "result.json"
    if not path.exists():
        return -1
    return int(json.loads(path.read_text())["i"])  # raises on a half-written file


def test_result_file_killed_mid_write_is_old_or_new(tmp_path: Path) -> None:
    rng = random.Random(3)
    trials = [(tmp_path / f"k{i}", random.Random(rng.random())) for i in range(20)]
    with ThreadPoolExecutor(3) as pool:
        versions = list(pool.map(lambda t: _writer_kill_trial(*t), trials))
    print(f"\n20 kills mid-write: last complete versions {versions}")
    assert sum(v >= 0 for v in versions) >= 15  # it was writing when killed


def test_viewer_bridge_dying_before_the_first_tick_ends_the_run_with_its_reason(tmp_path: Path) -> None:
    """The world waits for the bridge to join before its first tick: a bridge that dies first
    must not leave it waiting out its join timeout. The world is held (SIGSTOP) so that the
    bridge surely dies before the run starts."""
    p = _launcher(
        cli("run", "t3", "--quiet", "--save", str(tmp_path / "rec.rrd"), "--out", str(tmp_path / "run"))
    )
    try:
        deadline = time.monotonic() + 30
        world: list[int] = []
        bridge: list[int] = []
        while time.monotonic() < deadline and not (world and bridge):
            kids = descendants(p.pid)
            world = [k for k in kids if "world" in cmdline(k)]
            bridge = [k for k in kids if "viz.bridge" in cmdline(k)]
            if world:
                os.kill(world[0], signal.SIGSTOP)
            time.sleep(0.005)
        assert world and bridge
        kids = descendants(p.pid)
        kill_all(bridge)
        time.sleep(0.5)
        os.kill(world[0], signal.SIGCONT)
        _, err = p.communicate(timeout=30)
    finally:
        kill_all(sorted(descendants(p.pid)))
    assert p.returncode == 1, err
    assert "the viewer bridge was killed by SIGKILL before the run started" in err, err
    assert not wait_gone(sorted(kids), 3.0)
    assert not (tmp_path / "rec.rrd").exists()
    result = tmp_path / "run" / "result.json"
    assert not result.exists() or json.loads(result.read_text())["ticks"] == 0  # the run never started


def test_malformed_config_reply_is_one_line_and_exit_1(tmp_path: Path) -> None:
    """A world whose config reply decodes as a ``Config`` but whose content breaks the contract
    (``AgentSetup``: peers not an array; then a setup without the agent's spec): the agent says
    so in one line on stderr and exits 1, no traceback."""
    from comms import session
    from world.scenario import agent_config, load_scenario

    good = agent_config(load_scenario("t3"), "a")
    for bad, why in (({**good, "peers": 3}, "AgentSetup.peers"), ({**good, "agent": {}}, "missing")):
        endpoint = session.endpoint(session.LOOPBACK, session.free_port())
        key = Keys("rbadcfg").config("a")
        z = session.open_world_session(endpoint)
        try:
            reply = messages.encode(messages.Config(agent=bad, map={"bounds": [0.0, 0.0, 1.0, 1.0]}))
            z.declare_queryable(key, lambda q, r=reply, k=key: q.reply(k, r))
            token = z.liveliness().declare_token(Keys("rbadcfg").alive("world", "main"))
            p = subprocess.run(
                cli("agent", "--run", "rbadcfg", "--id", "a", "--connect", endpoint),
                cwd=ROOT, capture_output=True, text=True, timeout=60, stdin=subprocess.DEVNULL,
            )  # fmt: skip
            token.undeclare()
        finally:
            z.close()
        lines = p.stderr.strip().splitlines()
        assert p.returncode == 1, p.stderr
        assert len(lines) == 1 and "Traceback" not in p.stderr, p.stderr
        assert lines[0].startswith("rasteirinho agent a: the world's configuration"), lines[0]
        assert why in lines[0], lines[0]


def test_a_killed_agent_keeps_its_newest_statistics(tmp_path: Path) -> None:
    """Statistics travel apart from commands, about once per simulated second: an agent killed
    for good is in result.json with the counters of its newest Stats, not with zeros."""
    run = ManualRun(tmp_path, world_args=["--speed", "2", "--duration", "8"])
    try:
        run.wait_sim(3.0)
        run.agents["a"].kill()
        run.agents["a"].wait()
        result = run.finish()
        assert run.agents["b"].wait(10) == 0 and run.world.returncode == 0
    finally:
        run.close()
    (crash,) = _events(result, "a", "crashed")
    a, b = result["agents"]["a"]["net"], result["agents"]["b"]["net"]
    print(f"\nkilled at tick {crash['tick']}: a's newest counters {a}; b's final {b}")
    assert result["agents"]["a"]["crashed_at"] == crash["tick"]
    # a publishes its pose every tick; its newest Stats is at most a simulated second (10 ticks) old
    assert crash["tick"] - 10 - 2 <= a["sent"] <= crash["tick"] + 1
    assert a["links"]["b"]["pose"]["received"] == a["received"] > 0  # what it heard from b, by link
    assert b["links"]["a"]["pose"]["received"] >= a["sent"]  # b heard a until the kill, after a's Stats
