"""Bad input and intruders, with real processes: a rogue Zenoh client fuzzing every key
a world and its agents subscribe to changes nothing and every refusal is counted; another run
and a rogue on another run id have no effect; nothing listens beyond loopback and multicast
scouting is off; with ``--secure`` Zenoh itself refuses an agent's process publishing another
agent's keys. ``RASTEIRINHO_SOAK=1`` adds the 100,000-message soak (not run by default)."""

from __future__ import annotations

import json
import math
import os
import random
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import msgpack
import numpy as np
import pytest
from harness import ROOT, ManualRun, cli, cmdline, descendants, kill_all, popen
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from support import rasteirinho

from agents.control import ControllerParams
from comms import messages as m
from comms import session
from comms.keys import Keys
from world import guard as world_guard

DURATION = "15"  # [s] sim; t3 at seed 1
AGENTS = ("a", "b")


@pytest.fixture(scope="module")
def clean_sha(tmp_path_factory: pytest.TempPathFactory) -> str:
    r = rasteirinho("run", "t3", "--quiet", "--duration", DURATION, out=tmp_path_factory.mktemp("clean"))
    assert r.status == 0, r.stderr
    assert r.result is not None and r.result["rejected"] == {}
    return str(r.result["trajectory_sha256"])


# --------------------------------------------------------------------------- junk


def _depth() -> bytes:
    return m.pack_f32(np.full(640, 1.5))


def _valid(kind: str, sender: str = "a", tick: int = 5) -> m.Message:
    """A well-formed message of each kind the run's processes subscribe to."""
    if kind == "cmd":
        return m.Command(tick, 0.1, 0.0, 3, (3.3, 3.0, 0.0), False)
    if kind == "sense":
        return m.Sense(tick, tick * 0.1, 0.0, 0.0, 0.0, 0.0, None, _depth(), {"b": 1}, {"b": 5.0})
    if kind == "pose":
        return m.Pose(sender, 3, 0.3, 3.3, 3.0, 0.0, 0.1, 0.0, 0.2)
    if kind == "obstacle":
        return m.Obstacle(sender, 3, 0.3, m.pack_f32(np.array([[5.0, 3.0]])))
    return m.RunState("running", tick)


def _body(msg: m.Message) -> dict[str, Any]:
    return msgpack.unpackb(m.encode(msg), raw=False)


def _pack(body: dict[str, Any]) -> bytes:
    return msgpack.packb(body, use_bin_type=True)


def _keys(run: str) -> dict[str, list[str]]:
    k = Keys(run)
    return {
        "cmd": [k.cmd(a) for a in (*AGENTS, "zz")],
        "sense": [k.sense(a) for a in AGENTS],
        "pose": [k.net("pose", a) for a in (*AGENTS, "zz")],
        "obstacle": [k.net("obstacle", a) for a in AGENTS],
        "state": [k.state],
    }


# Each entry makes a payload for a key of that kind that must be refused: malformed, or
# well-formed but implausible. (A well-formed *plausible* message on an open run is the agent's
# as far as anyone can tell; test_secure_run_refuses_another_agents_keys covers that.)
Mutation = Callable[[str, str, random.Random], bytes]


