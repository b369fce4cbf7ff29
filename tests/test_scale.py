"""Scaling to swarms: a join timeout is one line naming who never came (world and launcher, real
processes), the join wait grows with N, and a 30-agent swarm (bench/swarm.py) is reproducible:
the same hash twice in-process, and the same hash again over 30 real agent processes; 100 agent
processes start, run 50 ticks and stop, leaving a complete result.json and no process. Never
timed: nothing here asserts on wall time."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path
from types import ModuleType

import msgpack
import numpy as np
import pytest
from harness import ROOT, cli, descendants, popen, wait_gone
from support import rasteirinho, unmeasured

from comms import messages, session
from experiments import launcher
from experiments.local import run_local
from world.join import JOIN_BASE, JOIN_PER_AGENT, JoinTimeoutError, join_timeout
from world.scenario import load_scenario
from world.sim import CommandIn, Sim


def _bench_module(name: str) -> ModuleType:
    """bench/NAME.py, loaded from its file: bench/ is no package, and putting it on sys.path would
    let bench/viz.py shadow the viz package for every test collected after this one."""
    spec = importlib.util.spec_from_file_location(f"bench_{name}", ROOT / "bench" / f"{name}.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


swarm = _bench_module("swarm")


def test_join_timeout_scales_with_the_number_of_agents_and_can_be_given() -> None:
    assert join_timeout(2) == JOIN_BASE + 2 * JOIN_PER_AGENT
    assert join_timeout(100) > join_timeout(10) > join_timeout(1)
    assert join_timeout(100, 5.0) == 5.0
    with pytest.raises(ValueError):
        join_timeout(3, 0.0)
    many = str(JoinTimeoutError([f"r{i:03d}" for i in range(40)], 12.0, total=100))
    assert many.startswith("agents r000, r001") and "and 28 more (of 100) never joined within 12 s" in many


def test_world_names_the_agent_that_never_joined_in_one_line(tmp_path: Path) -> None:
    """``rasteirinho world`` for t3 (agents a and b) with only a started: exit 1, one line on
    stderr naming b, no traceback; a, left waiting, ends too and says nothing misleading."""
    endpoint = session.endpoint(session.LOOPBACK, session.free_port())
    world = popen(
        cli("world", "t3", "--run", "rjoin1", "--listen", endpoint, "--join-timeout", "4"),
        log=tmp_path / "world.log",
    )
    agent = popen(cli("agent", "--run", "rjoin1", "--id", "a", "--connect", endpoint), log=tmp_path / "a.log")
    try:
        assert world.wait(120) == 1
        assert agent.wait(30) == 1
    finally:
        for p in (world, agent):
            if p.poll() is None:
                p.kill()
    lines = [line for line in (tmp_path / "world.log").read_text().splitlines() if line.strip()]
    said = "agent b (of 2) never joined within 4 s (--join-timeout); the run did not start"
    assert lines == [f"rasteirinho world: {said}"]
    assert "Traceback" not in (tmp_path / "a.log").read_text()


def _watch(launch: launcher.Launch) -> launcher.RunOutcome:
    """Start and watch ``launch`` to its end, then leave no process or file of it behind."""
    try:
        launch.start()
        return launch.watch()
    finally:
        launch.kill_all()
        launch.cleanup()


class _WithoutAgentB(launcher.Launch):
    """The launcher as ``rasteirinho run`` uses it, except that agent b is never started."""

    def _fork(self, name: str, args: list[str]):  # type: ignore[no-untyped-def]
        return None if name == "agent-b" else super()._fork(name, args)


@pytest.mark.process  # through launcher.Launch
def test_launcher_reports_the_missing_agent_in_one_line(tmp_path: Path) -> None:
    req = launcher.RunRequest(source="t3", out=tmp_path, join_timeout=4.0)
    launch = _WithoutAgentB(req, load_scenario("t3"))
    outcome = _watch(launch)
    assert outcome.status == 1
    assert outcome.message == "agent b (of 2) never joined within 4 s (--join-timeout); the run did not start"
    assert "\n" not in outcome.message and "Traceback" not in (tmp_path / "world.log").read_text()
    assert outcome.result is None  # a run that never started has no result.json (no table either)


def test_swarm_scenario_is_the_one_its_file_holds(tmp_path: Path) -> None:
    path = swarm.write(30, tmp_path / "swarm30.toml", duration=5.0)
    assert load_scenario(str(path)) == swarm.scenario(30, duration=5.0)


@pytest.mark.parametrize("name", ["t3", "t7", "t8", "s5-opposite", "kidnap", "swarm-30", "swarm-30-ranged"])
def test_batched_senses_are_the_bytes_of_one_sense_per_agent(name: str, tmp_path: Path) -> None:
    """``Sim.sense_all`` (world.sensing: batched cameras, spliced packing) against
    ``encode(Sim.sense(a, ...))`` per agent, on two sims stepped alike: pinhole and 360° cameras,
    people, a box one agent cannot see, a kidnap, 30 agents, with a radio range (then the
    Senses carry the peers' distances); varying watermarks."""
    if name == "swarm-30-ranged":
        s = load_scenario(str(swarm.write(30, tmp_path / "swarm.toml", 10.0)), ["comms.pose.range=6.0"])
    else:
        s = swarm.scenario(30, 10.0) if name == "swarm-30" else load_scenario(name)
    batched, serial = Sim(s), Sim(s)
    ids = list(batched.agents)
    seqs = {a: 3 * i - 1 for i, a in enumerate(ids)}
    for k in range(40):
        want = [messages.encode(serial.sense(a, {p: seqs[p] for p in ids if p != a})) for a in ids]
        assert batched.sense_all(seqs) == want, f"tick {k}"
        cmd = {a: CommandIn(0.15, 0.3 * (i % 3 - 1), (), False) for i, a in enumerate(ids)}
        batched.step(cmd)
        serial.step(cmd)
        seqs = {a: v + k % 2 for a, v in seqs.items()}


def test_a_range_limit_cuts_the_links_beyond_it_and_no_limit_sends_no_distances() -> None:
    """The Senses carry the peers' true distances only in a run with a range limit, and the
    limit still cuts what lies beyond it (T3's robots pass within 3 m of each other, not always)."""
    free, ranged = Sim(load_scenario("t3")), Sim(load_scenario("t3", ["comms.pose.range=3.0"]))
    assert not free.ranged and ranged.ranged
    assert free.sense("a", {"b": 0}).ranges == {} and ranged.sense("a", {"b": 0}).ranges["b"] > 3.0
    links = {
        limit: run_local(load_scenario("t3", limit)).result["agents"]["b"]["net"]["links"]["a"]["pose"]
        for limit in ((), ("comms.pose.range=3.0",))
    }
    assert links[()]["out_of_range"] == 0 and links[()]["delivered"] == links[()]["received"]
    cut = links[("comms.pose.range=3.0",)]
    assert (
        0 < cut["out_of_range"] < cut["received"]
        and cut["delivered"] + cut["out_of_range"] == cut["received"]
    )


def test_command_decode_fast_path_refuses_and_names_like_before() -> None:
    """The world decodes every agent's per-link counts each tick (O(N) per command): the fast
    path for int tuples and maps must accept the same and name a bad entry the same way."""
    links = {f"r{i:03d}/{t}": (i, 1, 2, 0, 0, 0) for i in range(99) for t in ("pose", "obstacle")}
    cmd = messages.Stats(tick=3, final=False, sent=1, received=2, dropped=0, links=links)
    assert messages.decode(messages.encode(cmd), messages.Stats) == cmd
    for bad, got in (("x", "str"), (True, "bool"), (1.5, "float")):
        body = msgpack.unpackb(messages.encode(cmd))
        body["links"]["r007/pose"] = [1, bad, 2]
        with pytest.raises(messages.DecodeError, match=f"links.r007/pose: expected int, got {got}"):
            messages.decode(msgpack.packb(body), messages.Stats)


def test_30_agents_in_process_give_the_same_hash_twice() -> None:
    s = swarm.scenario(30, duration=10.0)
    first, second = run_local(s).result, run_local(s).result
    assert first["ticks"] == second["ticks"] == 100
    assert first["trajectory_sha256"] == second["trajectory_sha256"]
    assert {a: unmeasured(m) for a, m in first["agents"].items()} == {
        a: unmeasured(m) for a, m in second["agents"].items()
    }


def test_30_agents_as_30_processes_match_the_in_process_run(tmp_path: Path) -> None:
    """One world and 30 agent processes over Zenoh for 3 s of simulated time: every agent
    drove every tick, and the trajectories are the in-process run's."""
    path = swarm.write(30, tmp_path / "swarm30.toml", duration=3.0)
    r = rasteirinho("run", str(path), "--quiet", out=tmp_path / "out", timeout=400.0)
    assert r.status == 0, r.stderr
    assert r.result is not None and r.result["completed"] and r.result["ticks"] == 30
    assert r.result["commands"] == {f"r{i:03d}": 30 for i in range(30)}
    assert len(list((tmp_path / "out").glob("agent-*.log"))) == 30
    assert (
        r.result["trajectory_sha256"]
        == run_local(swarm.scenario(30, duration=3.0)).result["trajectory_sha256"]
    )


@pytest.mark.parametrize("name", ["t1", "t2", "s5-opposite", "swarm-30"])
def test_field_cache_gives_the_arrays_building_gives(name: str, tmp_path: Path, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    """agents.fieldcache: the first call builds and writes the file, the second loads it; every
    array (dtype included) and every component is the one KnownMap.from_dict builds."""
    from agents import fieldcache
    from agents.planning.grid import KnownMap
    from world import maps

    monkeypatch.setenv("RASTEIRINHO_CACHE", str(tmp_path / "cache"))
    s = swarm.scenario(30, 5.0) if name == "swarm-30" else load_scenario(name)
    known = messages.decode(messages.encode(messages.Config(agent={}, map=maps.build(s).known()))).map
    built = KnownMap.from_dict(known)
    first = fieldcache.known_map(known)
    assert len(list((tmp_path / "cache").glob("knownmap-*.npz"))) == 1
    loaded = fieldcache.known_map(known)
    for km in (first, loaded):
        assert (km.origin, km.cell, km.bounds) == (built.origin, built.cell, built.bounds)
        for f in ("occupancy", "labels", "distance", "nearest_flat", "free_flat"):
            a, b = getattr(km, f), getattr(built, f)
            assert a.dtype == b.dtype and np.array_equal(a, b), f
        assert len(km.components) == len(built.components)
        for c, d in zip(km.components, built.components, strict=True):
            assert (c.index, c.center, c.border) == (d.index, d.center, d.border)
            for f in ("xy", "rim", "nearest_flat"):
                assert getattr(c, f).dtype == getattr(d, f).dtype and np.array_equal(
                    getattr(c, f), getattr(d, f)
                )
    assert loaded.nearest((3.0, 3.0)) == built.nearest((3.0, 3.0))


def test_field_cache_ignores_a_directory_others_may_write(tmp_path: Path, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    from agents import fieldcache

    shared = tmp_path / "shared"
    shared.mkdir()
    shared.chmod(0o777)
    monkeypatch.setenv("RASTEIRINHO_CACHE", str(shared))
    assert fieldcache.cache_dir() is None
    monkeypatch.setenv("RASTEIRINHO_CACHE", "")
    assert fieldcache.cache_dir() is None


class _AgentBCrashes(launcher.Launch):
    """As ``rasteirinho run``, except that agent b's process fails as it starts."""

    def _fork(self, name: str, args: list[str]):  # type: ignore[no-untyped-def]
        if name == "agent-b":
            return self._spawn(
                name, [sys.executable, "-c", "import sys; sys.exit('agent b: cannot start (simulated)')"]
            )
        return super()._fork(name, args)


@pytest.mark.process  # through launcher.Launch
def test_launcher_stops_at_once_when_an_agent_dies_before_joining(tmp_path: Path) -> None:
    """No wait for the join timeout (set long here): one line naming the agent and its last words."""
    req = launcher.RunRequest(source="t3", out=tmp_path, join_timeout=600.0)
    launch = _AgentBCrashes(req, load_scenario("t3"))
    outcome = _watch(launch)
    assert outcome.status == 1
    assert outcome.message == "agent b exited with status 1 before joining: agent b: cannot start (simulated)"
    assert all(p.poll() is not None for p in outcome.processes)


def test_compact_ledger_is_in_ledger_fields_order() -> None:
    """comms.loss.compact spells its fields out (it runs for every Command): the same order."""
    from comms import loss

    ledger = loss.Ledger()
    fates = [
        loss.Fate(True, 0, 1, "delivered"),
        loss.Fate(False, 0, 0, "out-of-range"),
        loss.Fate(True, 2, 2, "delivered"),
    ]
    fates.append(loss.Fate(False, 0, 0, "dropped"))
    for i, fate in enumerate(fates * 3):
        ledger.record(f"r{i % 4}", "pose" if i % 2 else "obstacle", i, fate)
    want = {
        f"{s}/{t}": tuple(getattr(c, f) for f in loss.LEDGER_FIELDS) for (s, t), c in ledger._counts.items()
    }
    assert loss.compact(ledger) == want and list(loss.compact(ledger)) == sorted(want)


@pytest.mark.process  # launcher.Launch starts them: a name the collection's scan does not know
def test_100_agents_as_100_processes_run_50_ticks_and_leave_nothing(tmp_path: Path) -> None:
    """The launcher of ``rasteirinho run`` with the 100-robot swarm (a world and 100 agent
    processes) for 5 s of simulated time: it starts, every agent drives each of the 50 ticks, it
    ends with status 0 and every agent's exit status 0, result.json is complete (every agent's
    metrics and a link counter for every peer), and no process it started is left."""
    from experiments.runs import AGENT_METRICS

    n, ids = 100, [f"r{i:03d}" for i in range(100)]
    path = swarm.write(n, tmp_path / "swarm100.toml", duration=5.0)
    out = tmp_path / "out"
    # the world's lockstep wait raised from 2 s to 120 s per tick: on a loaded 2-core machine 100
    # agents' first ticks can take longer than 2 s, and they would be counted late (this test is
    # about starting, running and stopping, not speed)
    req = launcher.RunRequest(source=str(path), out=out, extra_world_args=("--lockstep-timeout", "120"))
    launch = launcher.Launch(req, load_scenario(str(path)))
    seen: set[int] = set()

    def on_progress(t: float) -> None:  # the world ticks: every process it and the agents started
        if not seen:
            template = [launch.template.proc] if launch.template is not None else []
            for p in [*launch.procs.values(), *template]:
                seen.add(p.pid)
                seen.update(descendants(p.pid))

    try:
        launch.start()
        outcome = launch.watch(on_progress)
        left = wait_gone(sorted(seen), 5.0)
    finally:
        launch.kill_all()
        launch.cleanup()
    assert outcome.status == 0 and outcome.message == "", outcome.message
    assert len(seen) >= n + 2 and left == []  # the world, the agents' template, the agents
    assert [p.returncode for p in outcome.processes] == [0] * (n + 2)
    result = json.loads((out / "result.json").read_text())
    assert result["completed"] and result["ticks"] == 50 and result["late_commands"] == 0
    assert result["commands"] == dict.fromkeys(ids, 50)
    assert sorted(result["agents"]) == ids
    for aid, m in result["agents"].items():
        assert set(AGENT_METRICS) <= set(m), aid
        assert len(m["net"]["links"]) == n - 1, aid  # a counter for every peer
    assert len(result["trajectory_sha256"]) == 64


class _TemplateFails(launcher.Launch):
    """As ``rasteirinho run``, except that the agents' template fails as it starts."""

    def _popen(self, name: str, args: list[str], stdout: int | None = None, stdin: int | None = None):  # type: ignore[no-untyped-def]
        if name == "forkserver":
            args = [sys.executable, "-c", "import sys; sys.exit('forkserver: cannot start (simulated)')"]
        return super()._popen(name, args, stdout, stdin)


@pytest.mark.process  # through launcher.Launch
def test_a_failed_agent_template_is_one_line_at_once(tmp_path: Path) -> None:
    """No agent can start: the run stops at once (not after the join timeout, set long here),
    naming the first agent it could not start and the template's last words."""
    req = launcher.RunRequest(source="t3", out=tmp_path, join_timeout=600.0)
    outcome = _watch(_TemplateFails(req, load_scenario("t3")))
    assert outcome.status == 1
    want = "could not start agent a: the agents' template exited with status 1: "
    assert outcome.message == want + "forkserver: cannot start (simulated)", outcome.message
    assert all(p.poll() is not None for p in outcome.processes)
