"""The dissertation's simulations (PAPER.md S1-S5, Figures 7-15) as real runs of the built-in
scenarios: one world and one process per agent over Zenoh.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from support import rasteirinho

from experiments.local import run_local
from world.maps import Polygon, lab
from world.scenario import load_scenario


def _real(tmp_path: Path, name: str, *overrides: str) -> dict:
    args = ["run", name, "--quiet"]
    for o in overrides:
        args += ["--set", o]
    r = rasteirinho(*args, out=tmp_path / name)
    assert r.status == 0, r.stderr
    return r.result


STALL_WINDOW = 30.0  # [s] the stall: displacement over the last 30 s of simulated time ...
STALL_DISPLACEMENT = 0.3  # [m] ... below 0.3 m


def _protuberance_distance(x: float, y: float) -> float:
    """Distance [m] from a point to the lab's protuberance (an axis-aligned box)."""
    (prot,) = [s for s in lab().shapes if s.name == "cell-protuberance"]
    assert isinstance(prot, Polygon)
    xs, ys = zip(*prot.points, strict=True)
    return math.hypot(max(min(xs) - x, 0.0, x - max(xs)), max(min(ys) - y, 0.0, y - max(ys)))


def _displacement_over_last(result: dict, window: float) -> float:
    """How far [m] agent a's true position moved over the last ``window`` seconds of the real
    run. result.json keeps only the final pose, so the pose ``window`` earlier comes from the
    in-process replay (experiments.local), which is the same run: its trajectory hash must equal
    the real run's."""
    replay = run_local(load_scenario(result["scenario"], [f"seed={result['seed']}"]))
    assert replay.result["trajectory_sha256"] == result["trajectory_sha256"]
    track = replay.trajectories["a"]  # true pose at the start of each tick
    assert len(track) == result["ticks"]
    back = round(window / result["config"]["world"]["dt"])
    x0, y0, _ = track[len(track) - back]
    x1, y1, _ = result["agents"]["a"]["final_pose"]
    return math.hypot(x1 - x0, y1 - y0)


def test_s1_classic_vff_stalls_at_the_protuberance_and_centre_of_mass_passes(tmp_path: Path) -> None:
    """The issue's S1: with classic VFF the agent does not arrive, it stalls (moves less than
    0.3 m over the last 30 s) near the protuberance of the central cell, without collision; the
    same start and goal with centre-of-mass VFF arrive without collision.

    The stall is the concave corner where the protuberance's danger zone (d_max = 2.7 m) meets
    the cell's, right of the protuberance: the goal (behind the cell's left end) pulls up-left,
    the cell pushes down and the protuberance down-right. The goal sits where centre-of-mass VFF
    can still reach it around the cell's left end, which leaves classic VFF's trap only a few
    degrees of margin: the start is aimed so the robot enters the corner (a start a few
    centimetres off may instead creep down the protuberance's side and escape, see
    s1-vff-minimum.toml)."""
    s1 = _real(tmp_path, "s1-vff-minimum")
    classic = s1["agents"]["a"]
    x, y, _ = classic["final_pose"]
    moved = _displacement_over_last(s1, STALL_WINDOW)
    near = _protuberance_distance(x, y)
    passes = _real(tmp_path, "s3-com-passes")["agents"]["a"]
    print(
        f"s1: vff stalled at ({x:.2f}, {y:.2f}), {near:.2f} m from the protuberance, moved {moved:.3f} m "
        f"over the last {STALL_WINDOW:.0f} s of {s1['sim_time']:.0f} s; "
        f"vff-com arrived at {passes['time_to_goal']:.1f} s"
    )
    assert not classic["arrived"] and classic["time_to_goal"] is None
    assert s1["sim_time"] == pytest.approx(s1["config"]["duration"])  # ran to the end, not stopped
    assert moved < STALL_DISPLACEMENT
    assert classic["collisions"] == 0 and s1["collisions"] == 0 and classic["min_clearance"] > 0
    assert near < 2.8  # on the edge of the protuberance's 2.7 m danger zone
    assert passes["arrived"] and passes["collisions"] == 0 and passes["min_clearance"] > 0


def test_aligned_case_auxiliary_point_is_faster_on_a_longer_path(tmp_path: Path) -> None:
    com = _real(tmp_path, "s3-com-aligned")["agents"]["a"]
    aux = _real(tmp_path, "s4-com-aux-aligned")["agents"]["a"]
    s = load_scenario("s4-com-aux-aligned").agents[0]
    straight = math.dist(s.start[:2], s.goal)
    print(
        f"aligned: vff-com arrived {com['time_to_goal']}; vff-com-aux at {aux['time_to_goal']} s "
        f"on {aux['path_length']:.1f} m (straight line {straight:.1f} m)"
    )
    assert aux["arrived"] and aux["collisions"] == 0 and com["collisions"] == 0
    assert not com["arrived"] or com["time_to_goal"] > aux["time_to_goal"]  # slower, or never
    assert aux["path_length"] > 1.3 * straight  # the detour around the cell's end


def test_vff90_falls_into_a_minimum_and_oscillates(tmp_path: Path) -> None:
    minimum = _real(tmp_path, "s2-vff90-minimum")["agents"]["a"]
    assert not minimum["arrived"] and minimum["collisions"] == 0
    osc = _real(tmp_path, "s2-vff90-oscillation")["agents"]["a"]
    classic = _real(tmp_path, "s2-vff90-oscillation", "agent_defaults.planner.name=vff")["agents"]["a"]
    print(
        f"s2 oscillation [1/m]: vff-90 {osc['oscillation']:.1f} ({osc['time_to_goal']} s), "
        f"vff {classic['oscillation']:.1f} ({classic['time_to_goal']} s)"
    )
    assert osc["oscillation"] > 2 * classic["oscillation"]
    assert osc["time_to_goal"] is None or osc["time_to_goal"] > classic["time_to_goal"]


@pytest.mark.parametrize("share", [True, False], ids=["sharing-poses", "sensing-only"])
@pytest.mark.parametrize("name", ["s5-opposite", "s5-perpendicular"])
def test_s5_agents_pass_each_other(tmp_path: Path, name: str, share: bool) -> None:
    r = _real(tmp_path, name, f"agent_defaults.communicates={str(share).lower()}")
    assert r["collisions"] == 0
    for m in r["agents"].values():
        assert m["arrived"] and m["collisions"] == 0
        assert (m["net"]["received"] > 0) == share
