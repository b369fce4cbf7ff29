"""Whole-scenario validation before any process starts: the loader's checks plus the agents'
own factories (planner names and parameters, controller gains) and the map geometry.

Every failure is a ``ScenarioError``: one line naming the file, the key path and the fix.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from pathlib import Path

from agents.control import make_controller
from agents.planning import make_planner
from world import maps
from world.scenario import Scenario, ScenarioError, load_scenario


def _file(source: str) -> str:
    return Path(source).name if source.endswith(".toml") else f"{source}.toml"


def validated(source: str, overrides: Sequence[str] = ()) -> Scenario:
    s = load_scenario(source, overrides)
    file = _file(source)
    for i, a in enumerate(s.agents):
        where = f"agents[{i}]"
        try:
            make_planner(a.planner)
        except ValueError as e:
            raise ScenarioError(
                file, f"{where}.planner", str(e), "check agent_defaults.planner and the agent's table"
            ) from None
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                make_controller(a.controller)
        except ValueError as e:
            raise ScenarioError(
                file, f"{where}.controller", str(e), "check agent_defaults.controller"
            ) from None
    geometry = maps.build(s)
    xmin, ymin, xmax, ymax = geometry.bounds
    for i, a in enumerate(s.agents):
        for key, (x, y) in (("start", a.start[:2]), ("goal", a.goal)):
            if not (xmin < x < xmax and ymin < y < ymax):
                raise ScenarioError(
                    file,
                    f"agents[{i}].{key}",
                    f"({x}, {y}) is outside the map {geometry.bounds}",
                    "move it inside",
                )
            if geometry.distance(x, y) < a.radius:
                raise ScenarioError(
                    file,
                    f"agents[{i}].{key}",
                    f"({x}, {y}) is inside or within one radius of an obstacle",
                    "move it into free space",
                )
    return s
