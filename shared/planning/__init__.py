"""Global route planning over the map: the route layer above the paper's reactive dynamics.

``grid``: an occupancy grid from the scenario's walls and static obstacles, with the
clearance of every cell; ``astar``: A* over it with line-of-sight smoothing into waypoints.
Pure: no network, no clock (docs/platform_control.md, "Route layer").
"""

from shared.planning.astar import COMFORT_EXTRA, NoRoute, Route, plan_route, segment_clearance, segment_free, smooth_path
from shared.planning.grid import GridMap, grid_from_scenario

__all__ = ["COMFORT_EXTRA", "GridMap", "NoRoute", "Route", "grid_from_scenario", "plan_route", "segment_clearance", "segment_free", "smooth_path"]
