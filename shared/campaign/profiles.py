"""The distributions a campaign draws its scenarios from (docs/campaign.md, "Profiles").

Every range is inclusive and drawn uniformly (integers: every count equally likely). A profile is
data only; ``shared/campaign/generate.py`` turns it into scenarios. ``profile_table()`` prints the
table that docs/campaign.md shows, so the page and the code cannot drift apart.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from shared import robot

# The platform (a circle of FOOTPRINT_RADIUS) needs this much more than its diameter to pass a gap.
PASSAGE_MARGIN = 0.10  # m
# No profile may ask for passages narrower than the platform plus that margin.
MIN_PASSAGE_FLOOR = 2.0 * robot.FOOTPRINT_RADIUS + PASSAGE_MARGIN  # m, 0.90
# The widest object the gripper closes on, with 2 mm to spare (stroke GRIPPER_MAX_OPENING = 0.068 m).
MAX_OBJECT_RADIUS = robot.GRIPPER_MAX_OPENING / 2.0 - 0.001  # m, 0.033

Range = tuple[float, float]
Count = tuple[int, int]


@dataclass(frozen=True)
class Profile:
    """One distribution of scenarios. Lengths in m, angles in rad, speeds in m/s, times in s."""

    name: str
    description: str
    room_x: Range  # room width (x extent)
    room_y: Range  # room depth (y extent)
    tasks: Count  # pick-and-place tasks; each has its own pick surface and its own place surface
    surface_side: Range  # side lengths of tables and cabinets (each side drawn apart)
    pick_height: Range  # top of a pick surface
    place_height: Range  # top of a place surface
    surface_yaw_any: bool  # surfaces at any yaw in [0, pi); false: axis-aligned (yaw 0 or pi/2)
    object_radius: Range
    object_height: Range
    edge_distance: Range  # from the surface edge the robot works at to the object's (or place's) centre
    obstacles: Count  # pillars and boxes besides the surfaces
    circle_fraction: float  # share of those obstacles that are round pillars
    pillar_radius: Range
    box_side: Range  # obstacle boxes: each side
    box_height: Range  # obstacle boxes: top (2.0 m reaches above the arm)
    movers: Count  # people walking back and forth between two points
    mover_speed: Range
    mover_radius: Range
    min_passage: float  # every gap between two obstacles, or an obstacle and a wall, is at least this
    start_heading: Range  # platform heading at t = 0
    start_x_fraction: Range  # start x as a fraction of the room width (0 = left wall)
    max_time_base: float  # max_time = max_time_base + max_time_per_task * tasks
    max_time_per_task: float

    def __post_init__(self):
        if self.min_passage < MIN_PASSAGE_FLOOR:
            raise ValueError(f"profile {self.name}: min_passage {self.min_passage} below {MIN_PASSAGE_FLOOR} m")
        if self.object_radius[1] > MAX_OBJECT_RADIUS:
            raise ValueError(f"profile {self.name}: object_radius above the gripper's {MAX_OBJECT_RADIUS:.3f} m")
        if self.edge_distance[0] < self.object_radius[1] + 0.01:
            raise ValueError(f"profile {self.name}: an object would overhang its surface's edge")


HOUSEHOLD = Profile(
    name="household",
    description="rooms of a flat: a few tables and cabinets, some furniture, sometimes a person",
    room_x=(6.0, 12.0), room_y=(5.0, 9.0),
    tasks=(1, 2),
    surface_side=(0.5, 1.0), pick_height=(0.40, 0.90), place_height=(0.40, 0.90), surface_yaw_any=True,
    object_radius=(0.020, 0.033), object_height=(0.10, 0.30), edge_distance=(0.05, 0.12),
    obstacles=(1, 6), circle_fraction=0.5, pillar_radius=(0.10, 0.25), box_side=(0.3, 0.8), box_height=(0.5, 2.0),
    movers=(0, 1), mover_speed=(0.3, 0.6), mover_radius=(0.20, 0.30),
    min_passage=1.2,
    start_heading=(-math.pi, math.pi), start_x_fraction=(0.0, 1.0),
    max_time_base=60.0, max_time_per_task=120.0,
)

CLUTTER = Profile(
    name="clutter",
    description="a crowded room: many pillars and boxes, passages close to the minimum",
    room_x=(7.0, 10.0), room_y=(6.0, 8.0),
    tasks=(1, 2),
    surface_side=(0.5, 0.9), pick_height=(0.40, 0.90), place_height=(0.40, 0.90), surface_yaw_any=True,
    object_radius=(0.020, 0.033), object_height=(0.10, 0.30), edge_distance=(0.05, 0.12),
    obstacles=(4, 8), circle_fraction=0.5, pillar_radius=(0.10, 0.25), box_side=(0.3, 0.8), box_height=(0.5, 2.0),
    movers=(0, 0), mover_speed=(0.0, 0.0), mover_radius=(0.20, 0.30),
    min_passage=1.0,
    start_heading=(-math.pi, math.pi), start_x_fraction=(0.0, 1.0),
    max_time_base=60.0, max_time_per_task=150.0,
)

CROWD = Profile(
    name="crowd",
    description="household rooms with little furniture and two to four people walking through",
    room_x=(7.0, 12.0), room_y=(6.0, 9.0),
    tasks=(1, 2),
    surface_side=(0.5, 1.0), pick_height=(0.40, 0.90), place_height=(0.40, 0.90), surface_yaw_any=True,
    object_radius=(0.020, 0.033), object_height=(0.10, 0.30), edge_distance=(0.05, 0.12),
    obstacles=(0, 3), circle_fraction=0.5, pillar_radius=(0.10, 0.25), box_side=(0.3, 0.8), box_height=(0.5, 2.0),
    movers=(2, 4), mover_speed=(0.3, 0.8), mover_radius=(0.20, 0.30),
    min_passage=1.2,
    start_heading=(-math.pi, math.pi), start_x_fraction=(0.0, 1.0),
    max_time_base=60.0, max_time_per_task=150.0,
)

PAPER_LIKE = Profile(
    name="paper-like",
    description="variations of the paper's experiment: one table, one low box, a pillar or two, start at the left",
    room_x=(7.0, 9.0), room_y=(5.0, 7.0),
    tasks=(1, 1),
    surface_side=(0.4, 0.9), pick_height=(0.70, 0.80), place_height=(0.35, 0.45), surface_yaw_any=False,
    object_radius=(0.025, 0.033), object_height=(0.20, 0.28), edge_distance=(0.06, 0.10),
    obstacles=(0, 2), circle_fraction=1.0, pillar_radius=(0.10, 0.20), box_side=(0.3, 0.6), box_height=(2.0, 2.0),
    movers=(0, 0), mover_speed=(0.0, 0.0), mover_radius=(0.20, 0.30),
    min_passage=1.2,
    start_heading=(-0.35, 0.35), start_x_fraction=(0.0, 0.2),
    max_time_base=60.0, max_time_per_task=120.0,
)

PROFILES = {p.name: p for p in (HOUSEHOLD, CLUTTER, CROWD, PAPER_LIKE)}
DEFAULT_PROFILE = HOUSEHOLD.name


def profile_table() -> str:
    """The profiles side by side as a Markdown table (docs/campaign.md)."""
    names = list(PROFILES)
    lines = ["| parameter | " + " | ".join(f"`{n}`" for n in names) + " |", "|---" * (len(names) + 1) + "|"]
    for f in fields(Profile):
        if f.name in ("name", "description"):
            continue
        cells = [_cell(getattr(PROFILES[n], f.name)) for n in names]
        lines.append(f"| `{f.name}` | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _cell(value) -> str:
    if isinstance(value, tuple):
        lo, hi = value
        if lo == hi:
            return _num(lo)
        return f"{_num(lo)} – {_num(hi)}"
    if isinstance(value, bool):
        return "any" if value else "0 or π/2"
    return _num(value)


def _num(x) -> str:
    if isinstance(x, float) and abs(abs(x) - math.pi) < 1e-9:
        return "−π" if x < 0 else "π"
    return f"{x:g}".replace("-", "−")
