"""The agent's plausibility checks of peer messages (``agents.guard``), as one module."""

from __future__ import annotations

import struct

from hypothesis import given, settings
from hypothesis import strategies as st

from agents.config import from_config
from agents.guard import FEW_POINTS, Guard, float32
from comms.schema import AgentSetup, KnownMap
from world.scenario import agent_config, load_scenario
from world.sim import Sim


def _guard() -> Guard:
    scenario = load_scenario("t3")
    known = KnownMap.from_wire(Sim(scenario).geometry.known())
    return Guard(from_config(AgentSetup.from_wire(agent_config(scenario, "a")), known))


GUARD = _guard()
SKEWED = _guard()  # a box no float32 holds exactly: rounding it decides at its edges
SKEWED.box = (-5.3, -6.1, 25.1, 16.3)
SKEWED._box32 = float32(SKEWED.box)
assert SKEWED._box32 != SKEWED.box


def _near_the_box() -> st.SearchStrategy[float]:
    """float32 values at and around the box's edges (where rounding decides), and non-finite."""
    edges = [v + d for g in (GUARD, SKEWED) for v in g.box for d in (-1e-6, 0.0, 1e-6)]
    return st.one_of(
        st.sampled_from(edges), st.floats(-50, 50, width=32), st.sampled_from([float("nan"), float("inf")])
    )


@settings(max_examples=500, deadline=None, database=None)
@given(st.lists(st.tuples(_near_the_box(), _near_the_box()), max_size=FEW_POINTS))
def test_few_points_get_the_verdicts_numpy_gives(points: list[tuple[float, float]]) -> None:
    raw = struct.pack(f"<{2 * len(points)}f", *(v for p in points for v in p))
    for guard in (GUARD, SKEWED):
        assert guard._few_points(raw) == guard._points(raw)
