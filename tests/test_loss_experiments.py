"""The lossy network as an experiment: each claim a rate over a family of perturbed starts,
against its control, with a test. Families run in-process (the local runner's trajectory hash
equals the processes', checked here for one member per claim); the full 30-member families are
committed under docs/sweeps/."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from scipy.stats import norm
from support import local_results, rasteirinho

from experiments.local import run_local
from experiments.stats import fisher, mann_whitney
from world.scenario import load_scenario

SEEDS = range(10)


def _family(name: str, sets: Sequence[str], seeds: Sequence[int] = SEEDS) -> list[dict[str, Any]]:
    return local_results(name, sets, seeds)


def _count(runs: Sequence[dict[str, Any]], hit: Any) -> int:
    return sum(1 for r in runs if hit(r))


def _b_collided(r: dict[str, Any]) -> bool:
    return r["agents"]["b"]["collisions"] > 0


def _deadlocked(r: dict[str, Any]) -> bool:
    return any(m["stalled"] for m in r["agents"].values())


def test_observed_loss_matches_the_configured_loss(tmp_path: Path) -> None:
    p = 0.3
    r = rasteirinho(
        "run", "t3", "--quiet", "--set", f"comms.pose.loss={p}", "--set", "duration=150", out=tmp_path
    )
    assert r.status == 0, r.stderr
    for me, peer in (("a", "b"), ("b", "a")):
        link = r.result["agents"][me]["net"]["links"][peer]["pose"]
        n, delivered = link["received"], link["delivered"]
        assert n > 300
        half = norm.ppf(0.995) * math.sqrt(p * (1 - p) / n)  # binomial 99% interval
        assert abs((1 - delivered / n) - p) <= half, (link, half)


def test_total_loss_crashes_nothing_and_the_map_is_still_avoided(tmp_path: Path) -> None:
    lose_all = ("--set", "comms.pose.loss=1.0", "--set", "comms.obstacle.loss=1.0")
    r = rasteirinho("run", "t4", "--quiet", *lose_all, out=tmp_path)
    assert r.status == 0, r.stderr
    assert r.result["completed"]
    for m in r.result["agents"].values():
        assert m["net"]["dropped"] == m["net"]["received"] > 0  # everything heard, nothing delivered
        assert m["min_clearance"] > 0.0  # never touched a wall or the work cell


def test_the_obstacle_message_decides_whether_b_hits_the_box() -> None:
    """t8: B's path runs through a box only A can see. Without A's messages B hits it in most
    starts; with them B goes round it, with a clearance at least 0.15 m larger."""
    told = _family("t8", [])
    blind = _family("t8", ["comms.obstacle.loss=1.0"])
    hits_told, hits_blind = _count(told, _b_collided), _count(blind, _b_collided)
    assert hits_blind >= 7 and hits_told <= 1, (hits_told, hits_blind)
    assert fisher(hits_told, len(told), hits_blind, len(blind)).p < 0.01
    clearance = [[r["agents"]["b"]["min_clearance"] for r in runs] for runs in (blind, told)]
    gain = mann_whitney(*clearance)
    assert gain.effect >= 0.15 and gain.significant, gain
    for r in told:  # the message costs A nothing: both arrive
        assert all(m["arrived"] for m in r["agents"].values())


def test_a_shares_the_face_it_saw_not_one_point_and_real_processes_agree(tmp_path: Path) -> None:
    """One member over real processes: the same trajectory as in-process, B avoids the box, and
    what B received from A is the box's face (several points per message)."""
    r = rasteirinho("run", "t8", "--quiet", "--seed", "3", out=tmp_path)
    assert r.status == 0, r.stderr
    local = run_local(load_scenario("t8", ["seed=3"])).result
    assert r.result["trajectory_sha256"] == local["trajectory_sha256"]
    b = r.result["agents"]["b"]
    assert b["collisions"] == 0 and b["min_clearance"] > 0.15
    assert b["net"]["links"]["a"]["obstacle"]["delivered"] > 10
    single = _family("t8", ["agents.0.sensor.share_points=1"], seeds=[3])[0]
    assert single["trajectory_sha256"] != local["trajectory_sha256"]  # the face is what B acted on


def test_with_the_narrow_view_a_short_memory_loses_the_obstacle_before_b_arrives() -> None:
    """The dissertation's narrow-view effect, measured: A's 57° camera loses the box as A passes
    it, so if B keeps a shared obstacle only as long as its own held point (1 s), the warning is
    gone before B gets there; a 360° camera on A (the control) keeps it alive."""
    short = _family("t8", ["agent_defaults.sensor.shared_hold=1"])
    wide = _family("t8", ["agent_defaults.sensor.shared_hold=1", "agents.0.sensor.fov_deg=360"])
    lost, kept = _count(short, _b_collided), _count(wide, _b_collided)
    assert lost >= 7 and kept <= 1, (lost, kept)
    assert fisher(kept, len(wide), lost, len(short)).p < 0.01


def test_head_on_pose_sharing_never_deadlocks_with_the_right_hand_rule() -> None:
    """t8-pose, robots head-on in the lab corridor: with the tie-break, 0 deadlocks in every
    start at every loss level; the control (plain repulsion) does deadlock, so the test can see one."""
    for loss in (0.0, 0.5, 0.9):
        runs = _family("t8-pose", [f"comms.pose.loss={loss}"])
        assert _count(runs, _deadlocked) == 0, loss
        agents = [m for r in runs for m in r["agents"].values()]
        assert all(m["arrived"] and not m["collisions"] for m in agents), loss
    plain = _family("t8-pose", ['agent_defaults.planner.agent_tiebreak="none"'])
    assert _count(plain, _deadlocked) >= 1


def test_bursts_hurt_more_than_independent_loss_at_the_same_mean() -> None:
    """t8 at a stationary mean obstacle loss of 0.9: 10 s outages (Gilbert-Elliott) swallow A's
    whole warning far more often than independent (Bernoulli) loss does. The direction is asserted
    on 10 members; its significance needs the committed 30 (docs/sweeps/t8-bursts, Fisher p < 1e-4)."""
    bernoulli = _family("t8", ["comms.obstacle={loss=0.9,rate=10.0}"])
    bursts = _family("t8", ['comms.obstacle={model="gilbert-elliott",p=0.09,r=0.01,h=0.0,k=1.0,rate=10.0}'])
    assert _count(bursts, _b_collided) >= _count(bernoulli, _b_collided) + 4


def test_pose_messages_keep_robots_apart_where_cameras_cannot_see_in_time() -> None:
    """cross: robots meeting at right angles, outside each other's 57° view. Losing every pose
    brings them much closer (and in the committed 30-member sweep into a few collisions)."""
    shared = _family("cross", [])
    lost = _family("cross", ["comms.pose.loss=1.0"])
    def closest(runs: Sequence[dict[str, Any]]) -> list[float]:
        return [min(m["min_agent_distance"] for m in r["agents"].values()) for r in runs]

    test = mann_whitney(closest(shared), closest(lost))
    assert test.significant and test.effect < -0.5, test
    assert _count(shared, lambda r: r["collisions"] > 0) == 0
