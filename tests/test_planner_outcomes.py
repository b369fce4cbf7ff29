"""The dissertation's simulations (PAPER.md S1-S5, Figures 7-15) as real runs of the built-in
scenarios: one world and one process per agent over Zenoh.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from support import rasteirinho

from world.scenario import load_scenario


def _real(tmp_path: Path, name: str, *overrides: str) -> dict:
    args = ["run", name, "--quiet"]
    for o in overrides:
        args += ["--set", o]
    r = rasteirinho(*args, out=tmp_path / name)
    assert r.status == 0, r.stderr
    return r.result


def test_s1_centre_of_mass_passes_the_cell_faster_than_classic_vff(tmp_path: Path) -> None:
    """In the idealized closed loop (tests/test_planner_scenarios.py) classic VFF stalls for good
    at this start and goal; with the robot's physics it is trapped for a long time and then slips
    out, so here the assertion is the weaker one: centre-of-mass VFF passes much sooner."""
    classic = _real(tmp_path, "s1-vff-minimum")["agents"]["a"]
    passes = _real(tmp_path, "s3-com-passes")["agents"]["a"]
    print(f"s1: vff arrived at {classic['time_to_goal']} s, vff-com at {passes['time_to_goal']} s")
    assert passes["arrived"] and passes["collisions"] == 0 and classic["collisions"] == 0
    assert not classic["arrived"] or classic["time_to_goal"] > 1.3 * passes["time_to_goal"]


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
