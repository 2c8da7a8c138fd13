"""The lab's scan simulator as a range method: analytic marches on the lab's test map, and agreement with ``exact``."""

from __future__ import annotations

import numpy as np
import pytest

from localization.map import OccupancyGrid
from localization.raycast import range_method
from localization.scan_simulator_2d import distance_transform
from localization.sensor_model import SensorModel

LAB_TEST_MAP_WALLS = [
    # (first column, last column, first row, last row), inclusive; row 0 is at the map's origin.
    (0, 0, 0, 47),
    (49, 49, 0, 47),
    (0, 49, 47, 47),
    (13, 49, 0, 0),  # the bottom wall, open to the map's edge at columns 1 to 12
    (13, 19, 0, 6),  # a block in the corner of the bottom-left room
    (19, 19, 7, 21),  # the wall between the two bottom rooms
    (37, 49, 11, 12),  # a ledge in the bottom-right room
    (0, 6, 22, 23),  # the wall under the big room, with two doorways
    (19, 25, 22, 23),
    (37, 49, 22, 23),
    (17, 25, 36, 36),  # a T in the top room
    (24, 25, 37, 46),
]


def lab_test_map():
    """The RSS lab's sensor model test map (``test_map``): 50 x 48 cells of 0.0504 m, origin (1.75, 1.25, 3.14)."""
    occupied = np.zeros((48, 50), dtype=bool)
    for first_col, last_col, first_row, last_row in LAB_TEST_MAP_WALLS:
        occupied[first_row : last_row + 1, first_col : last_col + 1] = True
    return OccupancyGrid(occupied, np.ones_like(occupied), 0.0504, [1.75, 1.25, 3.14], name="lab_test_map")


@pytest.fixture(scope="module")
def lab_map():
    return lab_test_map()


def beam_from_cell_centre(grid, col, row, grid_heading):
    """The world pose ``(3,)`` at a cell's centre whose heading is ``grid_heading`` in the grid frame."""
    x, y = grid.cell_to_world([col, row])
    return np.array([x, y, grid_heading + grid.origin[2]])


def test_the_distance_transform_is_from_cell_centres_with_the_outside_blocked(lab_map):
    distance = distance_transform(lab_map.blocked)
    assert distance.shape == (48, 50) and np.all(distance[lab_map.blocked] == 0.0)
    assert distance[29, 5] == 5.0  # the left wall, five cells away
    assert distance[3, 6] == 4.0  # the outside, below the opening of the bottom wall
    assert distance[35, 27] == np.sqrt(5.0)  # the end of the T's bar, two columns left and a row up


@pytest.mark.parametrize(
    ("col", "row", "grid_heading", "cells"),
    [
        (5, 29, np.pi, 5),  # towards the nearest wall: one step, to the centre of the wall cell
        (1, 30, np.pi, 1),
        (6, 3, -np.pi / 2, 4),  # out through the opening: the outside counts as blocked
        (22, 29, np.pi / 2, 7),  # up to the T's bar in two steps, the first as long as the way to the wall below
    ],
)
def test_a_beam_along_the_grid_from_a_cell_centre_ends_at_a_wall_cells_centre(lab_map, col, row, grid_heading, cells):
    method = range_method(lab_map, "scan_simulator_2d")
    pose = beam_from_cell_centre(lab_map, col, row, grid_heading)
    # Within half a heading bin (0.36 degrees at the lab's 500 bins) every beam is the bin's beam.
    ranges = method.ranges(pose, [-0.005, 0.0, 0.005])
    np.testing.assert_allclose(ranges, cells * lab_map.resolution, rtol=0, atol=1e-12)
    # From a cell centre, at normal incidence, the exact method reaches the same point.
    exact = range_method(lab_map, "exact").ranges(pose, [0.0])
    np.testing.assert_allclose(exact, cells * lab_map.resolution, rtol=0, atol=1e-12)


def test_blocked_and_outside_starts_and_the_range_cap(lab_map):
    method = range_method(lab_map, "scan_simulator_2d", max_range=0.1)
    blocked = beam_from_cell_centre(lab_map, 0, 30, 0.0)
    outside = np.array([5.0, 5.0, 0.0])
    far = beam_from_cell_centre(lab_map, 5, 29, 0.0)  # the right wall is 43 cells away
    np.testing.assert_array_equal(method.ranges([blocked, outside, far], [0.0]), [[0.0], [0.0], [0.1]])


def test_ranges_are_within_a_cell_of_exact_on_almost_every_beam(lab_map):
    """The lab's march lands anywhere from a wall cell's face to a cell past it: the exact method's half cell is
    its mean. Beams that the march carries past a corner, or that the bins turn, differ by more."""
    poses = lab_map.sample_free_poses(1000, np.random.default_rng(3))
    angles = np.linspace(-4.71 / 2, 4.71 / 2, 100)
    error = range_method(lab_map, "scan_simulator_2d").ranges(poses, angles)
    error -= range_method(lab_map, "exact").ranges(poses, angles)
    assert np.mean(np.abs(error) <= lab_map.resolution) >= 0.985  # 0.989 measured over five seeds
    assert abs(np.median(error)) <= 0.05 * lab_map.resolution
    assert np.mean(np.abs(error) <= lab_map.resolution / 2) >= 0.95


def test_the_sensor_model_bins_its_headings_as_configured(lab_map):
    model = SensorModel(lab_map, range_method="scan_simulator_2d", scan_theta_discretization=4)
    assert model.range_method.theta_discretization == 4
    pose = beam_from_cell_centre(lab_map, 5, 29, np.pi)
    # Four bins a quarter turn wide: every beam within 45 degrees of the wall's normal is the normal's beam.
    ranges = model.range_method.ranges(pose, np.radians([-40.0, 0.0, 40.0]))
    np.testing.assert_allclose(ranges, 5 * lab_map.resolution, rtol=0, atol=1e-12)
