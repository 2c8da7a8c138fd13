"""Grid edits: filled and cleared rectangles cell by cell, wall shifts by share and seed, and what the lidar sees."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import box_room

from localization.map import OccupancyGrid
from racesim.raycaster import SegmentRaycaster
from racesim.world import Rectangle, World
from racesim.world_edits import RegionEdit, WallShift, apply_edits, cells_in, wall_pieces


@pytest.fixture(scope="module")
def room():
    """2 m x 2 m free, 0.1 m cells, one wall cell around: cell ``(col, row)`` has its centre at
    ``(-1.05 + 0.1 col, -1.05 + 0.1 row)``."""
    return box_room(2.0, resolution=0.1)


def cells(mask):
    """The True cells of a mask as a set of ``(col, row)``."""
    rows, cols = np.nonzero(mask)
    return set(zip(cols.tolist(), rows.tolist(), strict=True))


def test_a_fill_occupies_exactly_the_cells_whose_centres_it_covers(room):
    # x in [0.0, 0.4], y in [-0.4, -0.2]: centres x = 0.05 ... 0.35 (cols 11-14), y = -0.35, -0.25 (rows 7, 8).
    filled = RegionEdit("fill", Rectangle(0.2, -0.3, 0.4, 0.2)).apply(room)
    assert cells(filled.occupied & ~room.occupied) == {(c, r) for c in range(11, 15) for r in (7, 8)}
    assert cells(filled.blocked ^ room.blocked) == cells(filled.occupied & ~room.occupied)
    assert filled.known.all() and room.free[7, 11]  # the original is untouched


def test_a_turned_rectangle_covers_the_turned_cells(room):
    # Turned by 90 degrees the 0.4 m length runs along y: x in [0, 0.1] (col 11), y in [-0.2, 0.2] (rows 9-12).
    upright = cells_in(room, Rectangle(0.05, 0.0, 0.4, 0.1, math.pi / 2))
    assert cells(upright) == {(11, r) for r in range(9, 13)}
    # A 0.15 m square turned by 45 degrees about the centre of cell (11, 11) is a diamond of half-diagonal
    # 0.106 m: it covers that centre and its four neighbours 0.1 m away, not the diagonal ones 0.14 m away.
    diamond = cells_in(room, Rectangle(0.05, 0.05, 0.15, 0.15, math.pi / 4))
    assert cells(diamond) == {(11, 11), (10, 11), (12, 11), (11, 10), (11, 12)}


def test_a_clear_frees_its_cells_and_undoes_a_fill(room):
    # The west wall's column 0 (centre x = -1.05) from y = -0.2 to 0.2: rows 9-12 open, a doorway.
    door = Rectangle(-1.05, 0.0, 0.1, 0.4)
    opened = RegionEdit("clear", door).apply(room)
    assert cells(opened.free & ~room.free) == {(0, r) for r in range(9, 13)}
    box = Rectangle(0.2, -0.3, 0.4, 0.2)
    undone = apply_edits(room, (RegionEdit("fill", box), RegionEdit("clear", box)))
    np.testing.assert_array_equal(undone.blocked, room.blocked)
    assert apply_edits(room, ()) is room


def test_a_rectangle_off_the_map_is_clipped(room):
    corner = cells_in(room, Rectangle(-1.1, -1.1, 0.4, 0.4))  # x, y in [-1.3, -0.9]: cols and rows 0-1
    assert cells(corner) == {(0, 0), (0, 1), (1, 0), (1, 1)}


def test_wall_pieces_are_cut_to_length_and_know_their_free_side(room):
    pieces = wall_pieces(room, 5)
    # The room's four 20-cell sides in pieces of 5 cells, each side's free space inwards.
    assert sorted(pieces.lengths.tolist()) == [5] * 16
    west = pieces.vertical & (pieces.line == 1)
    east = pieces.vertical & (pieces.line == 21)
    assert west.sum() == east.sum() == 4
    assert np.all(pieces.normal[west] == 1) and np.all(pieces.normal[east] == -1)


def test_shifting_a_share_of_the_walls_moves_that_share_into_the_free_space(room):
    shift = WallShift(fraction=0.25, shift=0.2, seed=1, piece=0.5)
    chosen = shift.chosen(room)
    assert chosen.lengths.sum() == 20  # a quarter of the 80 cells of wall, in four 5-cell pieces
    moved = shift.apply(room)
    grown = moved.blocked & ~room.blocked
    assert not (room.blocked & ~moved.blocked).any()
    assert 40 - 4 * 3 <= grown.sum() <= 40  # 20 cells x 2 deep, less what two pieces at a corner share
    # Every new blocked cell lies within 0.2 m of the old walls: in rows or columns 1-2 or 19-20.
    for col, row in cells(grown):
        assert min(col, row) in (1, 2) or max(col, row) in (19, 20)


def test_a_negative_shift_moves_walls_back_into_the_blocked_cells():
    thick = box_room(2.0, resolution=0.1, wall_cells=3)
    receded = WallShift(fraction=1.0, shift=-0.1).apply(thick)
    # Every side recedes one cell; the corners, behind no wall's face, stay: 400 + 4 x 20 free cells.
    assert receded.free.sum() == 480 and thick.free.sum() == 400


def test_the_same_seed_moves_the_same_walls():
    grid = box_room(4.0, resolution=0.05)
    occupied = grid.occupied.copy()
    for col, row in ((20, 20), (40, 50), (60, 30)):
        occupied[row : row + 6, col : col + 6] = True  # three 0.3 m pillars: pieces of 6 cells among those of 20
    grid = OccupancyGrid(occupied, grid.known, grid.resolution, grid.origin)
    total = wall_pieces(grid, 20).lengths.sum()
    assert total == 4 * 80 + 3 * 4 * 6
    first = WallShift(0.1, 0.1, seed=4).apply(grid)
    np.testing.assert_array_equal(first.blocked, WallShift(0.1, 0.1, seed=4).apply(grid).blocked)
    assert not np.array_equal(first.blocked, WallShift(0.1, 0.1, seed=5).apply(grid).blocked)
    for seed in range(5):
        moved = WallShift(0.1, 0.1, seed=seed).chosen(grid).lengths.sum()
        assert 0.1 * total <= moved < 0.1 * total + 20  # at least the share, over by less than one 1 m piece


def test_ten_percent_of_the_stata_walls(stata_map):
    moved = WallShift(0.1, 0.3).chosen(stata_map).lengths.sum()
    total = wall_pieces(stata_map, 20).lengths.sum()
    assert 0.1 <= moved / total < 0.1 + 20 / total


def test_bad_edits_are_refused(room):
    with pytest.raises(ValueError, match="less than half a cell"):
        WallShift(0.1, 0.04).apply(room)
    with pytest.raises(ValueError, match="fraction must lie in"):
        WallShift(1.5, 0.3)
    with pytest.raises(ValueError, match="kind must be one of"):
        RegionEdit("paint", Rectangle(0.0, 0.0, 1.0, 1.0))


def test_the_lidar_sees_an_added_box_where_the_edit_put_it():
    grid = box_room(4.0, resolution=0.05)  # free over [-2, 2]; cell edges at multiples of 0.05 m
    # A 0.4 m box centred 1 m ahead: its cells' centres 0.825 ... 1.175, its west face at x = 0.8 m.
    world = World(RegionEdit("fill", Rectangle(1.0, 0.0, 0.4, 0.4)).apply(grid))
    raycaster = SegmentRaycaster(world.segments, depth=world.wall_depth)
    ranges = raycaster.cast(np.zeros((2, 2)), np.array([0.0, math.pi / 2]), 10.0)
    # The face plus half a cell (the filter's ray convention); the north wall is where it was.
    np.testing.assert_allclose(ranges, [0.8 + 0.025, 2.0 + 0.025], atol=1e-9)
    assert grid.is_free([1.0, 0.0]) and not world.grid.is_free([1.0, 0.0])
