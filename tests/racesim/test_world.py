"""Walls traced from the map, obstacles, and footprint checks."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import box_room

from racesim.world import (
    FrictionPatch,
    Obstacle,
    Rectangle,
    World,
    box_polygon,
    footprint_is_free,
    wall_segments,
)


def segment_lengths(segments):
    return np.hypot(segments[:, 2] - segments[:, 0], segments[:, 3] - segments[:, 1])


@pytest.mark.parametrize("origin_yaw", [0.0, np.pi / 2, 3.14])
def test_walls_of_a_box_room_are_its_four_inner_faces(origin_yaw):
    grid = box_room(2.0, resolution=0.1, origin_yaw=origin_yaw)
    segments = wall_segments(grid)
    assert segments.shape == (4, 4)  # the edges along each side merged into one run
    assert segment_lengths(segments).sum() == pytest.approx(8.0, abs=1e-9)
    # Every endpoint lies on the free square's boundary, |x| = 1 or |y| = 1, whatever the grid's yaw.
    c, s = np.cos(-origin_yaw), np.sin(-origin_yaw)
    for x, y in segments.reshape(-1, 2):
        u, v = c * x - s * y, s * x + c * y  # back into the room's own axes
        assert max(abs(u), abs(v)) == pytest.approx(1.0, abs=1e-9)


def test_a_pillar_adds_its_perimeter():
    grid = box_room(4.0, resolution=0.1)
    occupied = grid.occupied.copy()
    occupied[20:24, 20:24] = True  # a 0.4 m pillar in the middle
    with_pillar = type(grid)(occupied, grid.known, grid.resolution, grid.origin)
    assert segment_lengths(wall_segments(with_pillar)).sum() == pytest.approx(16.0 + 1.6, abs=1e-9)


def test_the_stata_walls_trace(stata_map):
    segments = wall_segments(stata_map)
    assert segments.shape[1] == 4 and len(segments) > 1000
    lo = stata_map.grid_to_world([[0, 0], [stata_map.width, stata_map.height]])
    assert np.all(np.isfinite(segments))
    assert segments[:, [0, 2]].min() >= lo[:, 0].min() - 1e-6 and segments[:, [0, 2]].max() <= lo[:, 0].max() + 1e-6


def test_obstacles_as_the_lidar_sees_them():
    world = World(box_room(6.0))
    world.add_obstacle(Obstacle("bin", pose=(1.0, 0.5, 0.0), radius=0.2))
    world.add_obstacle(Obstacle("box", pose=(-1.0, 0.0, np.pi / 2), size=(0.4, 0.2)))
    circles, edges = world.obstacle_geometry()
    np.testing.assert_allclose(circles, [[1.0, 0.5, 0.2]])
    assert edges.shape == (4, 4)
    # Turned by 90 degrees the 0.4 m side runs along y: corners at x = -1 +- 0.1, y = +-0.2.
    np.testing.assert_allclose(np.sort(np.unique(np.round(edges[:, [0, 2]], 9))), [-1.1, -0.9])
    np.testing.assert_allclose(np.sort(np.unique(np.round(edges[:, [1, 3]], 9))), [-0.2, 0.2])
    world.remove_obstacle("bin")
    assert set(world.obstacles) == {"box"}
    world.remove_obstacle("not there")


def test_bad_obstacles_are_named():
    with pytest.raises(ValueError, match="'a': give either size"):
        Obstacle("a", pose=(0, 0, 0))
    with pytest.raises(ValueError, match="'b': radius must be positive"):
        Obstacle("b", pose=(0, 0, 0), radius=0.0)
    with pytest.raises(ValueError, match="'c': size must be two positive lengths"):
        Obstacle("c", pose=(0, 0, 0), size=(1.0,))


def test_footprint_check():
    grid = box_room(2.0, resolution=0.05)
    car = box_polygon(0.58, 0.31, centre_ahead=0.16)
    assert footprint_is_free(grid, (0.0, 0.0, 0.0), car)
    assert not footprint_is_free(grid, (0.6, 0.0, 0.0), car)  # the nose (0.6 + 0.45 m) is in the wall
    assert footprint_is_free(grid, (0.4, 0.0, np.pi), car)  # turned round, the nose points the other way
    assert not footprint_is_free(grid, (5.0, 5.0, 0.0), car)  # off the map


def test_a_turned_rectangle_contains_its_inside():
    # Centred at (1, 2), 2 m long along +y (turned 90 degrees), 1 m wide along x.
    region = Rectangle(1.0, 2.0, 2.0, 1.0, math.pi / 2)
    points = [(1.0, 2.9), (1.4, 2.0), (1.6, 2.0), (1.0, 3.1), (np.nan, 2.0)]
    np.testing.assert_array_equal(region.contains(points), [True, True, False, False, False])
    # Shrunk by 0.25 m on every side: 0.75 m along, 0.25 m across from the centre.
    np.testing.assert_array_equal(region.contains([(1.0, 2.8), (1.2, 2.0), (1.3, 2.0)], margin=0.25), [0, 1, 0])
    corners = region.corners()
    np.testing.assert_allclose(
        sorted(map(tuple, np.round(corners, 12))), [(0.5, 1.0), (0.5, 3.0), (1.5, 1.0), (1.5, 3.0)]
    )
    samples = region.sample(500, np.random.default_rng(0), margin=0.2)
    assert region.contains(samples, margin=0.2).all()
    assert np.ptp(samples[:, 1]) > 1.4 and np.ptp(samples[:, 0]) > 0.5  # spread over the shrunk 1.6 m x 0.6 m
    with pytest.raises(ValueError, match="length and width must be positive"):
        Rectangle(0.0, 0.0, 0.0, 1.0)
    with pytest.raises(ValueError, match="narrower than twice the margin"):
        region.sample(1, np.random.default_rng(0), margin=0.6)


def test_the_floor_grips_with_the_patch_added_last():
    world = World(box_room(6.0))
    world.friction_patches["wet"] = FrictionPatch(Rectangle(0.0, 0.0, 2.0, 2.0), 0.2)
    world.friction_patches["dusty"] = FrictionPatch(Rectangle(1.0, 0.0, 2.0, 2.0), 0.5)
    friction = world.friction_at([(-0.5, 0.0), (0.5, 0.0), (1.5, 0.0), (2.5, 0.0)], default=0.7)
    np.testing.assert_array_equal(friction, [0.2, 0.5, 0.5, 0.7])
    with pytest.raises(ValueError, match="friction must be a positive number"):
        FrictionPatch(Rectangle(0.0, 0.0, 1.0, 1.0), 0.0)
