"""Global route planning over the map: the route layer above the paper's reactive dynamics.

``grid``: an occupancy grid from the scenario's walls and static obstacles, with the
clearance of every cell; ``search``: shortest paths over it (Dijkstra) with line-of-sight smoothing into waypoints,
and travel distances from one start to every cell (for choosing among goals).
Pure: no network, no clock (docs/platform_control.md, "Route layer").
"""

from shared.planning.grid import GridMap, grid_from_scenario
from shared.planning.search import (
    COMFORT_EXTRA,
    NoRoute,
    Route,
    plan_route,
    segment_clearance,
    segment_free,
    smooth_path,
    travel_distances,
)

__all__ = ["COMFORT_EXTRA", "GridMap", "NoRoute", "Route", "grid_from_scenario", "plan_route", "segment_clearance",
           "segment_free", "smooth_path", "travel_distances"]
