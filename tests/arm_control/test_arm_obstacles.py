"""Obstacle solids and the vectors n_i from them to arm points, checked by hand."""

import math

import numpy as np
import pytest

from services.arm_control.obstacles import WALL_HEIGHT, no_obstacles, obstacle_vectors, world_obstacles
from shared.scenario import DEFAULT_SCENARIO, load_scenario


@pytest.fixture(scope="module")
def paper():
    return world_obstacles(load_scenario(DEFAULT_SCENARIO))


def test_paper_scenario_has_its_solids(paper):
    assert len(paper.box_center) == 2 and len(paper.cyl) == 1 and len(paper.walls) == 4 and paper.floor
    assert paper.count == 8


def test_point_above_the_table_gets_a_vertical_vector(paper):
    # Table: box centre (4, 3), 0.8 x 0.8, top 0.75.
    n = obstacle_vectors(np.array([[4.1, 2.9, 0.95]]), paper)[0]
    np.testing.assert_allclose(n[0], [0.0, 0.0, 0.20], atol=1e-12)


def test_point_beside_the_table_edge_and_above_the_top(paper):
    n = obstacle_vectors(np.array([[3.5, 3.0, 0.85]]), paper)[0]
    np.testing.assert_allclose(n[0], [-0.1, 0.0, 0.1], atol=1e-12)  # to the top edge at (3.6, 3.0, 0.75)


def test_rotated_box():
    from shared.scenario import parse_scenario

    sc = parse_scenario({
        "name": "t", "seed": 1, "max_time": 10.0, "rate": 20.0,
        "robot": {"start": [0.5, 0.5, 0.0]},
        "walls": [{"from": [0.0, 0.0], "to": [5.0, 0.0]}],
        "obstacles": [{"shape": "box", "center": [2.0, 2.0], "size": [1.0, 0.2], "yaw": math.pi / 4, "height": 1.0}],
    })
    ob = world_obstacles(sc, floor=False)
    # Along the box's short axis (world direction (-1, 1)/sqrt 2), 0.3 m from the centre: 0.2 m outside.
    u = np.array([-1.0, 1.0]) / math.sqrt(2.0)
    p = np.array([[*(np.array([2.0, 2.0]) + 0.3 * u), 0.5]])
    n = obstacle_vectors(p, ob)[0, 0]
    np.testing.assert_allclose(n, [*(0.2 * u), 0.0], atol=1e-12)


def test_pillar_wall_and_floor(paper):
    # Pillar: circle (5.3, 1.7) r 0.15, 2 m tall.
    n = obstacle_vectors(np.array([[5.3, 2.0, 1.0]]), paper)[0]
    np.testing.assert_allclose(n[2], [0.0, 0.15, 0.0], atol=1e-12)
    # Wall y = 0 from x 0..8; the point at y = 0.3.
    n = obstacle_vectors(np.array([[2.0, 0.3, 1.0]]), paper)[0]
    np.testing.assert_allclose(n[3], [0.0, 0.3, 0.0], atol=1e-12)
    np.testing.assert_allclose(n[-1], [0.0, 0.0, 1.0])  # floor last
    above_walls = obstacle_vectors(np.array([[2.0, 0.3, WALL_HEIGHT + 0.4]]), paper)[0]
    np.testing.assert_allclose(above_walls[3], [0.0, 0.3, 0.4], atol=1e-12)


def test_sphere_and_inside_points():
    ob = no_obstacles()._replace(spheres=np.array([[1.0, 0.0, 1.0, 0.1]]))
    n = obstacle_vectors(np.array([[1.0, 0.0, 1.3], [1.0, 0.0, 1.05]]), ob)
    np.testing.assert_allclose(n[0, 0], [0.0, 0.0, 0.2], atol=1e-12)
    np.testing.assert_allclose(n[1, 0], [0.0, 0.0, 0.0], atol=1e-12)  # inside: distance 0

