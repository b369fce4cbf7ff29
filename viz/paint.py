"""Decode a pass of frames and hand them to the truth and telemetry painters, in tick order.

Entity tree of a run (timelines ``tick`` and ``sim_time`` on everything that changes)::

    world/map/mapped, world/map/unmapped          static outlines (grey; orange)
    world/agents/poses, .../headings, .../cones   true poses of all agents, one batch per tick
    world/agents/<id>/goal                        static
    world/agents/<id>/trail                       the true path
    world/agents/<id>/est, .../est/heading        the estimate, a translucent ghost
    world/agents/<id>/forces                      VFF components and resultant
    world/agents/<id>/subgoal, .../held, .../depth, .../links
    world/movers, world/collisions
    events                                        TextLog: collisions, bridge notes
    metrics/V|speed|distance_to_goal|clearance/<id>
    metrics/delivery/<id>/<peer>, metrics/messages/<id>/...

See ``viz.truth`` and ``viz.telemetry`` for each entity's source.
"""

from __future__ import annotations

from collections.abc import Iterable

import rerun as rr

from comms import messages
from comms.schema import TelemetryData
from viz.blueprint import default_blueprint
from viz.scene import Scene
from viz.static import Styles, log_static
from viz.telemetry import TelemetryPainter
from viz.truth import TruthPainter


class Painter:
    """Logs one run into a ``RecordingStream``: the static scene at once, then passes of frames."""

    def __init__(self, rec: rr.RecordingStream, scene: Scene, force_scale: float = 0.5) -> None:
        self.rec, self.scene = rec, scene
        self.truth = TruthPainter(rec, scene)
        self.telemetry = TelemetryPainter(rec, scene, Styles(rec), force_scale)
        self.rejected: dict[str, int] = {}  # malformed frames by reason
        self.unknown: set[str] = set()  # agent ids heard of that the scene does not hold
        rec.send_blueprint(default_blueprint(scene.focus()), make_active=True, make_default=True)
        log_static(rec, scene)

    def paint(self, frames: Iterable[tuple[str, bytes]]) -> None:
        """Decode and log every ``(topic, payload)``; a malformed one is counted, never raised."""
        truths: dict[int, messages.Truth] = {}
        tele: dict[str, dict[int, messages.Telemetry]] = {}
        agents = self.scene.agents
        for topic, payload in frames:
            try:
                if topic == "truth":
                    m = messages.decode(payload, messages.Truth)
                    if all(a in m.poses for a in agents):
                        truths[m.tick] = m
                    self.unknown.update(a for a in m.poses if a not in agents)
                else:
                    t = messages.decode(payload, messages.Telemetry)
                    TelemetryData.from_wire(t.data)  # checked as the agent built it; drawn as sent
                    if t.agent in agents:
                        tele.setdefault(t.agent, {})[t.tick] = t
                    else:
                        self.unknown.add(t.agent)
            except messages.DecodeError as e:
                self.rejected[e.reason] = self.rejected.get(e.reason, 0) + 1
        if truths:
            self.truth.paint([truths[k] for k in sorted(truths)])
        for aid, by_tick in tele.items():
            self.telemetry.paint(agents[aid], [by_tick[k] for k in sorted(by_tick)])

    def note(self, text: str, level: str = "INFO") -> None:
        """A line in ``events`` at the newest painted tick."""
        last = self.truth.last
        self.rec.set_time("tick", sequence=last.tick if last else 0)
        self.rec.set_time("sim_time", duration=last.t if last else 0.0)
        self.rec.log("events", rr.TextLog(text, level=level))

    @property
    def missing_ticks(self) -> int:
        """Truth ticks never painted between the first and the last one (lost before the queue)."""
        ticks = self.truth.ticks
        return (max(ticks) - min(ticks) + 1 - len(ticks)) if ticks else 0
