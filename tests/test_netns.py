"""A run across two hosts, made of two network namespaces joined by a veth pair (tests/netns.py):
the world in one, ``rasteirinho agents`` in the other, real Zenoh over the veth, real packet loss
from nftables, the link taken down and brought back. Only the namespaces' own addresses are ever
contacted; every namespace, nftables table and process is removed at the end, also on failure.

Skipped with one line when not root or without ``ip netns`` (nftables: ``make netns-tools``).
"""

from __future__ import annotations

import json
import re
import shlex
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from netns import WORLD_ADDR, Pair, unavailable
from scipy.stats import binom
from support import rasteirinho

PY = [sys.executable, "-m", "experiments.cli"]
PORT = 17447  # the world's port inside its namespace (nothing else listens there)
COMMAND = re.compile(r"on their host run:\n\s+(rasteirinho agents .+)\n")


def _skip(need_nft: bool = False) -> None:
    why = unavailable(need_nft)
    if why is not None:
        pytest.skip(why)


@pytest.fixture
def pair() -> Iterator[Pair]:
    _skip()
    with Pair() as p:
        yield p


@pytest.fixture(scope="module")
def single_host(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """t3's result from an ordinary single-host run."""
    _skip()
    r = rasteirinho("run", "t3", "--quiet", out=tmp_path_factory.mktemp("single"))
    assert r.status == 0 and r.result is not None, r.stderr
    return r.result


@pytest.fixture
def reference(single_host: dict[str, Any]) -> str:
    """t3's trajectory hash from an ordinary single-host run."""
    return str(single_host["trajectory_sha256"])


def _agents_command(log: Path, world: subprocess.Popen[bytes], timeout: float = 60.0) -> list[str]:
    """The ``rasteirinho agents`` command the world's launcher printed, as argv for this tree."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        m = COMMAND.search(log.read_text(errors="replace"))
        if m:
            words = shlex.split(m.group(1))
            assert words[:2] == ["rasteirinho", "agents"]
            return [*PY, *words[1:]]
        assert world.poll() is None, log.read_text(errors="replace")
        time.sleep(0.05)
    raise AssertionError(f"no agents command within {timeout} s: {log.read_text(errors='replace')}")


def _wait(p: subprocess.Popen[bytes], timeout: float, log: Path) -> int:
    try:
        return p.wait(timeout)
    except subprocess.TimeoutExpired:
        raise AssertionError(f"still running after {timeout} s: {log.read_text(errors='replace')}") from None


def _result(out: Path) -> dict[str, Any]:
    return json.loads((out / "result.json").read_text())


def _nothing_left(pair: Pair) -> None:
    deadline = time.monotonic() + 3.0
    while time.monotonic() < deadline and (pair.pids_in(pair.world) or pair.pids_in(pair.agents)):
        time.sleep(0.05)
    assert pair.pids_in(pair.world) == [] and pair.pids_in(pair.agents) == []


def _start(
    pair: Pair, tmp: Path, world_args: list[str], agents_extra: tuple[str, ...] = ()
) -> tuple[subprocess.Popen[bytes], subprocess.Popen[bytes], list[str]]:
    wlog, alog = tmp / "world-side.log", tmp / "agents-side.log"
    run = [*PY, "run", *world_args, "--quiet", "--out", str(tmp / "w")]
    run += ["--listen-host", WORLD_ADDR, "--listen-port", str(PORT)]
    world = pair.popen(pair.world, run, wlog)
    cmd = _agents_command(wlog, world)
    agents = pair.popen(pair.agents, [*cmd, "--out", str(tmp / "a"), *agents_extra], alog)
    return world, agents, cmd


def test_lockstep_across_namespaces_over_tcp_gives_the_single_host_hash(
    pair: Pair, single_host: dict[str, Any], tmp_path: Path
) -> None:
    reference = single_host["trajectory_sha256"]
    world, agents, cmd = _start(pair, tmp_path, ["t3", "--remote-agents", "a,b"])
    assert f"--connect tcp/{WORLD_ADDR}:{PORT}" in " ".join(cmd) and "--ids a,b" in " ".join(cmd)
    assert _wait(world, 120, tmp_path / "world-side.log") == 0
    assert _wait(agents, 10, tmp_path / "agents-side.log") == 0
    res = _result(tmp_path / "w")
    assert res["completed"] and res["events"] == [] and res["late_commands"] == 0
    assert res["trajectory_sha256"] == reference
    per_tick = {n: r["timing"]["wait"] / 1e3 for n, r in (("one host", single_host), ("veth", res))}
    print(f"\nlockstep wait per tick [ms]: {per_tick}")  # the cost of the network, not asserted
    _nothing_left(pair)


def _udp_links(pair: Pair, n: int, timeout: float = 60.0, connected: bool = True) -> dict[str, int]:
    """Wait until ``n`` agents in the agents' namespace have a UDP socket to the world's port
    (``connected``; else any UDP socket: QUIC's is not connected); agent id -> its local port."""
    deadline = time.monotonic() + timeout
    found: dict[str, int] = {}
    peer = rf"{re.escape(WORLD_ADDR)}:{PORT}" if connected else r"\S+"
    while time.monotonic() < deadline:
        for line in pair.run(pair.agents, ["ss", "-uanpH"]).stdout.splitlines():
            m = re.search(rf":(\d+)\s+{peer}\s.*pid=(\d+)", line)
            if m:
                argv = Path(f"/proc/{m.group(2)}/cmdline").read_bytes().split(b"\0")
                if b"--id" in argv:
                    found[argv[argv.index(b"--id") + 1].decode()] = int(m.group(1))
        if len(found) >= n:
            return found
        time.sleep(0.1)
    raise AssertionError(f"fewer than {n} UDP links to the world within {timeout} s: {found}")


def _udp_links_up(pair: Pair, n: int) -> None:
    _udp_links(pair, n)


def _packets(listing: str, counter: str | None = None, set_name: str | None = None) -> dict[int, int] | int:
    for item in json.loads(listing)["nftables"]:
        c = item.get("counter")
        if counter is not None and c and c.get("name") == counter:
            return int(c["packets"])
        st = item.get("set")
        if set_name is not None and st and st.get("name") == set_name:
            return {int(e["elem"]["val"]): int(e["elem"]["counter"]["packets"]) for e in st.get("elem", [])}
    raise AssertionError(f"no counter {counter} / set {set_name}")


LOSS = {"a": 10, "b": 30}  # [%] of the world's datagrams to each agent that nftables drops


def test_realtime_udp_loss_from_nftables_is_what_the_transport_counts(pair: Pair, tmp_path: Path) -> None:
    """The world's UDP datagrams to agent a are dropped at random with P = 10%, to agent b with
    30%, on the agents' host's input hook: each link's lost fraction (the inbox's sequence gaps
    over what was sent) must lie in the 99.9% binomial interval around the fraction nftables'
    counters say it dropped on the way to that receiver."""
    _skip(need_nft=True)
    table = "rstloss"
    match = f"ip saddr {WORLD_ADDR} udp sport {PORT}"
    pair.nft(  # counted from the start, per receiving port, like the links' totals
        pair.agents,
        table,
        f"table inet {table} {{\n set seen {{ type inet_service; flags dynamic; counter; }}\n"
        + "".join(f" counter dropped_{a} {{}}\n" for a in LOSS)
        + " chain input { type filter hook input priority 0; policy accept;\n"
        f"  {match} update @seen {{ udp dport }}\n }}\n}}\n",
    )
    args = ["t3", "--remote-agents", "a,b", "--mode", "realtime", "--speed", "2", "--duration", "24"]
    world, agents, _ = _start(pair, tmp_path, args)
    ports = _udp_links(pair, 2)
    time.sleep(1.0)  # the UDP sessions' handshakes are long done: lose only peer traffic from now on
    pair.nft(
        pair.agents,
        table,
        "".join(
            f"add rule inet {table} input {match} udp dport {ports[a]} "
            f"numgen random mod 100 < {p} counter name dropped_{a} drop\n"
            for a, p in LOSS.items()
        ),
    )
    assert _wait(world, 120, tmp_path / "world-side.log") == 0
    assert _wait(agents, 10, tmp_path / "agents-side.log") == 0
    listing = pair.nft_json(pair.agents, table)
    seen = _packets(listing, set_name="seen")
    assert isinstance(seen, dict)
    res = _result(tmp_path / "w")
    print()
    for me, peer in (("a", "b"), ("b", "a")):
        dropped = _packets(listing, counter=f"dropped_{me}")
        assert isinstance(dropped, int)
        p = dropped / seen[ports[me]]
        net = res["agents"][me]["net"]
        assert all(link["dst"].startswith("udp/") for link in net["transport"]["links"])
        lost = int(net["transport"]["lost"][peer])
        heard = sum(topic["received"] for topic in net["links"][peer].values())
        n = lost + heard
        lo, hi = binom.ppf(0.0005, n, p), binom.ppf(0.9995, n, p)
        print(
            f"  nft {LOSS[me]}% to {me}: {dropped}/{seen[ports[me]]} datagrams dropped ({p:.3f}); "
            f"link {peer}->{me}: lost {lost}/{n} ({lost / n:.3f}), 99.9% interval [{lo:g}, {hi:g}]"
        )
        assert n > 150
        assert lo <= lost <= hi, (me, peer, lost, n, p)
    _nothing_left(pair)


def _lease_config(tmp: Path, lease_ms: int) -> Path:
    """A Zenoh config with a short link lease: a silent peer is dropped after ``lease_ms``."""
    path = tmp / "lease.json5"
    path.write_text(json.dumps({"transport": {"link": {"tx": {"lease": lease_ms, "keep_alive": 4}}}}))
    return path


def test_link_down_for_5_s_marks_the_remote_agents_stalled_then_crashed_and_they_rejoin(
    pair: Pair, tmp_path: Path
) -> None:
    """Realtime t3 with both agents on the other host; the veth goes down for 5 s mid-run. With a
    2 s lease the world marks each stalled, then crashed; every agent is then down, and
    ``--rejoin-wait`` keeps the run going (robots stopped) instead of ending it. The supervisor
    starts the agents again, they reconnect when the link is back and rejoin; the run completes
    and nothing is left on either side."""
    lease = _lease_config(tmp_path, 2000)
    args = ["t3", "--remote-agents", "a,b", "--mode", "realtime", "--speed", "2", "--duration", "28"]
    args += ["--rejoin-wait", "30"]
    world, agents, cmd = _start(pair, tmp_path, [*args, "--zenoh-config", str(lease)])
    assert f"--zenoh-config {lease}" in " ".join(cmd)
    _udp_links_up(pair, 2)
    time.sleep(2.0)
    pair.link(up=False)
    time.sleep(5.0)
    pair.link(up=True)
    assert _wait(world, 120, tmp_path / "world-side.log") == 0
    assert _wait(agents, 15, tmp_path / "agents-side.log") == 0
    res = _result(tmp_path / "w")
    for aid in ("a", "b"):
        kinds = [e["event"] for e in res["events"] if e["agent"] == aid]
        assert kinds[:3] == ["stalled", "crashed", "rejoined"], res["events"]
        assert res["agents"][aid]["crashed_at"] is not None
        assert f"agent {aid} exited with status 1; starting it again" in (
            tmp_path / "agents-side.log"
        ).read_text()
    assert res["completed"] and set(res["agents"]) == {"a", "b"}
    _nothing_left(pair)


def test_agents_supervisor_ctrl_c_leaves_no_process(pair: Pair, tmp_path: Path) -> None:
    """SIGINT to ``rasteirinho agents`` while its agents wait for a world that is not there:
    exit 130, every agent gone."""
    log = tmp_path / "agents-side.log"
    cmd = [*PY, "agents", "--run", "r1", "--connect", f"tcp/{WORLD_ADDR}:{PORT}", "--ids", "a,b,c"]
    agents = pair.popen(pair.agents, [*cmd, "--out", str(tmp_path / "a")], log)
    deadline = time.monotonic() + 30
    while len(pair.pids_in(pair.agents)) < 4 and time.monotonic() < deadline:
        time.sleep(0.05)
    assert len(pair.pids_in(pair.agents)) == 4  # the supervisor and one process per agent
    time.sleep(0.5)
    agents.send_signal(2)
    assert _wait(agents, 10, log) == 130
    _nothing_left(pair)


def test_remote_agents_need_an_address_the_other_host_reaches(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from experiments.cli import main

    assert main(["run", "t3", "--remote-agents", "a", "--out", str(tmp_path)]) == 2
    assert "--remote-agents needs --listen-host ADDR" in capsys.readouterr().err
    assert (
        main(["run", "t3", "--remote-agents", "z", "--listen-host", WORLD_ADDR, "--out", str(tmp_path)]) == 2
    )
    assert "--remote-agents z: not agents of t3 (a, b)" in capsys.readouterr().err


ROGUE = """
import json, sys, threading, time
import zenoh
from comms import session
from comms.keys import Keys
run, access, n, endpoints = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4:]
k = Keys(run)
seen = {}
for ep in endpoints:
    z = session.open_client_session(ep, access=access, timeout=30.0)
    world = threading.Event()
    z.liveliness().declare_subscriber(k.alive("world", "main"), lambda s: world.set(), history=True)
    assert world.wait(30), "the world's token never came"
    for _ in range(n):
        z.put(k.cmd("b"), b"\\xc1")  # its own key: allowed, so the world counts it as malformed
        z.put(k.cmd("a"), b"\\xc1")  # agent a's key: Zenoh must refuse it
    time.sleep(0.3)
    seen[ep] = {
        "config_b": sum(1 for r in z.get(k.config("b"), timeout=5.0) if r.ok is not None),
        "config_a": sum(1 for r in z.get(k.config("a"), timeout=2.0) if r.ok is not None),
    }
    z.close()
print(json.dumps(seen))
"""

STRANGER = """
import sys
import zenoh
from comms import session
conf = session.make_config(mode="client", connect=[sys.argv[1]], connect_timeout=3.0)
session.overlay(conf, {"transport": {"link": {"tls": {"root_ca_certificate_base64": sys.argv[2]}}}})
try:
    zenoh.open(conf)
except zenoh.ZError:
    sys.exit(3)
"""

ROUTER_EP = "tls/127.0.0.1:7448"  # the agents' host's router, on its own loopback


def test_mtls_through_the_agents_hosts_router_refuses_another_agents_certificate(
    pair: Pair, reference: str, tmp_path: Path
) -> None:
    """``run --secure certs``: mutual TLS everywhere, the ACL by certificate common name. The
    agents reach the world through a router on their host, which enforces the per-agent rules;
    a process holding agent b's certificate may publish on b's keys (counted by the world as
    malformed) but not on a's, through the router or straight to the world; one with only the CA
    gets no session. The trajectory hash is the single-host run's."""
    wlog = tmp_path / "world-side.log"
    run = [*PY, "run", "t3", "--quiet", "--out", str(tmp_path / "w"), "--secure", "certs"]
    run += ["--listen-host", WORLD_ADDR, "--listen-port", str(PORT), "--remote-agents", "a,b"]
    world = pair.popen(pair.world, run, wlog)
    cmd = _agents_command(wlog, world)
    words = " ".join(cmd)
    world_ep = f"tls/{WORLD_ADDR}:{PORT}"
    assert f"--connect {world_ep}" in words
    creds = Path(cmd[cmd.index("--credentials") + 1])
    mine = tmp_path / "creds"  # what is copied to the agents' host: their own files and the router's
    mine.mkdir(mode=0o700)
    for name in ("agent-a.json", "agent-b.json", "router.json"):
        (mine / name).write_bytes((creds / name).read_bytes())
    router = pair.popen(
        pair.agents,
        [*PY, "router", "--listen", ROUTER_EP, "--connect", world_ep, "--access", str(mine / "router.json")],
        tmp_path / "router.log",
    )
    n = 20
    run_id, as_b = cmd[cmd.index("--run") + 1], str(mine / "agent-b.json")
    rogue = pair.run(pair.agents, [sys.executable, "-c", ROGUE, run_id, as_b, str(n), ROUTER_EP, world_ep])
    assert rogue.returncode == 0, rogue.stderr
    seen = json.loads(rogue.stdout)
    ca = json.loads((mine / "agent-a.json").read_text())["transport"]["link"]["tls"]
    stranger = pair.run(
        pair.agents, [sys.executable, "-c", STRANGER, ROUTER_EP, ca["root_ca_certificate_base64"]]
    )
    via_router = [*cmd, "--out", str(tmp_path / "a"), "--credentials", str(mine)]
    via_router[via_router.index("--connect") + 1] = ROUTER_EP
    agents = pair.popen(pair.agents, via_router, tmp_path / "agents-side.log")
    assert _wait(world, 120, wlog) == 0
    assert _wait(agents, 10, tmp_path / "agents-side.log") == 0
    res = _result(tmp_path / "w")
    print(f"\nmTLS via router: world refused {res['rejected']}; the rogue (as b) saw {seen}")
    assert seen == {ep: {"config_b": 1, "config_a": 0} for ep in (ROUTER_EP, world_ep)}
    assert res["rejected"] == {"malformed": 2 * n}  # b's own key, both ways; a's never arrived
    assert stranger.returncode == 3, stranger.stderr
    assert res["trajectory_sha256"] == reference and res["events"] == []
    assert not creds.exists()  # the world's credentials went with the run
    router.send_signal(2)
    assert _wait(router, 10, tmp_path / "router.log") == 0
    _nothing_left(pair)


def test_realtime_over_mtls_in_quic_datagrams_and_killing_the_supervisor_crashes_its_agents_at_once(
    pair: Pair, tmp_path: Path
) -> None:
    """``--secure certs --mode realtime``: the world listens on TLS and on QUIC on the same port;
    every agent's peer traffic goes over ``quic/...?rel=0``, best effort and encrypted. Then
    SIGKILL to ``rasteirinho agents`` mid-run: its agents die with it (parent-death signal), the
    kernel closes their links, and the world marks each crashed from its vanished token, before
    the hold limit could mark it stalled (the delay is printed, not asserted); with every agent
    crashed the run ends."""
    args = ["t3", "--remote-agents", "a,b", "--mode", "realtime", "--speed", "2", "--duration", "60"]
    world, agents, _ = _start(pair, tmp_path, [*args, "--secure", "certs"])
    _udp_links(pair, 2, connected=False)
    time.sleep(4.0)
    killed = time.time()
    agents.kill()
    assert _wait(world, 60, tmp_path / "world-side.log") == 0
    res = _result(tmp_path / "w")
    crashed = {e["agent"]: e["wall"] for e in res["events"] if e["event"] == "crashed"}
    print(f"\nsupervisor killed: crashed after { ({a: round(w - killed, 3) for a, w in crashed.items()}) } s")
    assert set(crashed) == {"a", "b"}
    assert [e for e in res["events"] if e["event"] == "stalled"] == []
    for me, peer in (("a", "b"), ("b", "a")):
        net = res["agents"][me]["net"]
        quic = {"dst": f"quic/{WORLD_ADDR}:{PORT}?rel=0", "reliability": "BestEffort"}
        assert net["transport"]["links"] == [quic]
        assert sum(topic["received"] for topic in net["links"][peer].values()) > 30
    _nothing_left(pair)


# --------------------------------------------------------------------------- no namespaces needed


def test_realtime_endpoints_keep_the_port_tls_going_to_quic_datagrams() -> None:
    from comms.session import as_udp

    assert as_udp("tcp/10.0.0.5:7447") == "udp/10.0.0.5:7447"
    assert as_udp("tls/world.lab:7447") == "quic/world.lab:7447?rel=0"
    with pytest.raises(ValueError, match="tcp/HOST:PORT or tls/HOST:PORT"):
        as_udp("ws/10.0.0.5:7447")


def test_certificate_acl_names_subjects_by_common_name_and_trusts_only_whom_it_is_told() -> None:
    from comms import tls
    from comms.keys import Keys
    from comms.session import access_control

    users = access_control(Keys("r1"), ["a"])
    assert {"id": "agent-a", "usernames": ["agent-a"]} in users["subjects"]
    acls = tls.run_acls("r1", ["a", "b"])
    world, router = acls[tls.WORLD_CN], acls[tls.ROUTER_CN]
    assert {"id": "agent-b", "cert_common_names": ["agent-b"]} in world["subjects"]
    assert {"id": "trusted-router", "cert_common_names": ["router"]} in world["subjects"]
    assert {"id": "trusted-world", "cert_common_names": ["world"]} in router["subjects"]
    assert not any(s["id"].startswith("trusted-") for s in users["subjects"])
    assert world["default_permission"] == router["default_permission"] == "deny"


def test_issued_certificates_chain_to_their_ca_and_name_their_process(tmp_path: Path) -> None:
    from cryptography import x509
    from cryptography.x509.oid import NameOID

    from comms import tls

    files = tls.write_certificates(tmp_path / "c", [WORLD_ADDR], ["a"])
    assert oct((tmp_path / "c").stat().st_mode & 0o777) == "0o700"
    assert {p.name for p in (tmp_path / "c").iterdir()} == {
        "ca.pem", "world.json", "agent-a.json", "viewer.json", "router.json",
    }  # fmt: skip
    ca = x509.load_pem_x509_certificate(files.ca.read_bytes())
    world = json.loads(files.overlays["world"].read_text())["transport"]["link"]["tls"]
    agent = json.loads(files.overlays["agent-a"].read_text())["transport"]["link"]["tls"]
    assert world["enable_mtls"] is agent["enable_mtls"] is True  # both sides, or no session
    assert "listen_certificate_base64" in world and "listen_certificate_base64" not in agent
    import base64

    cert = x509.load_pem_x509_certificate(base64.b64decode(world["listen_certificate_base64"]))
    cert.verify_directly_issued_by(ca)
    assert cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value == "world"
    san = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert [str(ip) for ip in san.get_values_for_type(x509.IPAddress)] == [WORLD_ADDR]
    mine = x509.load_pem_x509_certificate(base64.b64decode(agent["connect_certificate_base64"]))
    mine.verify_directly_issued_by(ca)
    assert mine.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value == "agent-a"


def test_agents_supervisor_refuses_what_cannot_start_with_one_line(tmp_path: Path) -> None:
    from experiments.launcher import remote_command
    from experiments.remote import AgentsRequest, check

    def req(ids: tuple[str, ...], creds: Path | None = None) -> AgentsRequest:
        return AgentsRequest("r1", "tcp/10.0.0.5:7447", ids, tmp_path, credentials=creds)

    assert check(req(("a", "b"))) is None
    assert check(req(())) == "--ids names no agent"
    assert check(req(("a", "a"))) == "--ids a,a: an agent is named twice"
    (tmp_path / "agent-a.json").write_text("{}")
    assert check(req(("a",), tmp_path)) is None
    assert f"no {tmp_path / 'agent-b.json'}" in str(check(req(("a", "b"), tmp_path)))
    assert remote_command("r1", "tcp/10.0.0.5:7447", ["a", "b"]) == (
        "rasteirinho agents --run r1 --connect tcp/10.0.0.5:7447 --ids a,b"
    )


def test_tls_helper_writes_a_run_s_files_with_the_world_and_router_acls(tmp_path: Path) -> None:
    from comms import tls

    assert (
        tls.main([str(tmp_path / "c"), "--hosts", "world.lab,10.0.0.5", "--ids", "a,b", "--run", "lab1"]) == 0
    )
    world = json.loads((tmp_path / "c" / "world.json").read_text())
    router = json.loads((tmp_path / "c" / "router.json").read_text())
    agent = json.loads((tmp_path / "c" / "agent-a.json").read_text())
    assert world["access_control"] == tls.run_acls("lab1", ["a", "b"])[tls.WORLD_CN]
    assert router["access_control"] == tls.run_acls("lab1", ["a", "b"])[tls.ROUTER_CN]
    assert "access_control" not in agent
    assert oct((tmp_path / "c" / "agent-a.json").stat().st_mode & 0o777) == "0o600"
