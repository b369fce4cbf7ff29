"""What is logged once, as static data: the map, the goals, and each entity's look.

Colours, radii and labels that never change are static components of an entity; the painters then
send only positions per tick, which keeps the recording small and the per-pass calls cheap.
"""

from __future__ import annotations

import rerun as rr

from viz.scene import Scene

FORCE_COLORS: dict[str, tuple[int, int, int]] = {  # the planner's components, then the resultant
    "attraction": (60, 200, 60),
    "repulsion": (230, 60, 60),
    "center_of_mass": (200, 80, 220),
    "auxiliary": (60, 200, 230),
    "agents": (255, 160, 40),
    "points": (240, 220, 60),
    "resultant": (255, 255, 255),
}
FORCE_KEYS = tuple(FORCE_COLORS)
MAPPED_COLOR = (150, 150, 150)
UNMAPPED_COLOR = (255, 140, 0)
MOVER_COLOR = (200, 200, 255)
COLLISION_COLOR = (255, 0, 0)
HELD_COLOR = (255, 255, 0)
GHOST_ALPHA = 90  # the estimate is drawn as a translucent copy of the robot
METRICS = ("V", "speed", "distance_to_goal", "clearance")


def log_static(rec: rr.RecordingStream, scene: Scene) -> None:
    # Rerun's 2D views point y down (image convention); the world's y points up. Data keep world
    # coordinates; this transform flips only how the view draws them.
    rec.log("world", rr.Transform3D(scale=[1.0, -1.0, 1.0]), static=True)
    for mapped, path, color in ((True, "mapped", MAPPED_COLOR), (False, "unmapped", UNMAPPED_COLOR)):
        strips = scene.map.strips(mapped)
        if strips:
            rec.log(f"world/map/{path}", rr.LineStrips2D(strips, colors=color, radii=0.02), static=True)
    agents = list(scene.agents.values())
    colors = [a.color for a in agents]
    rec.log(
        "world/agents/poses",
        rr.Points2D.from_fields(
            radii=[a.radius for a in agents], colors=colors, labels=[a.id for a in agents], show_labels=True
        ),
        static=True,
    )
    rec.log("world/agents/headings", rr.Arrows2D.from_fields(colors=colors, radii=0.015), static=True)
    cone_colors = [(*c, 110) for c in colors]
    rec.log("world/agents/cones", rr.LineStrips2D.from_fields(colors=cone_colors, radii=0.01), static=True)
    for a in agents:
        base = f"world/agents/{a.id}"
        ghost = (*a.color, GHOST_ALPHA)
        goal = rr.Points2D([a.goal], colors=a.color, radii=0.08, labels=f"{a.id} goal", show_labels=False)
        rec.log(f"{base}/goal", goal, static=True)
        rec.log(f"{base}/trail", rr.LineStrips2D.from_fields(colors=a.color, radii=0.015), static=True)
        rec.log(f"{base}/est", rr.Points2D.from_fields(colors=ghost, radii=a.radius), static=True)
        rec.log(f"{base}/est/heading", rr.Arrows2D.from_fields(colors=ghost, radii=0.01), static=True)
        forces = rr.Arrows2D.from_fields(
            colors=list(FORCE_COLORS.values()), labels=list(FORCE_KEYS), show_labels=False, radii=0.012
        )
        rec.log(f"{base}/forces", forces, static=True)
        rec.log(f"{base}/subgoal", rr.Points2D.from_fields(colors=a.color, radii=0.05), static=True)
        rec.log(f"{base}/held", rr.Points2D.from_fields(colors=HELD_COLOR, radii=0.06), static=True)
        depth = rr.Points2D.from_fields(colors=(*a.color, 150), radii=0.015)
        rec.log(f"{base}/depth", depth, static=True)
        rec.log(f"{base}/links", rr.LineStrips2D.from_fields(radii=0.01), static=True)
        for metric in METRICS:
            rec.log(f"metrics/{metric}/{a.id}", rr.SeriesLines(names=a.id, colors=a.color), static=True)
    if not scene.map.complete:
        # temporal, at t = 0: a static TextLog would hide every later event of the same entity
        rec.set_time("tick", sequence=0)
        rec.set_time("sim_time", duration=0.0)
        note = "the world sent only the agents' known map: unmapped obstacles are not drawn"
        rec.log("events", rr.TextLog(note, level="WARN"))


class Styles:
    """Series styles for entities that appear only once data shows up (per-link message counts)."""

    def __init__(self, rec: rr.RecordingStream) -> None:
        self.rec = rec
        self._done: set[str] = set()

    def series(self, path: str, name: str, color: tuple[int, int, int] | None = None) -> None:
        if path not in self._done:
            self._done.add(path)
            self.rec.log(path, rr.SeriesLines(names=name, colors=color), static=True)
