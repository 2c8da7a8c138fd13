"""The lookup method's two layouts: the memory cap that picks one, the lane table against the per-cell table and
``exact``, their caches, and the synthetic maze the benchmarks use."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from localization.bench.synthetic_map import maze_map
from localization.cell_table import CellTable
from localization.lane_table import LaneTable
from localization.map import OccupancyGrid
from localization.raycast import LookupRangeMethod, range_method

BINS = 120  # 3 degrees apart: quick to build, and the error statistics below are those of 500 bins scaled up


@pytest.fixture
def private_lookup_cache(tmp_path, monkeypatch):
    """Keep the tables of these small maps out of the user's cache."""
    monkeypatch.setenv("LOCALIZATION_CACHE_DIR", str(tmp_path / "lookup-cache"))


@pytest.fixture(scope="module")
def furnished_room():
    """A 6 m room at 0.05 m with two pillars, a wall with a doorway and a staircase of cells, turned by 0.3 rad."""
    occupied = np.zeros((120, 120), dtype=bool)
    occupied[[0, -1], :] = occupied[:, [0, -1]] = True
    occupied[30:40, 30:40] = True
    occupied[70:90, 60:66] = True
    occupied[20:100, 95] = True
    occupied[55:62, 95] = False
    for i in range(20, 60):
        occupied[80 + (i - 20) // 2, i] = True
    return OccupancyGrid(occupied, np.ones_like(occupied), 0.05, [-3.0, -3.0, 0.3], name="furnished_room")


def lookup(grid, max_memory_mb, **options):
    return LookupRangeMethod(grid, max_range=8.0, theta_discretization=BINS, max_memory_mb=max_memory_mb, **options)


def test_the_memory_cap_picks_the_layout_and_bounds_it(furnished_room, private_lookup_cache):
    cells_bytes = CellTable.bytes_needed(furnished_room, BINS)
    assert cells_bytes == int(furnished_room.free.sum()) * BINS * 2 + 120 * 120 * 4
    cells = lookup(furnished_room, max_memory_mb=cells_bytes / 1e6)
    assert cells.table.kind == "cells" and cells.nbytes == cells_bytes
    lanes = lookup(furnished_room, max_memory_mb=cells_bytes / 1e6 - 0.01)
    assert lanes.table.kind == "lanes" and lanes.nbytes <= cells_bytes - 10_000
    counts = LaneTable.count_runs(furnished_room, BINS)
    assert lanes.nbytes == LaneTable.bytes_needed(furnished_room, counts) < cells_bytes / 5
    with pytest.raises(ValueError, match=r"needs 3\.3 MB as rows per free cell and 0\.4 MB as lanes.*0\.01 MB allowed"):
        lookup(furnished_room, max_memory_mb=0.01)
    with pytest.raises(ValueError, match="lookup_max_memory"):
        lookup(furnished_room, max_memory_mb=0.01)


def test_lanes_are_exact_along_the_grid_axes(furnished_room, private_lookup_cache):
    """Along the grid's axes the lanes are the rows and columns of cells: any start point gives the exact range."""
    lanes = lookup(furnished_room, max_memory_mb=0.5)
    exact = range_method(furnished_room, "exact", max_range=8.0)
    poses = furnished_room.sample_free_poses(3000, np.random.default_rng(1))
    poses[:, 2] = furnished_room.origin[2]  # headings along the grid's x axis
    axes = np.array([0.0, np.pi / 2, np.pi, -np.pi / 2])
    np.testing.assert_allclose(lanes.ranges(poses, axes), exact.ranges(poses, axes), atol=1e-6, rtol=0)


def test_lanes_match_the_per_cell_table_within_the_snapping_error(furnished_room, private_lookup_cache):
    """Both layouts snap a beam to the nearest heading bin; the cells move its start to the cell centre (up to
    0.71 cell), the lanes to the lane's centre line (up to 0.5 cell across the beam). Against exact the lanes are as
    accurate as the cells, and they agree with the cells to within the snapping."""
    cells = lookup(furnished_room, max_memory_mb=100.0)
    lanes = lookup(furnished_room, max_memory_mb=0.5)
    exact = range_method(furnished_room, "exact", max_range=8.0)
    poses = furnished_room.sample_free_poses(3000, np.random.default_rng(2))
    angles = np.linspace(-np.pi, np.pi, 60, endpoint=False) + 0.01
    truth = exact.ranges(poses, angles)
    cell_ranges, lane_ranges = cells.ranges(poses, angles), lanes.ranges(poses, angles)
    resolution = furnished_room.resolution
    cell_error = np.abs(cell_ranges - truth) / resolution
    lane_error = np.abs(lane_ranges - truth) / resolution
    assert np.median(lane_error) <= np.median(cell_error)  # 0.19 against 0.36 cells
    assert np.percentile(lane_error, 95) <= 1.05 * np.percentile(cell_error, 95)  # 2.4 against 2.5 cells
    assert lane_error.mean() <= 1.05 * cell_error.mean()  # grazing beams and corners make the tail
    difference = np.abs(lane_ranges - cell_ranges) / resolution
    assert np.median(difference) <= 0.5 and np.mean(difference <= 1.0) >= 0.85


def test_both_layouts_give_zero_from_blocked_and_outside_starts(furnished_room, private_lookup_cache):
    starts = furnished_room.grid_to_world(np.array([[35.5, 35.5], [0.5, 60.5], [-4.0, 60.0], [60.0, 130.0]]))
    poses = np.column_stack([starts, np.zeros(4)])
    for max_memory_mb in (100.0, 0.5):
        assert lookup(furnished_room, max_memory_mb).ranges(poses, [0.0, 1.0, 2.0]).tolist() == [[0.0] * 3] * 4


def test_the_lane_table_is_cached_on_disk_and_rebuilt_when_damaged(furnished_room, private_lookup_cache):
    first = lookup(furnished_room, max_memory_mb=0.5)
    assert not first.loaded_from_cache and first.cache_path.name.endswith("_lanes.npz")
    second = lookup(furnished_room, max_memory_mb=0.5)
    assert second.loaded_from_cache and second.build_seconds == 0.0
    np.testing.assert_array_equal(second.table.runs, first.table.runs)
    np.testing.assert_array_equal(second.table.offsets, first.table.offsets)
    whole = first.cache_path.read_bytes()
    for damaged in (b"not a numpy file", whole[: len(whole) // 2]):  # garbage, and a file cut short
        first.cache_path.write_bytes(damaged)
        rebuilt = lookup(furnished_room, max_memory_mb=0.5)
        assert not rebuilt.loaded_from_cache
        np.testing.assert_array_equal(rebuilt.table.runs, first.table.runs)
    with pytest.raises(ValueError, match=r"0\.3 MB allowed"):  # a cached table above the cap is refused too
        lookup(furnished_room, max_memory_mb=0.3)


def test_on_a_maze_the_lanes_take_a_tenth_of_the_rows(private_lookup_cache):
    maze = maze_map(400)
    cells_bytes = CellTable.bytes_needed(maze, 500)
    lanes = LookupRangeMethod(maze, max_range=10.0, max_memory_mb=cells_bytes / 1e6 / 10)
    assert lanes.table.kind == "lanes" and lanes.nbytes <= cells_bytes / 10


def test_the_maze_is_one_seeded_region_of_long_corridors():
    maze = maze_map(800, seed=3)
    free = maze.free
    assert free.shape == (800, 800) and maze.resolution == 0.05
    assert ndimage.label(free)[1] == 1  # every corridor reaches every other
    assert 0.55 <= free.mean() <= 0.7
    assert not free[:16].any() and not free[:, :16].any()  # walled at the edges
    np.testing.assert_array_equal(maze_map(800, seed=3).free, free)
    assert not np.array_equal(maze_map(800, seed=4).free, free)
    # The rows opened end to end: a free line of cells spans the maze.
    assert free.all(axis=1).sum() == 0 and free[:, 16:-16].all(axis=1).any()
    with pytest.raises(ValueError, match="size_cells"):
        maze_map(100)
