"""The baseline planners of the sources (apf, dwa, vfh+, vfh+d, orca, mpc) in the same harness.

Contract (shape, finite, deterministic, unknown parameters refused), the pieces the papers state
(VFH+D's eq. (2) and decay, ORCA's peer extrapolation, the velocity adapter and its stop), and the
closed loops asked of every baseline: each reaches the goal and stops in an empty room and reaches it in
t1, ORCA keeps two head-on agents more than 2r apart, VFH+ passes a gap VFF cannot. Each over a
family of perturbed starts through ``experiments.local.run_local`` (the same Sim and pipelines as
the processes) and one member over real processes whose trajectory hash must equal the in-process
one.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from support import local_results, rasteirinho

from agents.control import ControllerParams, aicardi, lookahead_target
from agents.planning import KnownMap, PlannerView, make_planner, planner_names
from agents.planning.velocity import from_unicycle, from_world_velocity, towards
from world.maps import lab

NEW = ("apf", "dwa", "vfh+", "vfh+d", "orca", "mpc")
LAB = KnownMap.from_dict(lab().known())
RADIUS = 0.2  # the scenarios' robot radius [m]

ROOM = """name = "{name}"
description = "baseline test"
seed = 1
duration = {duration}

[perturb]
position = 0.15
heading = 8.0

[world]
map = "empty"
size = [8.0, 4.0]
{extra}
[agent_defaults]
planner = {{ name = "{planner}" }}
"""
SHORT = """
[[agents]]
id = "a"
start = [1.0, 1.0, 0.0]
goal = [3.5, 2.0]
"""  # 2.7 m: about 20 s of simulated time
HEAD_ON = """
[[agents]]
id = "a"
start = [1.0, 2.0, 0.0]
goal = [7.0, 2.0]

[[agents]]
id = "b"
start = [7.0, 2.02, 3.14159]
goal = [1.0, 2.02]
"""
GAP = """
[[obstacles]]
shape = "box"
center = [4.0, 0.775]
size = [0.2, 1.55]
mapped = true

