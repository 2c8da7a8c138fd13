"""Ray casting: analytic cases on maps built in code, and agreement of every method with ``exact`` on Stata."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import box_room

from localization.map import OccupancyGrid
from localization.raycast import RANGE_METHODS, LookupRangeMethod, range_method

AXIS_ANGLES = np.array([0.0, np.pi / 2, np.pi, -np.pi / 2])


@pytest.fixture
def private_lookup_cache(tmp_path, monkeypatch):
    """Keep lookup tables of the small test maps out of the user's cache."""
    monkeypatch.setenv("LOCALIZATION_CACHE_DIR", str(tmp_path / "lookup-cache"))


@pytest.fixture(scope="module")
def stata_lookup(stata_map):
    """The Stata lookup table at the lab's 500 bins, built once (or loaded from the user's cache)."""
    return range_method(stata_map, "lookup", theta_discretization=500)


@pytest.mark.parametrize("name", RANGE_METHODS)
@pytest.mark.parametrize("origin_yaw", [0.0, np.pi / 2, 3.14])
def test_centre_of_a_10m_box_sees_the_centres_of_its_wall_cells(name, origin_yaw, private_lookup_cache):
    grid = box_room(10.0, origin_yaw=origin_yaw)
    options = {"theta_discretization": 40} if name == "lookup" else {}  # bins 9 degrees apart: quick to build
    method = range_method(grid, name, max_range=8.0, **options)
    # Headings are world headings: the box's walls stay where they are whatever the grid's yaw.
    poses = np.array([[0.0, 0.0, origin_yaw], [0.0, 0.0, origin_yaw + 0.3]])
    ranges = method.ranges(poses, AXIS_ANGLES)
    assert ranges.shape == (2, 4)
    # A beam enters the one-cell walls 5 m away and reaches half a cell further: the wall cells' centres. The
    # lookup and the lab's simulator start from the cell centre (this pose is a cell corner) and bin headings.
    half_cell = grid.resolution / 2
    binned = name in ("lookup", "scan_simulator_2d")
    np.testing.assert_allclose(ranges[0], 5.0 + half_cell, rtol=0, atol=grid.resolution if binned else 1e-9)
    # 0.3 rad off the axes every beam enters its wall at 5 / cos(0.3).
    expected = 5.0 / np.cos(0.3) + half_cell
    np.testing.assert_allclose(ranges[1], expected, rtol=0, atol=2 * grid.resolution if binned else 1e-9)


def corridor(length_m=8.0, width_m=2.0, resolution=0.05):
    """A corridor along +x from (0, 0) to (length_m, width_m), walled on all four sides by one cell."""
    nx, ny = round(length_m / resolution), round(width_m / resolution)
    occupied = np.ones((ny + 2, nx + 2), dtype=bool)
    occupied[1:-1, 1:-1] = False
    return OccupancyGrid(occupied, np.ones_like(occupied), resolution, [-resolution, -resolution, 0.0])


@pytest.mark.parametrize("name", ["exact", "ray_marching"])
def test_rays_along_a_corridor_hit_where_the_geometry_says(name):
    grid = corridor()
    method = range_method(grid, name, max_range=20.0)
    x0, y0 = 0.5, 0.7
    angle = 0.2  # towards the far side wall at y = 2
    ranges = method.ranges([x0, y0, 0.0], [0.0, angle, -angle, np.pi])
    # Where each beam enters a wall, plus half a cell along the beam.
    expected = np.array([8.0 - x0, (2.0 - y0) / np.sin(angle), y0 / np.sin(angle), x0]) + grid.resolution / 2
    np.testing.assert_allclose(ranges[0], expected, rtol=0, atol=1e-9)


@pytest.mark.parametrize("name", RANGE_METHODS)
def test_max_range_edges_and_blocked_starts(name, private_lookup_cache):
    free = np.zeros((100, 100), dtype=bool)
    free[0, 0] = True  # one occupied cell in a corner, everything else free
    grid = OccupancyGrid(free, np.ones_like(free), 0.1, [0.0, 0.0, 0.0])
    method = range_method(grid, name, max_range=3.0)
    poses = np.array(
        [
            [5.05, 5.05, 0.0],  # open space, far from everything
            [9.55, 5.05, 0.0],  # 0.45 m from the map's right edge: the outside counts as blocked
            [0.05, 0.05, 0.0],  # in the occupied cell
            [-1.0, 5.0, 0.0],  # off the map
        ]
    )
    ranges = method.ranges(poses, [0.0, np.pi / 2])
    assert ranges[0].tolist() == pytest.approx([3.0, 3.0], abs=1e-3)
    assert ranges[1, 0] == pytest.approx(0.45 + 0.05, abs=0.1 if name == "lookup" else 1e-5)  # half a cell past
    assert ranges[1, 1] == pytest.approx(3.0, abs=1e-3)
    assert ranges[2].tolist() == [0.0, 0.0]
    assert ranges[3].tolist() == [0.0, 0.0]