def _mutations() -> list[tuple[str, Mutation]]:
    def rand_bytes(kind: str, key: str, r: random.Random) -> bytes:
        return r.randbytes(r.randint(0, 300))

    def truncated(kind: str, key: str, r: random.Random) -> bytes:
        whole = m.encode(_valid(kind, Keys.last_chunk(key)))
        return whole[: r.randint(0, len(whole) - 1)]

    def wrong_kind(kind: str, key: str, r: random.Random) -> bytes:
        other = r.choice([k for k in ("cmd", "sense", "pose", "obstacle", "state") if k != kind])
        return m.encode(_valid(other))

    def wrong_version(kind: str, key: str, r: random.Random) -> bytes:
        body = _body(_valid(kind, Keys.last_chunk(key)))
        body["version"] = r.choice([0, 2, 99, -1, "1", 1.0])
        return _pack(body)

    def non_finite(kind: str, key: str, r: random.Random) -> bytes:
        body = _body(_valid(kind, Keys.last_chunk(key)))
        field = {"cmd": "v", "sense": "gyro", "pose": "x", "obstacle": "t", "state": "tick"}[kind]
        body[field] = r.choice([math.nan, math.inf, -math.inf])
        if kind == "obstacle":  # and NaN inside the raw points
            body["points"] = m.pack_f32(np.array([[math.nan, 1.0]]))
        return _pack(body)

    def absurd(kind: str, key: str, r: random.Random) -> bytes:
        big = r.choice([1e12, -1e12, 1e30])
        sender = Keys.last_chunk(key)
        if kind == "cmd":
            v = m.Command(r.randint(0, 200), 0.1, 0.0, 3, (big, 3.0, 0.0), False)
            return m.encode(v)
        if kind == "sense":  # a fix a world away, or a depth image of the wrong width
            s = _valid("sense", tick=r.randint(0, 149))
            choice = r.choice(["fix", "depth", "tick"])
            body = _body(s)
            if choice == "fix":
                body["fix"] = [big, 1.0]
                body["depth"] = b""  # (and no plausible depth either)
            elif choice == "depth":
                body["depth"] = m.pack_f32(np.full(r.choice([0, 1, 639, 641]), 1.0))
            else:
                body["tick"] = r.choice([-1, 10**6, 2**40])
            return _pack(body)
        if kind == "pose":
            return m.encode(m.Pose(sender, 10**6, 0.3, big, 3.0, 0.0, 0.1, 0.0, 0.2))
        if kind == "obstacle":
            return m.encode(m.Obstacle(sender, 10**6, 0.3, m.pack_f32(np.array([[big, 3.0]]))))
        return m.encode(m.RunState("bogus", 5))

    def backwards(kind: str, key: str, r: random.Random) -> bytes:
        seq = -r.randint(2, 10**6)
        sender = Keys.last_chunk(key)
        if kind == "cmd":
            return m.encode(m.Command(r.randint(0, 200), 0.1, 0.0, seq, (3.3, 3.0, 0.0), False))
        if kind == "pose":
            return m.encode(m.Pose(sender, seq, 0.3, 3.3, 3.0, 0.0, 0.1, 0.0, 0.2))
        if kind == "obstacle":
            return m.encode(m.Obstacle(sender, seq, 0.3, m.pack_f32(np.array([[5.0, 3.0]]))))
        if kind == "sense":
            return m.encode(_valid("sense", tick=-r.randint(1, 100)))
        return m.encode(m.RunState("done", -r.randint(1, 100)))  # a "done" from before the run

    def impostor(kind: str, key: str, r: random.Random) -> bytes:
        owner = Keys.last_chunk(key)
        other = r.choice([a for a in (*AGENTS, "zz") if a != owner])
        if kind in ("pose", "obstacle"):
            return m.encode(_valid(kind, sender=other))  # sender field names someone else
        if kind == "cmd":  # too fast for any rasteirinho
            return m.encode(m.Command(r.randint(0, 200), 9.0, 50.0, 3, (3.3, 3.0, 0.0), False))
        if kind == "sense":
            return m.encode(_valid("sense", tick=10**6))
        return m.encode(m.RunState("done", -1))

    return [
        ("random-bytes", rand_bytes),
        ("truncated", truncated),
        ("wrong-kind", wrong_kind),
        ("wrong-version", wrong_version),
        ("non-finite", non_finite),
        ("absurd", absurd),
        ("backwards", backwards),
        ("impostor", impostor),
    ]


MUTATIONS = _mutations()


def junk(run: str, r: random.Random) -> tuple[str, bytes]:
    keys = _keys(run)
    kind = r.choice(list(keys))
    key = r.choice(keys[kind])
    _, make = r.choice(MUTATIONS)
    return key, make(kind, key, r)


def _counted(result: dict[str, Any]) -> tuple[dict[str, int], dict[str, dict[str, int]]]:
    return result["rejected"], {a: result["agents"][a]["rejected"] for a in AGENTS}


