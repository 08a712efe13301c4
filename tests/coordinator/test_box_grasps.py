"""Grasp geometry for box objects and neighbours on the surface (issue 19; pure, no network)."""

import math

import numpy as np
import pytest

from services.coordinator import grasping
from shared.scenario import load_scenario

CASES = __import__("pathlib").Path(__file__).parents[1] / "mission" / "scenarios"


@pytest.fixture(scope="module")
def household():
    return load_scenario(CASES / "household-table.toml")


def test_a_box_is_approached_square_to_a_face_across_its_narrower_side(household):
    carton = household.object("carton")  # 5.5 cm square: any of its four faces
    assert sorted(round(math.degrees(a)) % 360 for a in grasping.approach_directions(carton)) == [0, 90, 180, 270]
    oblong = type(carton)("b", carton.position, 0.02, 0.1, "box", np.array([0.04, 0.09]), 0.3)
    # 4 x 9 cm: the fingers close across the 4 cm side, so it is approached along its long axis (yaw + 90 deg)
    assert sorted(round(a, 6) for a in grasping.approach_directions(oblong)) == pytest.approx(
        sorted([0.3 + math.pi / 2, 0.3 + 3 * math.pi / 2]))
    assert grasping.approach_directions(household.object("can")) is None  # a cylinder: any side
    stand = grasping.stand_point(household, carton.position[:2], household.robot.start[:2],
                                 directions=grasping.approach_directions(carton))
    heading = math.atan2(*(carton.position[:2] - stand)[::-1])
    assert min(abs(math.remainder(heading - a, 2 * math.pi)) for a in (0, math.pi / 2, math.pi, -math.pi / 2)) < 1e-9
    assert stand[0] < carton.position[0]  # from the robot's side of the table


def test_a_neighbour_in_the_way_of_the_retract_counts_as_a_sweep():
    spheres = np.array([[1.0, 2.0, 0.80]])
    can = (np.array([1.0, 2.1, 0.72]), 0.033, 0.12)  # its side 6.7 cm from the sphere's centre
    assert grasping._near_a_neighbour(spheres, np.array([0.07]), [can])
    assert not grasping._near_a_neighbour(spheres, np.array([0.055]), [can])
    above = (np.array([1.0, 2.0, 0.60]), 0.033, 0.12)  # its top 8 cm below the sphere's centre
    assert not grasping._near_a_neighbour(spheres, np.array([0.07]), [above])