def test_unknown_cells_block_rays_unless_told_otherwise():
    occupied = np.zeros((20, 20), dtype=bool)
    known = np.ones((20, 20), dtype=bool)
    known[:, 10:] = False  # right half unknown
    as_wall = OccupancyGrid(occupied, known, 0.1, [0.0, 0.0, 0.0])
    as_free = OccupancyGrid(occupied, known, 0.1, [0.0, 0.0, 0.0], unknown_is_occupied=False)
    pose = [0.55, 1.05, 0.0]
    # Half a cell past the first unknown cell, or past the map's edge.
    assert range_method(as_wall, "exact", 5.0).ranges(pose, [0.0])[0, 0] == pytest.approx(0.45 + 0.05)
    assert range_method(as_free, "exact", 5.0).ranges(pose, [0.0])[0, 0] == pytest.approx(1.45 + 0.05)


def test_ray_marching_matches_exact_on_stata(stata_map):
    """Marching finds the same first blocked cell and measures from where the ray enters it, as exact does."""
    rng = np.random.default_rng(7)
    poses = stata_map.sample_free_poses(3000, rng)
    angles = np.linspace(-2.355, 2.355, 100)
    exact = range_method(stata_map, "exact").ranges(poses, angles)
    marching = range_method(stata_map, "ray_marching").ranges(poses, angles)
    np.testing.assert_allclose(marching, exact, rtol=0, atol=1e-6)  # 4e-8 m measured


def test_lookup_is_exact_at_cell_centres_and_bin_headings_on_stata(stata_map, stata_lookup):
    rng = np.random.default_rng(8)
    lookup = stata_lookup
    poses = stata_map.sample_free_poses(3000, rng)
    centres = stata_map.cell_to_world(stata_map.world_to_cell(poses[:, :2]))
    bin_width = 2 * np.pi / 500
    headings = np.round((poses[:, 2] - stata_map.origin[2]) / bin_width) * bin_width + stata_map.origin[2]
    snapped = np.column_stack([centres, headings])
    angles = np.arange(-60, 61) * bin_width  # whole bins, so every beam lands on a bin heading
    exact = range_method(stata_map, "exact").ranges(snapped, angles)
    np.testing.assert_allclose(lookup.ranges(snapped, angles), exact, atol=lookup.table.quantum, rtol=0)


def test_lookup_error_on_stata_is_the_discretization_error(stata_map, stata_lookup):
    """Off the cell centres and bin headings the error is what snapping to them costs, except at grazing walls."""
    rng = np.random.default_rng(9)
    lookup = stata_lookup
    poses = stata_map.sample_free_poses(3000, rng)
    angles = np.linspace(-2.355, 2.355, 100)
    exact = range_method(stata_map, "exact").ranges(poses, angles)
    error = np.abs(lookup.ranges(poses, angles) - exact)
    # Snapping moves the ray start by up to half a cell diagonal and its heading by half a bin.
    bound = stata_map.resolution * np.sqrt(0.5) + exact * (np.pi / 500) + lookup.table.quantum
    within = error <= bound
    assert np.median(error) <= stata_map.resolution / 2
    assert within.mean() >= 0.9


def test_lookup_table_is_cached_on_disk_and_rebuilt_when_damaged(private_lookup_cache):
    grid = box_room(3.0, resolution=0.1)
    first = LookupRangeMethod(grid, max_range=5.0, theta_discretization=64)
    assert not first.loaded_from_cache and first.cache_path.is_file()
    second = LookupRangeMethod(grid, max_range=5.0, theta_discretization=64)
    assert second.loaded_from_cache
    np.testing.assert_array_equal(np.asarray(second.table.rows), first.table.rows)
    other_bins = LookupRangeMethod(grid, max_range=5.0, theta_discretization=32)
    assert other_bins.cache_path != first.cache_path and not other_bins.loaded_from_cache
    first.cache_path.write_bytes(b"not a numpy file")
    rebuilt = LookupRangeMethod(grid, max_range=5.0, theta_discretization=64)
    assert not rebuilt.loaded_from_cache
    np.testing.assert_array_equal(rebuilt.table.rows, first.table.rows)


def test_bad_arguments_are_named(private_lookup_cache):
    grid = box_room(2.0)
    with pytest.raises(ValueError, match="unknown range method 'bresenham'"):
        range_method(grid, "bresenham")
    with pytest.raises(ValueError, match="max_range"):
        range_method(grid, "exact", max_range=0.0)
    with pytest.raises(ValueError, match="theta_discretization"):
        range_method(grid, "lookup", theta_discretization=0)
    with pytest.raises(ValueError, match="theta_discretization"):
        range_method(grid, "scan_simulator_2d", theta_discretization=2.5)
    with pytest.raises(ValueError, match="epsilon"):
        range_method(grid, "scan_simulator_2d", epsilon=-0.01)


@pytest.mark.parametrize("name", RANGE_METHODS)
def test_shapes_for_single_and_empty_inputs(name, private_lookup_cache):
    method = range_method(box_room(2.0), name, max_range=2.0)
    assert method.ranges([0.0, 0.0, 0.0], [0.0, 1.0, 2.0]).shape == (1, 3)
    assert method.ranges(np.zeros((0, 3)), [0.0]).shape == (0, 1)
