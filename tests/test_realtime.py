"""The free-running realtime mode: real processes on the wall clock, peer messages best
effort over Zenoh's UDP transport, the injected loss model on top; and the inbox's gap count
that shows what the transport itself lost."""

from __future__ import annotations

import math
from pathlib import Path

from scipy.stats import norm
from support import Payload, Sample, rasteirinho

from agents.inbox import SEQ_SLACK, Inbox
from comms import messages
from comms.keys import Keys
from world.guard import CommandGuard, Limits

SPEED = "4"  # sim seconds per wall second: free-running still, a short test


def _udp_best_effort(agent: dict) -> list[dict]:
    links = agent["net"]["transport"]["links"]
    assert links, "the agent reported no peer-traffic link"
    return [link for link in links if link["dst"].startswith("udp/") and link["reliability"] == "BestEffort"]


def test_realtime_t3_both_arrive_with_peer_traffic_over_udp_best_effort(tmp_path: Path) -> None:
    r = rasteirinho("run", "t3", "--quiet", "--mode", "realtime", "--speed", SPEED, out=tmp_path)
    assert r.status == 0, r.stderr
    res = r.result
    assert res["mode"] == "realtime" and res["completed"]
    assert res["collisions"] == 0
    for me, peer in (("a", "b"), ("b", "a")):
        agent = res["agents"][me]
        assert agent["arrived"], agent
        assert _udp_best_effort(agent) == agent["net"]["transport"]["links"]  # every link: UDP
        heard = agent["net"]["links"][peer]["pose"]["received"]
        lost = agent["net"]["transport"]["lost"][peer]
        sent = res["agents"][peer]["net"]["sent"]
        assert heard > 100 and heard + lost <= sent  # the ledger saw the peer's poses arrive
    print(
        f"\nrealtime t3: late commands {res['late_commands']}, overruns {res['overruns']}, "
        f"lost in transport {[res['agents'][a]['net']['transport']['lost'] for a in 'ab']}"
    )


def test_realtime_applies_the_injected_loss_on_top(tmp_path: Path) -> None:
    p = 0.5
    r = rasteirinho(
        "run", "t3", "--quiet", "--mode", "realtime", "--speed", SPEED,
        "--set", f"comms.pose.loss={p}", "--duration", "30", out=tmp_path,
    )  # fmt: skip
    assert r.status == 0, r.stderr
    for me, peer in (("a", "b"), ("b", "a")):
        agent = r.result["agents"][me]
        assert _udp_best_effort(agent)
        link = agent["net"]["links"][peer]["pose"]
        n, delivered = link["received"], link["delivered"]
        assert n > 200
        half = norm.ppf(0.995) * math.sqrt(p * (1 - p) / n)  # binomial 99% interval
        assert abs((1 - delivered / n) - p) <= half, (link, half)


def test_realtime_refuses_max_speed_with_one_clear_line(tmp_path: Path) -> None:
    r = rasteirinho("run", "t3", "--mode", "realtime", "--speed", "max", out=tmp_path)
    assert r.status == 2
    assert r.stderr.strip().splitlines() == [
        "rasteirinho: --mode realtime runs on the wall clock: give --speed a factor (default 1)"
    ]
    assert r.result is None


# ------------------------------------------------------------------------------- the inbox's gaps


def _pose(sender: str, seq: int) -> Sample:
    msg = messages.Pose(
        sender=sender, seq=seq, t=0.1 * seq, x=1.0, y=2.0, theta=0.0, v=0.1, w=0.0, radius=0.2
    )
    return Sample(Keys("r1").net("pose", sender), Payload(messages.encode(msg)))


def test_inbox_counts_sequences_never_heard_as_gaps_and_drains_in_order() -> None:
    inbox = Inbox("a", ("b", "c"))
    inbox.start({"b": -1, "c": -1})
    for seq in (0, 1, 3, 4, 7):  # 2, 5 and 6 lost on the way
        inbox.on_sample(_pose("b", seq))
    inbox.on_sample(_pose("c", 0))
    assert inbox.heard() == {"b": 7, "c": 0}
    drained = inbox.drain(inbox.heard())
    assert [(s, m.seq) for s, _, m in drained] == [("b", 0), ("b", 1), ("b", 3), ("b", 4), ("b", 7), ("c", 0)]
    assert inbox.gaps() == {"b": 3, "c": 0}
    inbox.on_sample(_pose("b", 5))  # late: already given up on
    assert inbox.rejected == {"stale-seq": 1}
    inbox.on_sample(_pose("b", 8))
    assert [m.seq for _, _, m in inbox.drain(inbox.heard())] == [8]
    assert inbox.gaps() == {"b": 3, "c": 0}  # nothing new missing


def test_inbox_hears_a_peer_again_after_a_burst_longer_than_the_sequence_slack() -> None:
    """Realtime: the world's watermarks (over TCP) move the bound for far-ahead sequences, so a
    burst lost on UDP costs those messages, counted, and not every later one."""
    inbox = Inbox("a", ("b",))
    inbox.start({"b": -1})
    for seq in range(5):
        inbox.on_sample(_pose("b", seq))
    assert len(inbox.drain(inbox.heard())) == 5
    burst = 3 * SEQ_SLACK  # 5 .. 5 + burst - 1 lost on the way
    first = 5 + burst
    inbox.on_sample(_pose("b", first))
    assert inbox.rejected == {"seq-jump": 1}  # without the world's word, far ahead is forged
    inbox.bound({"b": first - 1})  # the world has seen b publish up to there
    for seq in range(first, first + 10):
        inbox.on_sample(_pose("b", seq))
    assert [m.seq for _, _, m in inbox.drain(inbox.heard())] == list(range(first, first + 10))
    assert inbox.gaps() == {"b": burst}


def _command(transport: object) -> messages.Stats:
    return messages.Stats(tick=3, final=False, sent=4, received=4, dropped=0, links={}, transport=transport)


def test_world_refuses_a_transport_report_that_is_not_a_realtime_agents() -> None:
    ids, lim, bounds = ("a", "b"), {"a": Limits(1.0, 1.0), "b": Limits(1.0, 1.0)}, (0.0, 0.0, 10.0, 10.0)
    lockstep, realtime = CommandGuard(ids, lim, bounds), CommandGuard(ids, lim, bounds, realtime=True)
    good = {"links": [{"dst": "udp/127.0.0.1:7447", "reliability": "BestEffort"}], "lost": {"b": 2}}
    assert lockstep.check_stats("a", _command(None)) is None
    assert realtime.check_stats("a", _command(good)) is None
    assert lockstep.check_stats("a", _command(good)) == "bad-transport"  # lockstep agents report none
    forged = [
        {"links": [], "lost": {"b": b"\0"}},  # bytes would break result.json
        {"links": [], "lost": {"a": 1}},  # itself is no peer
        {"links": [], "lost": {"b": -1}},
        {"links": [{"dst": "x" * 129, "reliability": "BestEffort"}], "lost": {}},
        {"links": [{"dst": "udp/x"}] * 5, "lost": {}},
        {"links": [], "lost": {}, "pad": "x" * 1000},
        ["links"],
    ]
    assert [realtime.check_stats("a", _command(t)) for t in forged] == ["bad-transport"] * len(forged)