def test_fuzzing_every_key_changes_nothing_and_is_counted(tmp_path: Path, clean_sha: str) -> None:
    run = ManualRun(tmp_path, run="rfuzz", world_args=["--speed", "2", "--duration", DURATION])
    rogue = session.open_client_session(run.endpoint, timeout=30.0)
    sent = {"n": 0}
    try:
        run.wait_sim(0.5)  # agents running: their inboxes know where the peers' sequences stand

        @settings(max_examples=250, deadline=None, database=None, suppress_health_check=list(HealthCheck))
        @given(st.randoms(use_true_random=False), st.integers(1, 12))
        def publish(r: random.Random, n: int) -> None:
            for _ in range(n):
                key, payload = junk(run.run, r)
                rogue.put(key, payload)
                sent["n"] += 1

        publish()
        for key in ("cmd", "sense", "pose"):  # and a few oversized payloads
            rogue.put(_keys(run.run)[key][0], b"\x00" * (m.MAX_PAYLOAD + 1))
            sent["n"] += 1
        # forged relays (an open run lets anyone put on the world's relay key): garbage, keys of
        # no net shape, and peer junk as a relay would carry it
        r0 = random.Random(7)
        net = [j for j in (junk(run.run, r0) for _ in range(200)) if "/net/" in j[0]][:20]
        for forged in (
            b"\xc1",
            m.encode(m.Relay(0, ("x", f"rst/{run.run}/pose/b", ""), (b"1", b"2", b"3"))),
            m.encode(m.Relay(0, tuple(k for k, _ in net), tuple(p for _, p in net))),
        ):
            rogue.put(Keys(run.run).relay, forged)
            sent["n"] += 1
        assert run.t < float(DURATION), "the run ended before the fuzzing did"
        result = run.finish()
    finally:
        rogue.close()
        run.close()
    world, agents = _counted(result)
    total = sum(world.values()) + sum(sum(v.values()) for v in agents.values())
    print(f"\nfuzz: {sent['n']} messages sent, {total} refusals counted; world {world}; agents {agents}")
    assert result["completed"] and result["late_commands"] == 0
    assert result["trajectory_sha256"] == clean_sha
    assert world.get("oversized") == 1 and world.get("unknown-agent", 0) > 0
    assert {"malformed", "bad-version", "non-finite", "wrong-kind"} <= world.keys()
    assert world.keys() & {"implausible-estimate", "implausible-speed", "seq-backwards"}
    assert agents["a"].get("oversized") == 1 and agents["b"].get("net:oversized") == 1
    for a in AGENTS:
        assert {"malformed", "bad-version", "stale-tick"} <= agents[a].keys()
        assert {"net:malformed", "net:spoofed-sender", "net:stale-seq", "net:bad-key"} <= agents[a].keys()
        assert agents[a].keys() & {"net:seq-jump", "net:implausible-pose", "net:implausible-points"}
    # every message is refused by at least one process (net and state ones by both agents)
    assert total >= sent["n"]


def test_isolated_from_other_runs_and_rogues_on_other_run_ids(tmp_path: Path, clean_sha: str) -> None:
    run = ManualRun(tmp_path / "x", run="riso", world_args=["--speed", "2", "--duration", DURATION])
    other = popen(cli("run", "t3", "--quiet", "--duration", DURATION, "--out", str(tmp_path / "y")))
    # a real rogue process on this run's endpoint, publishing plausible messages under its own run id
    rogue = popen([sys.executable, "-c", ROGUE_OTHER_RUN, run.endpoint, "rrogue"], log=tmp_path / "rogue.log")
    try:
        run.wait_sim(1.0)
        listening = _listening()
        world_pid = run.world.pid
        agent_pids = [p.pid for p in run.agents.values()]
        result = run.finish()
        assert other.wait(60) == 0
        rogue.wait(10)
    finally:
        kill_all([p.pid for p in (other, rogue) if p.poll() is None])
        run.close()
    assert rogue.returncode == 0, (tmp_path / "rogue.log").read_text()
    assert result["trajectory_sha256"] == clean_sha
    world, agents = _counted(result)
    assert world == {} and agents == {"a": {}, "b": {}}  # nothing of the rogue's ever arrived
    # loopback only: the world listens on 127.0.0.1:<port>, agents listen nowhere, no multicast
    port = int(run.endpoint.rsplit(":", 1)[1])
    assert ("tcp", f"127.0.0.1:{port}") in listening[world_pid]
    assert all(addr.startswith("127.0.0.1:") for _, addr in listening[world_pid]), listening[world_pid]
    assert all(not listening.get(p) for p in agent_pids), listening
    assert not any(addr.endswith(":7446") for socks in listening.values() for _, addr in socks)