[[obstacles]]
shape = "box"
center = [4.0, 3.225]
size = [0.2, 1.55]
mapped = true
"""  # a wall across the room at x = 4 with a 0.9 m gap at y = 2 [m]
GAP_AGENT = """
[[agents]]
id = "a"
start = [1.0, 2.0, 0.0]
goal = [7.0, 2.0]
"""


def room(tmp: Path, planner: str, agents: str, extra: str = "", duration: float = 120.0) -> Path:
    f = tmp / f"{planner}.toml"
    f.write_text(ROOM.format(name="room", duration=duration, extra=extra, planner=planner) + agents)
    return f


def rich_view(memory: object = None) -> PlannerView:
    rng = np.random.default_rng(3)
    scan = np.column_stack([rng.uniform(9.5, 10.5, 50), rng.uniform(4.8, 5.4, 50)])
    agents = np.array([[10.2, 3.8, 0.2], [7.9, 3.7, 0.2]])
    vel = np.array([[-0.1, 0.0, -0.5], [0.0, 0.1, -3.0]])
    return PlannerView(
        LAB, (9.0, 4.5), 0.3, (1.5, 9.9), np.array([[9.6, 5.2]]), agents, memory, 0.0, vel, scan
    )  # type: ignore[arg-type]


# --- contract ---------------------------------------------------------------------------------


def test_registry_holds_the_baselines_so_the_registry_contract_covers_them() -> None:
    assert set(NEW) <= set(planner_names())


@pytest.mark.parametrize("name", NEW)
def test_contract_shape_finite_deterministic(name: str) -> None:
    a, b = make_planner({"name": name}), make_planner({"name": name})
    first = a.plan(rich_view())
    assert len(first.force) == 2 and all(math.isfinite(v) for v in (*first.force, *first.subgoal))
    assert math.hypot(*first.force) > 0
    again = b.plan(rich_view())
    assert again == first  # same input, same plan (memory included)
    nxt = a.plan(rich_view(first.memory))  # memory fed back: still finite, still deterministic
    assert all(math.isfinite(v) for v in nxt.force) and b.plan(rich_view(first.memory)) == nxt


@pytest.mark.parametrize("name", NEW)
def test_contract_unknown_and_bad_parameters_refused(name: str) -> None:
    with pytest.raises(ValueError, match="unknown parameter 'no_such_option'"):
        make_planner({"name": name, "no_such_option": 1.0})
    with pytest.raises(ValueError):
        make_planner({"name": name, "radius": "big"})


# --- pieces the sources state -----------------------------------------------------------------


def test_velocity_adapter_rules() -> None:
    plan = from_world_velocity((0.0, 0.1), (1.0, 1.0), 0.0)
    assert plan.force == pytest.approx((0.0, 1.0)) and plan.subgoal == pytest.approx((1.0, 2.0))
    arc = from_unicycle(0.15, 0.5, (0.0, 0.0), 0.0, turn_time=1.0)
    assert math.atan2(arc.force[1], arc.force[0]) == pytest.approx(0.5)  # heading after turn_time
    # a zero speed (or one under stop_speed) is a stop: the force is perpendicular to the heading,
    # on the side named
    heading = 0.3
    for stop, side in (
        (from_world_velocity((0.0, 0.0), (1.0, 1.0), heading, fallback_side=-1.0), -1),
        (from_world_velocity((-0.01, 0.06), (1.0, 1.0), heading, stop_speed=0.075), 1),  # its side
        (from_unicycle(0.0, -1.0, (0.0, 0.0), heading, 1.0), -1),
        (from_unicycle(0.07, 0.0, (0.0, 0.0), heading, 1.0, stop_speed=0.075, fallback_side=2.0), 1),
        (towards((1.0, 1.0), (1.0, 1.0), heading, speed=0.0, side=-0.2), -1),
        (towards((1.02, 1.0), (1.0, 1.0), heading, speed=0.02, stop_speed=0.075, side=-0.2), -1),
    ):
        angle = math.remainder(math.atan2(stop.force[1], stop.force[0]) - heading, 2 * math.pi)
        assert angle == pytest.approx(side * math.pi / 2)
    assert towards((1.02, 1.0), (1.0, 1.0), heading, speed=0.02).force == pytest.approx((1.0, 0.0))  # off


def test_a_stop_makes_the_controller_turn_in_place_without_driving() -> None:
    """The adapter's stop, through the agent's own look-ahead and Aicardi controller: v = 0, |ω| > 0."""
    pose = (1.0, 1.0, 0.3)
    stop = from_world_velocity((0.0, 0.0), pose[:2], pose[2], fallback_side=1.0)
    params = ControllerParams()
    out = aicardi(pose, lookahead_target(pose, (7.0, 1.0, None), stop.force, params.e_l), params)
    assert abs(out.v) < 1e-12 and out.w == pytest.approx(params.w_max)
    go = from_world_velocity((0.15, 0.0), pose[:2], pose[2])
    moving = aicardi(pose, lookahead_target(pose, (7.0, 1.0, None), go.force, params.e_l), params)
    assert moving.v > 0.1


def test_vfh_plus_d_magnitude_is_the_papers_statements() -> None:
    p = make_planner({"name": "vfh+d"})
    c = np.ones(4)
    m = p.magnitudes(c, np.array([0.0, 1.5, 3.0, 4.0]) * RADIUS, 1.0)  # type: ignore[attr-defined]
    assert m[0] == 1.0 and m[1] > 0.75 and m[2] < 0.15 and m[3] < 0.01  # "almost max" / "negligible"


def test_vfh_plus_d_decays_the_window_and_guard_band_only() -> None:
    p = make_planner({"name": "vfh+d"})
    grid = np.full(LAB.shape, 10, np.uint8)
    v = PlannerView(
        LAB, (9.0, 4.5), 0.0, (1.5, 9.9), np.zeros((0, 2)), np.zeros((0, 3)), {"decay_t": 0.0}, 1.0
    )
    p.fade(grid, v)  # type: ignore[attr-defined]
    jc, ic = int((9.0 - LAB.origin[0]) / LAB.cell), int((4.5 - LAB.origin[1]) / LAB.cell)
    assert grid[ic, jc] == 5  # 1 s at R_d = 5 Hz, d = 1
    reach = 33 // 2 + 3
    assert grid[ic, jc + reach] == 5 and grid[ic, jc + reach + 1] == 10


def test_vfh_plus_counts_camera_cells_and_remembers_them() -> None:
    p = make_planner({"name": "vfh+"})
    plan = p.plan(rich_view())
    counts = np.frombuffer(plan.memory["counts"], np.uint8)  # type: ignore[index]
    assert counts.max() == 1 and counts.sum() > 10
    plan2 = p.plan(rich_view(plan.memory))
    assert np.frombuffer(plan2.memory["counts"], np.uint8).max() == 2  # type: ignore[index]


def test_orca_extrapolates_stale_peers_at_most_the_ttl() -> None:
    o = make_planner({"name": "orca", "peer_ttl": 2.0})
    v = rich_view()
    peers = o.peers(v)  # type: ignore[attr-defined]
    assert peers[0, 0] == pytest.approx(10.2 - 0.1 * 0.5)  # 0.5 s old
    assert peers[1, 1] == pytest.approx(3.7 + 0.1 * 2.0)  # 3 s old: capped at 2 s


# --- closed loops -----------------------------------------------------------------------------
# Each claim: a family of FAMILY perturbed starts in-process (``tests.support.local_results``: the
# same Sim and pipelines as the processes) and one member over real processes (world and agents
# as OS processes over Zenoh), whose trajectory hash must equal the in-process member's.

FAMILY = range(10)  # seeds of a test family


def family(path: Path, seeds: range = FAMILY) -> list[dict[str, Any]]:
    return local_results(str(path), (), seeds)


def stopped_at_goal(res: dict[str, Any], aid: str, duration: float) -> bool:
    """Arrived without collision, declared itself done there, and the run ended before its limit."""
    a = res["agents"][aid]
    return bool(a["arrived"] and a["collisions"] == 0 and not a["false_done"] and res["sim_time"] < duration)


@pytest.mark.parametrize("name", NEW)
def test_every_baseline_reaches_the_goal_in_an_empty_room_and_stops(name: str, tmp_path: Path) -> None:
    runs = family(room(tmp_path, name, SHORT, duration=60.0))
    assert [stopped_at_goal(r, "a", 60.0) for r in runs] == [True] * len(FAMILY)


@pytest.mark.parametrize("name", NEW)
def test_every_baseline_reaches_the_goal_in_an_empty_room_over_real_processes(
    name: str, tmp_path: Path
) -> None:
    f = room(tmp_path, name, SHORT, duration=60.0)
    (local,) = family(f, range(1))
    run = rasteirinho("run", str(f), "--seed", "0", "--quiet", out=tmp_path / "out", timeout=400.0)
    assert run.status == 0, run.stderr
    assert run.result is not None and stopped_at_goal(run.result, "a", 60.0)
    assert run.result["trajectory_sha256"] == local["trajectory_sha256"]


# mpc costs about 10 s of CPU per t1 member (one IPOPT solve per tick for ~1000 ticks): its t1 claim
# is one member here; the families of docs/compare hold its rates.
@pytest.mark.parametrize("name", NEW)
def test_every_baseline_reaches_the_goal_in_t1(name: str) -> None:
    runs = local_results(
        "t1", [f'agent_defaults.planner={{name="{name}"}}'], range(1) if name == "mpc" else FAMILY
    )
    for r in runs:
        a = r["agents"]["a"]
        assert a["arrived"] and a["collisions"] == 0, r["seed"]


def test_orca_keeps_two_head_on_agents_apart(tmp_path: Path) -> None:
    for r in family(room(tmp_path, "orca", HEAD_ON)):
        for a in r["agents"].values():
            assert a["arrived"] and a["collisions"] == 0
            assert a["min_agent_distance"] > 2 * RADIUS


def test_orca_head_on_over_real_processes_matches_the_in_process_run(tmp_path: Path) -> None:
    f = room(tmp_path, "orca", HEAD_ON)
    (local,) = family(f, range(1))
    run = rasteirinho("run", str(f), "--seed", "0", "--quiet", out=tmp_path / "out", timeout=400.0)
    assert run.status == 0, run.stderr
    assert run.result is not None
    assert run.result["trajectory_sha256"] == local["trajectory_sha256"]
    for a in run.result["agents"].values():
        assert a["min_agent_distance"] > 2 * RADIUS


def test_vfh_plus_passes_a_gap_vff_cannot(tmp_path: Path) -> None:
    vfh = family(room(tmp_path, "vfh+", GAP_AGENT, GAP, 150.0))
    vff = family(room(tmp_path, "vff", GAP_AGENT, GAP, 150.0))
    for a in (r["agents"]["a"] for r in vfh):
        assert a["arrived"] and a["collisions"] == 0
    for a in (r["agents"]["a"] for r in vff):
        assert not a["arrived"] and a["final_pose"][0] < 4.0  # VFF never got through the wall at x = 4


def test_vfh_plus_gap_over_real_processes_matches_the_in_process_run(tmp_path: Path) -> None:
    f = room(tmp_path, "vfh+", GAP_AGENT, GAP, 150.0)
    (local,) = family(f, range(1))
    run = rasteirinho("run", str(f), "--seed", "0", "--quiet", out=tmp_path / "out", timeout=400.0)
    assert run.status == 0, run.stderr
    assert run.result is not None and run.result["agents"]["a"]["arrived"]
    assert run.result["trajectory_sha256"] == local["trajectory_sha256"]
