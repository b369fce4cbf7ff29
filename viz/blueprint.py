"""The default layout: the 2D world (y up) and the events on the left, the time series on the right."""

from __future__ import annotations

import rerun.blueprint as rrb

SERIES = (
    ("metrics/V", "Lyapunov V"),
    ("metrics/speed", "speed [m/s]"),
    ("metrics/distance_to_goal", "distance to goal [m]"),
    ("metrics/clearance", "clearance [m]"),
    ("metrics/delivery", "recent delivery ratio"),
    ("metrics/messages", "messages"),
)


def default_blueprint(focus: tuple[float, float, float, float] | None = None) -> rrb.Blueprint:
    """``focus``: the region (xmin, ymin, xmax, ymax) [m] the 2D view opens on; None: all of it."""
    series = [rrb.TimeSeriesView(origin=origin, name=name) for origin, name in SERIES]
    bounds = None
    if focus is not None:  # in view coordinates, where y is flipped (viz.static)
        x0, y0, x1, y1 = focus
        bounds = rrb.VisualBounds2D(x_range=[x0, x1], y_range=[-y1, -y0])
    world = rrb.Vertical(
        # origin "/" so that the y-flip logged on "world" (viz.static) applies: y up, as in the map
        rrb.Spatial2DView(origin="/", contents="/world/**", name="world", visual_bounds=bounds),
        rrb.TextLogView(origin="events", name="events"),
        row_shares=[5, 1],
    )
    return rrb.Blueprint(
        rrb.Horizontal(world, rrb.Vertical(*series), column_shares=[3, 2]),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        # live: follow the newest data (a browser that joins late would otherwise replay from t = 0)
        rrb.TimePanel(state="collapsed", timeline="sim_time", play_state="following"),
    )