def _listening() -> dict[int, set[tuple[str, str]]]:
    """pid -> (proto, local address) of every listening TCP / bound UDP socket (``ss``)."""
    out = subprocess.run(["ss", "-Hltunp"], capture_output=True, text=True, check=True).stdout
    found: dict[int, set[tuple[str, str]]] = {}
    for line in out.splitlines():
        cols = line.split()
        for part in line.split("pid=")[1:]:
            found.setdefault(int(part.split(",")[0]), set()).add((cols[0], cols[4]))
    return found


ROGUE_OTHER_RUN = """
import sys, time
import numpy as np
from comms import messages as m, session
from comms.keys import Keys
endpoint, run = sys.argv[1], sys.argv[2]
k = Keys(run)
z = session.open_client_session(endpoint, timeout=30.0)
depth = m.pack_f32(np.full(640, 1.5))
deadline = time.monotonic() + 3.0
tick = 0
while time.monotonic() < deadline:
    for a in ("a", "b"):
        z.put(k.cmd(a), m.encode(m.Command(tick, 0.15, 1.0, tick, (3.3, 3.0, 0.0), False)))
        z.put(k.sense(a), m.encode(m.Sense(tick, tick * 0.1, 0.5, 0.0, 0.01, 0.0, None, depth, {}, {})))
        z.put(k.net("pose", a), m.encode(m.Pose(a, tick, tick * 0.1, 5.0, 3.0, 0.0, 0.1, 0.0, 0.2)))
    z.put(k.state, m.encode(m.RunState("done", tick)))
    tick += 1
    time.sleep(0.002)
z.close()
"""


def test_default_config_is_loopback_without_multicast() -> None:
    conf = session.make_config(mode="peer", listen=["tcp/127.0.0.1:7447"])
    assert json.loads(conf.get_json("scouting/multicast/enabled")) is False
    assert json.loads(conf.get_json("listen/endpoints")) == ["tcp/127.0.0.1:7447"]
    client = session.make_config(mode="client", connect=["tcp/127.0.0.1:7447"])
    assert json.loads(client.get_json("scouting/multicast/enabled")) is False
    assert json.loads(client.get_json("listen/endpoints")) == []
    with pytest.warns(UserWarning, match="reachable from other hosts"):
        session.make_config(mode="peer", listen=["tcp/0.0.0.0:7447"])


def test_listening_beyond_loopback_is_explicit_and_warned(tmp_path: Path) -> None:
    r = rasteirinho("run", "t3", "--quiet", "--duration", "0.5", "--listen-host", "0.0.0.0", out=tmp_path)
    assert r.status == 0, r.stderr
    assert "warning: the world listens on 0.0.0.0: reachable from other hosts" in r.stderr


def test_world_speed_defaults_match_the_controller() -> None:
    assert ControllerParams.v_max == world_guard.V_MAX_DEFAULT
    assert ControllerParams.w_max == world_guard.W_MAX_DEFAULT


# --------------------------------------------------------------------------- access control

ROGUE_WITH_CREDENTIALS = """
import json, sys, time
import zenoh
from comms import messages as m, session
from comms.keys import Keys
endpoint, run, access, n = sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4])
k = Keys(run)
seen = {"net": 0, "sense_a": 0, "config_a": 0}
z = session.open_client_session(endpoint, access=access, timeout=30.0)
z.declare_subscriber(k.all_net, lambda s: seen.__setitem__("net", seen["net"] + 1))
z.declare_subscriber(k.sense("a"), lambda s: seen.__setitem__("sense_a", seen["sense_a"] + 1))
deadline = time.monotonic() + 30
while seen["net"] < 5 and time.monotonic() < deadline:  # the run is under way
    time.sleep(0.01)
junk = b"\\xc1"  # never valid msgpack
for tick in range(n):
    z.put(k.cmd("b"), junk)  # its own key: allowed, so the world counts it as malformed
    z.put(k.net("pose", "b"), junk)  # allowed: agent a counts it
    z.put(k.cmd("a"), junk)  # another agent's keys: Zenoh must drop these
    z.put(k.net("pose", "a"), junk)
    z.put(k.telemetry("a"), junk)
    cmd = m.Command(tick, 0.15, 1.0, 0, (3.3, 3.0, 0.0), False)
    z.put(k.cmd("a"), m.encode(cmd))  # a plausible command for a: would steer it if it arrived
    time.sleep(0.002)
seen["config_a"] = sum(1 for r in z.get(k.config("a"), timeout=2.0) if r.ok is not None)
time.sleep(0.5)
print(json.dumps(seen))
z.close()
"""

