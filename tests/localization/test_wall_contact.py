"""Map-aware motion: a move into a wall (of base_link or of the lidar ahead of it) is not made."""

from __future__ import annotations

import math

import numpy as np
from conftest import box_room

from localization.wall_contact import _offsets, stop_at_walls

# The 10 m box room's free interior spans [-5, 5] m on both axes.


def moved(previous, step):
    return np.asarray(previous, dtype=float) + np.asarray(step, dtype=float)


def test_a_move_into_the_wall_is_undone_and_a_free_one_kept():
    grid = box_room()
    previous = np.array([[4.9, 0.0, 0.0], [0.0, 0.0, 0.0]])
    after = moved(previous, [[0.2, 0.0, 0.1], [0.2, 0.0, 0.1]])
    assert stop_at_walls(previous, after, grid, ()) == 1
    # The first keeps its new heading (clear at its old place), the second moves freely.
    np.testing.assert_array_equal(after, [[4.9, 0.0, 0.1], [0.2, 0.0, 0.1]])


def test_the_lidar_ahead_of_the_particle_must_stay_in_free_space():
    grid = box_room()
    previous = np.array([[4.6, 0.0, 0.0], [4.6, 0.0, 0.0], [4.8, 0.0, math.pi / 2], [4.6, 0.0, math.pi / 2]])
    # +0.1 m: lidar at 4.975 m, free; +0.2 m: lidar at 5.075 m, in the wall. Turning east at x = 4.8 puts the lidar
    # at 5.075 m even without the move: the old pose is kept; at x = 4.6 the turn alone is clear and is kept.
    steps = [[0.1, 0.0, 0.0], [0.2, 0.0, 0.0], [0.1, 0.0, -math.pi / 2], [0.3, 0.0, -math.pi / 2]]
    after = moved(previous, steps)
    assert stop_at_walls(previous, after, grid, (0.275,)) == 3
    np.testing.assert_allclose(after, [[4.7, 0.0, 0.0], [4.6, 0.0, 0.0], [4.8, 0.0, math.pi / 2], [4.6, 0.0, 0.0]])


def test_off_the_map_and_non_finite_moves_are_undone_and_a_particle_already_in_a_wall_may_leave():
    grid = box_room()
    previous = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [5.02, 0.0, math.pi]])
    after = np.array([[100.0, 0.0, 0.0], [math.nan, 0.0, 0.0], [4.5, 0.0, math.pi]])
    assert stop_at_walls(previous, after, grid, ()) == 2
    np.testing.assert_array_equal(after, [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [4.5, 0.0, math.pi]])


def test_a_rotated_map_frame_is_honoured():
    grid = box_room(origin_yaw=0.7)  # the same room turned 0.7 rad about the map origin
    c, s = math.cos(0.7), math.sin(0.7)
    previous = np.zeros((2, 3))
    # 4.9 m along the room's own x axis is inside; 5.1 m is in its wall (4.9 and 5.1 m along the world's x axis
    # would both be inside the turned room).
    after = np.array([[4.9 * c, 4.9 * s, 0.0], [5.1 * c, 5.1 * s, 0.0]])
    assert stop_at_walls(previous, after, grid, ()) == 1
    np.testing.assert_allclose(after, [[4.9 * c, 4.9 * s, 0.0], [0.0, 0.0, 0.0]])


def test_the_front_and_the_back_of_the_body_must_stay_in_free_space():
    grid = box_room()
    # Front 0.45 m ahead, back 0.13 m behind: at x = 4.5 heading east the front is at 4.95 (free), at 4.6 at 5.05.
    previous = np.array([[4.4, 0.0, 0.0], [4.4, 0.0, 0.0], [-4.8, 0.0, 0.0]])
    after = moved(previous, [[0.1, 0.0, 0.0], [0.2, 0.0, 0.0], [-0.1, 0.0, 0.0]])  # the last one reverses
    assert stop_at_walls(previous, after, grid, (0.275, 0.45, -0.13)) == 2
    np.testing.assert_allclose(after, [[4.5, 0.0, 0.0], [4.4, 0.0, 0.0], [-4.8, 0.0, 0.0]])


def test_the_points_are_built_once_per_offsets_and_any_sequence_of_offsets_is_taken():
    points = _offsets((0.45, 0.275, 0.45, -0.13))
    np.testing.assert_array_equal(points, [-0.13, 0.0, 0.275, 0.45])  # base_link added, sorted, once each
    assert not points.flags.writeable and _offsets((0.45, 0.275, 0.45, -0.13)) is points
    grid = box_room()
    previous = np.array([[4.4, 0.0, 0.0], [4.4, 0.0, 0.0], [-4.8, 0.0, 0.0]])
    step = [[0.1, 0.0, 0.0], [0.2, 0.0, 0.0], [-0.1, 0.0, 0.0]]
    from_tuple, from_list = moved(previous, step), moved(previous, step)
    assert stop_at_walls(previous, from_tuple, grid, (0.45, -0.13)) == 2
    assert stop_at_walls(previous, from_list, grid, [0.45, -0.13]) == 2
    np.testing.assert_array_equal(from_list, from_tuple)
    count = stop_at_walls(np.zeros((0, 3)), np.zeros((0, 3)), grid, (0.45,))
    assert type(count) is int and count == 0
