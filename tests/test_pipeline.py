"""Shortcuts that keep what is decided: only peers within the camera's reach take part in "is
this camera point something the agent knows?" (``pipeline._known``), and the world checks only
the pairs of agents that could set a new closest approach (``world.metrics``)."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from agents import pipeline
from agents.config import AgentConfig, from_config
from comms.schema import AgentSetup, KnownMap
from world.scenario import agent_config, load_scenario
from world.sim import Sim


def _config() -> AgentConfig:
    scenario = load_scenario("t3")
    known = KnownMap.from_wire(Sim(scenario).geometry.known())
    return from_config(AgentSetup.from_wire(agent_config(scenario, scenario.agents[0].id)), known)


CONFIG = _config()
COLS = len(CONFIG.angles)
reading = st.floats(0.0, 3.0, width=32)  # [m] past the range limit too
# a peer near a camera point, where the decision is made: which point (its index, wrapped), the
# direction from it to the peer's centre [rad], how far past the peer's rim it lies [m], its radius [m]
peer = st.tuples(
    st.integers(0, 1000), st.floats(-math.pi, math.pi), st.floats(-0.1, 0.6), st.floats(0.05, 0.6)
)


def test_the_camera_reach_is_where_the_widest_column_puts_the_farthest_reading() -> None:
    top = np.float32(CONFIG.perception.max_range)
    if float(top) > CONFIG.perception.max_range:  # the farthest float32 reading the limit lets through
        top = np.nextafter(top, np.float32(0.0))
    depth = np.full(COLS, top, dtype=np.float32)
    pts = pipeline._scan(depth, (1.0, 2.0, 0.3), CONFIG)
    far = float(np.hypot(pts[:, 0] - 1.0, pts[:, 1] - 2.0).max())
    assert far <= CONFIG.camera_reach and math.isclose(far, CONFIG.camera_reach, rel_tol=1e-6)
    assert CONFIG.camera_reach > CONFIG.perception.max_range  # the Kinect's depth is axial


@settings(max_examples=400, deadline=None)
@given(
    readings=st.lists(st.tuples(st.integers(0, COLS - 1), reading), max_size=60),
    est=st.tuples(st.floats(0.5, 5.5), st.floats(0.5, 5.5), st.floats(-math.pi, math.pi)),
    peers=st.lists(peer, max_size=12),
)
def test_only_peers_within_reach_decide_what_the_camera_sees_and_the_decision_is_the_same(
    readings: list[tuple[int, float]],
    est: tuple[float, float, float],
    peers: list[tuple[int, float, float, float]],
) -> None:
    """Against every peer taking part: the same points lie within the map margin of what is known."""
    depth = np.zeros(COLS, dtype=np.float32)  # 0: no reading
    for col, d in readings:
        depth[col] = d
    pts = pipeline._scan(depth, est, CONFIG)
    if not len(pts):
        return
    agents = np.array(
        [
            [
                pts[k % len(pts), 0] + (r + gap) * math.cos(phi),
                pts[k % len(pts), 1] + (r + gap) * math.sin(phi),
                r,
            ]
            for k, phi, gap, r in peers
        ]
    ).reshape(-1, 3)
    margin = CONFIG.perception.map_margin
    every = CONFIG.known_map.distances(pts)
    if len(agents):
        d = np.hypot(pts[:, None, 0] - agents[None, :, 0], pts[:, None, 1] - agents[None, :, 1])
        every = np.minimum(every, (d - agents[None, :, 2]).min(axis=1))
    got = pipeline._known(agents, est, CONFIG)(pts)
    np.testing.assert_array_equal(got > margin, every > margin)
    near = got <= margin + pipeline.NEAR_SLACK  # a peer left out lies farther than that
    np.testing.assert_array_equal(got[near], every[near])


# --- the world's closest approaches --------------------------------------------------------------

position = st.tuples(st.floats(0.0, 20.0), st.floats(0.0, 20.0))


@settings(max_examples=60, deadline=None)
@given(
    st.integers(9, 40).flatmap(
        lambda n: st.lists(st.lists(position, min_size=n, max_size=n), min_size=1, max_size=6)
    )
)
def test_closest_approaches_picked_by_numpy_are_every_pairs(ticks: list[list[tuple[float, float]]]) -> None:
    """``Metrics`` with many agents checks only the pairs numpy picks: each agent's closest
    approach after every tick is bitwise the one of checking every pair."""
    from world import metrics

    ids = [f"r{i:02d}" for i in range(len(ticks[0]))]
    picked, every = (
        metrics.Metrics(dict.fromkeys(ids, (0.0, 0.0))),
        metrics.Metrics(dict.fromkeys(ids, (0.0, 0.0))),
    )
    for k, tick in enumerate(ticks):
        poses = {a: (x, y, 0.0) for a, (x, y) in zip(ids, tick, strict=True)}
        picked._closest(ids, poses)
        scan, metrics.PAIR_SCAN = metrics.PAIR_SCAN, 1 << 30  # every pair, in Python
        try:
            every._closest(ids, poses)
        finally:
            metrics.PAIR_SCAN = scan
        got = [picked.tracks[a].min_agent_distance for a in ids]
        assert got == [every.tracks[a].min_agent_distance for a in ids], k