ROGUE_WITHOUT_CREDENTIALS = """
import sys
import zenoh
from comms import session
try:
    session.open_client_session(sys.argv[1], timeout=3.0)
except zenoh.ZError:
    sys.exit(3)
"""


def test_secure_run_refuses_another_agents_keys(tmp_path: Path, clean_sha: str) -> None:
    out = tmp_path / "run"
    p = subprocess.Popen(
        cli("run", "t3", "--quiet", "--secure", "--speed", "2", "--duration", DURATION, "--out", str(out)),
        cwd=ROOT,
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    n = 100
    try:
        creds = out / ".zenoh" / "agent-b.json"
        deadline = time.monotonic() + 30
        worlds: list[list[str]] = []
        while time.monotonic() < deadline and not worlds:
            worlds = [cmdline(k) for k in descendants(p.pid) if "world" in cmdline(k)]
            time.sleep(0.05)
        assert worlds and creds.exists()
        args = worlds[0]
        endpoint, run = args[args.index("--listen") + 1], args[args.index("--run") + 1]
        assert oct(os.stat(creds).st_mode & 0o777) == "0o600"
        assert oct(os.stat(creds.parent).st_mode & 0o777) == "0o700"
        rogue = subprocess.run(
            [sys.executable, "-c", ROGUE_WITH_CREDENTIALS, endpoint, run, str(creds), str(n)],
            cwd=ROOT, capture_output=True, text=True, timeout=60,
        )  # fmt: skip
        stranger = subprocess.run(
            [sys.executable, "-c", ROGUE_WITHOUT_CREDENTIALS, endpoint],
            cwd=ROOT,
            capture_output=True,
            timeout=30,
        )
        _, err = p.communicate(timeout=60)
    finally:
        kill_all(sorted(descendants(p.pid)))
    assert rogue.returncode == 0, rogue.stderr
    seen = json.loads(rogue.stdout)
    assert p.returncode == 0, err
    result = json.loads((out / "result.json").read_text())
    world, agents = _counted(result)
    print(f"\nsecure: world refused {world}, agents {agents}; the rogue (as b) saw {seen}")
    # what b may send arrived and was counted; what it may not never reached anyone
    assert world == {"malformed": n}
    assert agents == {"a": {"net:malformed": n}, "b": {}}
    assert result["trajectory_sha256"] == clean_sha
    assert seen["net"] > 0 and seen["sense_a"] == 0 and seen["config_a"] == 0
    assert stranger.returncode == 3  # no credentials: Zenoh refuses the session itself
    assert not (out / ".zenoh").exists()  # the credentials went with the run


# --------------------------------------------------------------------------- soak


@pytest.mark.skipif(not os.environ.get("RASTEIRINHO_SOAK"), reason="set RASTEIRINHO_SOAK=1 (about 2 minutes)")
def test_fuzz_soak_100k_messages(tmp_path: Path) -> None:
    clean = rasteirinho("run", "t3", "--quiet", "--duration", "60", out=tmp_path / "clean")
    run = ManualRun(tmp_path / "fuzzed", run="rsoak", world_args=["--speed", "1", "--duration", "60"])
    rogue = session.open_client_session(run.endpoint, timeout=30.0)
    r = random.Random(1)
    total = 100_000
    try:
        run.wait_sim(0.5)
        t0 = time.monotonic()
        for i in range(total):
            rogue.put(*junk(run.run, r))
            if i % 100 == 99:  # about 2,000 messages per wall second, spread over the run
                time.sleep(max(0.0, t0 + (i + 1) / 2000 - time.monotonic()))
        assert run.t < 60.0
        result = run.finish()
    finally:
        rogue.close()
        run.close()
    world, agents = _counted(result)
    refused = sum(world.values()) + sum(sum(v.values()) for v in agents.values())
    print(f"\nsoak: {total} messages in {time.monotonic() - t0:.0f} s; {refused} refusals")
    print(f"world {json.dumps(world)}")
    for a in AGENTS:
        print(f"agent {a} {json.dumps(agents[a])}")
    assert clean.result is not None
    assert result["completed"] and result["late_commands"] == 0
    assert result["trajectory_sha256"] == clean.result["trajectory_sha256"]
