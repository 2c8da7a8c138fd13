"""Segment ray casting: analytic cases, a brute-force reference, the grid-walk reference that the lidar's sweep is
checked against bit for bit, and agreement with the filter's grid caster."""

from __future__ import annotations

import math

import grid_walk_reference as walk
import numpy as np
import pytest

from localization.map import load_map
from localization.raycast import range_method
from racesim.lidar import LidarConfig
from racesim.raycaster import (
    LINE_TOLERANCE,
    PARALLEL_TOLERANCE,
    SEGMENT_END_TOLERANCE,
    SegmentRaycaster,
    _coarse_atan2,
)
from racesim.world import wall_segments

AXES = np.array([-np.pi / 2, 0.0, np.pi / 2, np.pi])
"""The four axis directions, evenly spaced and increasing, as :meth:`SegmentRaycaster.sweep` takes beams."""


def square(half=5.0):
    """The four walls of a square of side ``2 * half`` centred on the origin, corners shared exactly."""
    h = half
    return np.array([[-h, -h, h, -h], [h, -h, h, h], [h, h, -h, h], [-h, h, -h, -h]], dtype=float)


def box_edges(x0, y0, x1, y1):
    """The four edges of an axis-aligned box, as segments."""
    return np.array([[x0, y0, x1, y0], [x1, y0, x1, y1], [x1, y1, x0, y1], [x0, y1, x0, y0]], dtype=float)


def brute_force(origins, headings, segments, max_range):
    """Every ray against every segment, vectorised, with the hit rules of the module docstring."""
    c = np.cos(headings)[:, None]
    s = np.sin(headings)[:, None]
    ax, ay = segments[None, :, 0], segments[None, :, 1]
    ex, ey = segments[None, :, 2] - ax, segments[None, :, 3] - ay
    wx, wy = ax - origins[:, :1], ay - origins[:, 1:]
    denom = c * ey - s * ex
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (wx * ey - wy * ex) / denom
        u = (wx * s - wy * c) / denom
    tol = SEGMENT_END_TOLERANCE
    parallel = np.abs(denom) <= PARALLEL_TOLERANCE * (np.abs(ex) + np.abs(ey))
    crossing = ~parallel & (t >= 0) & (u >= -tol) & (u <= 1 + tol)
    # Parallel rays hit a segment on their own line at its nearest point ahead.
    ta, tb = wx * c + wy * s, (wx + ex) * c + (wy + ey) * s
    distance_a, distance_b = np.abs(wx * s - wy * c), np.abs(wx * s - wy * c - denom)
    on_line = (distance_a <= LINE_TOLERANCE) & (distance_b <= LINE_TOLERANCE)
    collinear = parallel & on_line & ((ta >= 0) | (tb >= 0))
    t_collinear = np.maximum(np.minimum(ta, tb), 0.0)
    t = np.where(crossing, t, np.where(collinear, t_collinear, np.inf))
    nearest = t.min(axis=1) if segments.shape[0] else np.full(origins.shape[0], np.inf)
    return np.where(nearest <= max_range, nearest, np.inf)


def random_segments(rng, count, extent=10.0, max_length=6.0):
    """Segments with random midpoints in ``[-extent, extent]^2``, random directions and lengths up to max_length."""
    mid = rng.uniform(-extent, extent, (count, 2))
    half = rng.uniform(0.05, max_length / 2, count)[:, None]
    angle = rng.uniform(-np.pi, np.pi, count)
    d = np.column_stack([np.cos(angle), np.sin(angle)]) * half
    return np.column_stack([mid - d, mid + d])


def test_centre_of_a_10m_square_sees_each_wall_at_5m():
    caster = SegmentRaycaster(square(), cell_size=0.5)
    ranges = caster.sweep(np.zeros(3), AXES, max_range=20.0)
    np.testing.assert_allclose(ranges, 5.0, rtol=0, atol=1e-12)
    # Turned by 30 degrees, every beam meets its wall obliquely.
    angle = math.radians(30.0)
    ranges = caster.sweep(np.array([0.0, 0.0, angle]), AXES, max_range=20.0)
    np.testing.assert_allclose(ranges, 5.0 / math.cos(angle), rtol=0, atol=1e-12)
    # From an off-centre point the four walls are at different distances.
    ranges = caster.sweep(np.array([1.0, -2.0, 0.0]), AXES, max_range=20.0)
    np.testing.assert_allclose(ranges, [3.0, 4.0, 7.0, 6.0], rtol=0, atol=1e-12)


def test_cast_takes_one_origin_per_ray():
    caster = SegmentRaycaster(square(), cell_size=0.5)
    origins = np.array([[0.0, 0.0], [4.0, 0.0], [0.0, -4.5], [-1.0, 1.0]])
    headings = np.array([0.0, 0.0, -np.pi / 2, np.pi])
    np.testing.assert_allclose(caster.cast(origins, headings, 20.0), [5.0, 1.0, 0.5, 4.0], rtol=0, atol=1e-12)


def test_rays_exactly_along_a_wall_line_hit_its_nearest_point():
    caster = SegmentRaycaster(square(), cell_size=0.5)
    origins = np.array([[-8.0, -5.0], [-5.0, -8.0], [8.0, 5.0], [5.0, 9.0]])
    headings = np.array([0.0, np.pi / 2, np.pi, -np.pi / 2])
    # Each ray runs along a wall's line from outside and meets the square at its corner, 3 or 4 m ahead.
    np.testing.assert_allclose(caster.cast(origins, headings, 20.0), [3.0, 3.0, 3.0, 4.0], rtol=0, atol=1e-12)
    # A lone segment on the ray's line: hit at its near end from either side, missed when behind the ray.
    lone = SegmentRaycaster(np.array([[2.0, 0.0, 3.0, 0.0]]), cell_size=0.5)
    origins = np.array([[0.0, 0.0], [5.0, 0.0], [0.0, 0.0], [2.5, 0.0]])
    headings = np.array([0.0, np.pi, np.pi, 0.0])
    assert lone.cast(origins, headings, 20.0).tolist() == [2.0, 2.0, np.inf, 0.0]


def test_rays_through_corners_and_joints_do_not_slip_between_segments():
    caster = SegmentRaycaster(square(), cell_size=0.5)
    diagonals = np.array([-3 * np.pi / 4, -np.pi / 4, np.pi / 4, 3 * np.pi / 4])
    corner = 5.0 * math.sqrt(2.0)
    np.testing.assert_allclose(caster.sweep(np.zeros(3), diagonals, 20.0), corner, rtol=0, atol=1e-12)
    # Nudged by a few ulps either way, the rays still land on one of the two walls at the corner.
    nudges = np.array([-4e-16, -1e-16, 0.0, 1e-16, 4e-16])
    headings = (diagonals[:, None] + nudges).ravel()
    ranges = caster.cast(np.zeros((headings.size, 2)), headings, 20.0)
    np.testing.assert_allclose(ranges, corner, rtol=1e-12)
    # A wall split in two pieces that meet where the beam lands.
    split = np.array([[-5.0, 5.0, 0.0, 5.0], [0.0, 5.0, 5.0, 5.0], [0.3, -1.0, 0.3, 1.0]])
    pieces = SegmentRaycaster(split, cell_size=0.5)
    up = np.array([np.pi / 2])
    assert pieces.cast(np.zeros((1, 2)), up, 20.0)[0] == pytest.approx(5.0, abs=1e-12)
    assert pieces.cast(np.array([[0.3, 0.0]]), up, 20.0)[0] == 0.0  # starts on a segment


def test_rays_aimed_at_the_shared_end_of_two_segments_always_hit_it():
    """Rounding puts the aim point a hair off either segment's end; the end tolerance closes the gap."""
    rng = np.random.default_rng(1)
    misses = 0
    for _ in range(400):
        apex = rng.uniform(-5.0, 5.0, 2)
        legs = apex + rng.uniform(-3.0, 3.0, (2, 2))
        caster = SegmentRaycaster(np.array([[*legs[0], *apex], [*apex, *legs[1]]]), cell_size=0.5)
        origin = rng.uniform(-10.0, 10.0, 2)
        aim = apex - origin
        r = caster.cast(origin[None], np.array([math.atan2(aim[1], aim[0])]), 50.0)[0]
        misses += not math.isfinite(r)
        assert r <= math.hypot(*aim) * (1 + 1e-9)
    assert misses == 0


def test_a_long_segment_hit_beyond_the_current_cell_does_not_hide_a_nearer_one():
    # The long segment crosses the ray's first cell but meets the ray at x = 1.7; the short one stands at x = 1.
    segments = np.array([[0.2, 0.45, 3.2, 0.05], [1.0, 0.2, 1.0, 0.3]])
    for cell_size in (0.5, 0.3, 5.0):
        caster = SegmentRaycaster(segments, cell_size=cell_size)
        assert caster.cast(np.array([[0.0, 0.25]]), np.array([0.0]), 10.0)[0] == pytest.approx(1.0, abs=1e-12)
        assert caster.cast(np.array([[1.2, 0.25]]), np.array([0.0]), 10.0)[0] == pytest.approx(0.5, abs=1e-12)


def test_circle_obstacles():
    caster = SegmentRaycaster(square(), cell_size=0.5)
    circles = np.array([[3.0, 0.0, 0.5]])
    tangent = math.asin(0.5 / 3.0)
    headings = np.array([0.0, np.pi, np.pi / 2, tangent - 1e-9, tangent + 1e-6])
    ranges = caster.cast(np.zeros((5, 2)), headings, 20.0, circles=circles)
    # Straight at the circle: d - r; away from it: the wall; just inside the tangent: about the tangent's length;
    # just outside it: the wall behind.
    assert ranges[:3].tolist() == pytest.approx([2.5, 5.0, 5.0], abs=1e-12)
    assert ranges[3] == pytest.approx(math.sqrt(3.0**2 - 0.5**2), abs=1e-4)
    assert ranges[4] == pytest.approx(5.0 / math.cos(headings[4]), abs=1e-12)
    # From inside the circle every ray returns 0.
    inside = caster.sweep(np.array([3.2, 0.1, 0.0]), AXES, 20.0, circles=circles)
    assert inside.tolist() == [0.0, 0.0, 0.0, 0.0]
    # A circle behind a wall is not seen, and one beyond max_range gives inf.
    far = np.array([[7.0, 0.0, 0.5]])
    east = np.zeros((1, 2)), np.array([0.0])
    assert caster.cast(*east, 20.0, circles=far)[0] == pytest.approx(5.0, abs=1e-12)
    open_space = SegmentRaycaster(np.empty((0, 4)))
    assert open_space.cast(*east, 6.0, circles=far)[0] == np.inf
    assert open_space.cast(*east, 7.0, circles=far)[0] == pytest.approx(6.5, abs=1e-12)
    assert open_space.sweep(np.zeros(3), AXES, 7.0, circles=far).tolist() == [np.inf, 6.5, np.inf, np.inf]


def test_a_box_obstacle_given_as_four_edges():
    caster = SegmentRaycaster(square(), cell_size=0.5)
    box = box_edges(2.0, -0.5, 3.0, 0.5)
    ranges = caster.sweep(np.zeros(3), AXES, 20.0, extra_segments=box)
    np.testing.assert_allclose(ranges, [5.0, 2.0, 5.0, 5.0], rtol=0, atol=1e-12)
    # From above, the beam meets the box's top face; from its own line, the box's corner.
    above = caster.cast(np.array([[2.5, 3.0], [0.0, 0.5]]), np.array([-np.pi / 2, 0.0]), 20.0, extra_segments=box)
    np.testing.assert_allclose(above, [2.5, 2.0], rtol=0, atol=1e-12)
    both = caster.sweep(np.zeros(3), AXES, 20.0, circles=[[0.0, 2.0, 1.0]], extra_segments=box)
    np.testing.assert_allclose(both, [5.0, 2.0, 1.0, 5.0], rtol=0, atol=1e-12)


def test_max_range_gives_inf_beyond_and_keeps_hits_at_it():
    caster = SegmentRaycaster(square(), cell_size=0.5)
    assert caster.sweep(np.zeros(3), AXES, max_range=5.0).tolist() == [5.0, 5.0, 5.0, 5.0]
    assert caster.sweep(np.zeros(3), AXES, max_range=4.999).tolist() == [np.inf] * 4
    mixed = caster.sweep(np.array([1.0, -2.0, 0.0]), AXES, max_range=4.5)
    assert mixed.tolist() == pytest.approx([3.0, 4.0, np.inf, np.inf])
    # Leaving the indexed area without a hit is inf too, whatever max_range.
    one_wall = SegmentRaycaster(np.array([[1.0, -1.0, 1.0, 1.0]]), cell_size=0.5)
    both_ways = np.array([0.0, np.pi])
    assert one_wall.sweep(np.zeros(3), both_ways, 1e6).tolist() == [1.0, np.inf]
    assert one_wall.cast(np.zeros((2, 2)), both_ways, 1e6).tolist() == [1.0, np.inf]


@pytest.mark.parametrize("cell_size", [0.1, 0.5, 1.3, 50.0])
def test_agrees_with_the_brute_force_reference_on_random_rays(cell_size):
    rng = np.random.default_rng(7)
    segments = random_segments(rng, 300)
    caster = SegmentRaycaster(segments, cell_size=cell_size)
    # Some origins outside the segments' extent, so that rays enter the grid from outside.
    origins = rng.uniform(-14.0, 14.0, (4000, 2))
    headings = rng.uniform(-np.pi, np.pi, 4000)
    expected = brute_force(origins, headings, segments, max_range=8.0)
    assert 0.5 < np.isfinite(expected).mean() < 0.99  # both hits and misses are tested
    np.testing.assert_allclose(caster.cast(origins, headings, 8.0), expected, rtol=0, atol=1e-9)
    # The grid-walk reference of the sweep casts the beams of poses the same way.
    poses = np.column_stack([origins[:40], headings[:40]])
    angles = np.linspace(-2.0, 2.0, 101)
    rays = (poses[:, None, 2] + angles).ravel()
    expected = brute_force(np.repeat(origins[:40], angles.size, axis=0), rays, segments, 8.0).reshape(40, -1)
    np.testing.assert_allclose(walk.scan_many(caster, poses, angles, 8.0), expected, rtol=0, atol=1e-9)
    np.testing.assert_allclose(walk.scan(caster, poses[3], angles, 8.0), expected[3], rtol=0, atol=1e-9)


@pytest.mark.parametrize("cell_size", [1.0, 0.5, 2.0])
def test_axis_aligned_rays_on_a_lattice_of_walls_agree_with_brute_force(cell_size):
    """Walls and ray origins on coarse cell boundaries, rays along the axes: the traversal's tie cases."""
    rng = np.random.default_rng(3)
    start = rng.integers(-8, 8, (200, 2)).astype(float)
    length = rng.integers(1, 5, 200).astype(float)
    vertical = rng.random(200) < 0.5
    end = start + np.where(vertical[:, None], [0.0, 1.0], [1.0, 0.0]) * length[:, None]
    segments = np.column_stack([start, end])
    caster = SegmentRaycaster(segments, cell_size=cell_size)
    origins = rng.integers(-9, 9, (2000, 2)).astype(float) + rng.choice([0.0, 0.5], (2000, 2))
    headings = rng.choice(AXES, 2000)
    expected = brute_force(origins, headings, segments, max_range=12.0)
    assert 0.3 < np.isfinite(expected).mean() < 0.99
    np.testing.assert_allclose(caster.cast(origins, headings, 12.0), expected, rtol=0, atol=1e-9)


@pytest.mark.parametrize(
    ("span", "beams"), [(math.radians(270.0), 1081), (2 * math.pi, 720), (0.3, 11), (math.radians(359.0), 2)]
)
def test_sweep_equals_the_grid_walk_bit_for_bit(span, beams):
    rng = np.random.default_rng(17)
    segments = random_segments(rng, 400, extent=12.0)
    caster = SegmentRaycaster(segments, cell_size=0.5)
    angles = -span / 2 + span / (beams - 1) * np.arange(beams)
    circles, boxes = np.array([[1.0, 2.0, 0.4]]), box_edges(-3.0, -1.0, -2.5, 0.0)
    checked = 0
    for pose in np.column_stack([rng.uniform(-14.0, 14.0, (60, 2)), rng.uniform(-4.0, 4.0, 60)]):
        expected = walk.scan(caster, pose, angles, 9.0)
        np.testing.assert_array_equal(caster.sweep(pose, angles, 9.0), expected)
        with_obstacles = walk.scan(caster, pose, angles, 9.0, circles, boxes)
        np.testing.assert_array_equal(caster.sweep(pose, angles, 9.0, circles, boxes), with_obstacles)
        checked += np.isfinite(expected).sum()
    assert checked > 0.3 * 60 * beams  # mostly hits, some misses


def test_sweep_from_on_a_segment_and_along_walls():
    caster = SegmentRaycaster(square(), cell_size=0.5)
    angles = np.linspace(-np.pi, np.pi, 9)[:-1]  # the four axes and the diagonals
    for pose in ([0.0, 0.0, 0.0], [5.0, 0.0, 0.3], [5.0, 5.0, np.pi], [0.0, -5.0, np.pi / 2]):
        np.testing.assert_array_equal(caster.sweep(np.array(pose), angles, 20.0), walk.scan(caster, pose, angles, 20.0))
    axes = np.array([-np.pi / 2, 0.0, np.pi / 2, np.pi])
    np.testing.assert_allclose(caster.sweep(np.zeros(3), axes, 20.0), [5.0, 5.0, 5.0, 5.0], rtol=0, atol=1e-12)


def test_sweep_refuses_uneven_beams():
    caster = SegmentRaycaster(square(), cell_size=0.5)
    with pytest.raises(ValueError, match="increase evenly"):
        caster.sweep(np.zeros(3), np.array([0.5, 0.0]), 10.0)
    assert np.all(np.isnan(caster.sweep(np.array([np.nan, 0.0, 0.0]), np.array([0.0, 0.1]), 10.0)))


def test_sweep_equals_the_grid_walk_bit_for_bit_on_the_stata_walls(stata_map):
    """The lidar's own beams from random free poses of the Stata basement, on the walls the simulator traces."""
    caster = SegmentRaycaster(wall_segments(stata_map))
    config = LidarConfig()
    angles = config.angle_min + config.angle_increment * np.arange(config.num_beams)
    poses = stata_map.sample_free_poses(100, np.random.default_rng(23))
    expected = walk.scan_many(caster, poses, angles, config.range_max)
    np.testing.assert_array_equal(np.stack([caster.sweep(pose, angles, config.range_max) for pose in poses]), expected)
    assert 0.5 < np.isfinite(expected).mean() < 0.999  # hallways: mostly walls within 10 m, some open beams


@pytest.fixture(scope="module")
def basement_loop():
    return load_map("basement_loop")


def cell_edges(grid):
    """One world segment per cell edge between a free cell and a blocked one (or the map's outside): the walls as
    :func:`~racesim.world.wall_segments` draws them, before it merges them into runs."""
    free = np.pad(grid.free, 1, constant_values=False)
    first_row, col = np.nonzero(free[1:-1, :-1] != free[1:-1, 1:])  # the edge x = col of row first_row
    row, first_col = np.nonzero(free[:-1, 1:-1] != free[1:, 1:-1])  # the edge y = row of column first_col
    starts = np.concatenate([np.column_stack([col, first_row]), np.column_stack([first_col, row])]).astype(float)
    ends = starts + np.concatenate([np.tile([0.0, 1.0], (col.size, 1)), np.tile([1.0, 0.0], (row.size, 1))])
    return np.column_stack([grid.grid_to_world(starts), grid.grid_to_world(ends)])


def test_the_walls_are_where_the_filter_enters_the_first_blocked_cell(basement_loop):
    """Cast against the traced walls, merged or edge by edge, a ray stops where the exact method enters its first
    blocked cell: half a cell short of the exact range."""
    grid = basement_loop
    poses = grid.sample_free_poses(12, np.random.default_rng(11))
    angles = np.linspace(-3 * np.pi / 4, 3 * np.pi / 4, 1081)
    entry = range_method(grid, "exact", max_range=11.0).ranges(poses, angles) - grid.resolution / 2
    grid_hit = entry <= 10.0
    assert grid_hit.mean() > 0.5
    for segments in (wall_segments(grid), cell_edges(grid)):
        caster = SegmentRaycaster(segments, cell_size=0.5)
        ranges = np.stack([caster.sweep(pose, angles, 10.0) for pose in poses])
        np.testing.assert_array_equal(np.isfinite(ranges), grid_hit)
        np.testing.assert_allclose(ranges[grid_hit], entry[grid_hit], rtol=0, atol=1e-9)


def test_merged_wall_runs_are_far_fewer_segments_for_the_same_walls(basement_loop):
    merged = wall_segments(basement_loop)
    single = cell_edges(basement_loop)
    assert merged.shape[0] < single.shape[0] / 4
    length = np.hypot(merged[:, 2] - merged[:, 0], merged[:, 3] - merged[:, 1])
    single_length = np.hypot(single[:, 2] - single[:, 0], single[:, 3] - single[:, 1])
    assert length.sum() == pytest.approx(single_length.sum(), rel=1e-12)
    np.testing.assert_allclose(single_length, basement_loop.resolution, rtol=1e-9)


def test_wall_hits_are_reported_depth_further_and_obstacles_where_they_are():
    deep = SegmentRaycaster(square(), cell_size=0.5, depth=0.025)
    east = np.zeros((1, 2)), np.array([0.0])
    assert deep.sweep(np.zeros(3), AXES, 20.0).tolist() == pytest.approx([5.025] * 4, abs=1e-12)
    assert deep.cast(*east, 20.0)[0] == pytest.approx(5.025, abs=1e-12)
    # 0.3 rad off the normal the wall is entered at 5 / cos(0.3) and reported depth further along the ray.
    assert deep.cast(np.zeros((1, 2)), np.array([0.3]), 20.0)[0] == pytest.approx(5 / math.cos(0.3) + 0.025)
    # An obstacle is where it is, even between a wall's face and the depth it is reported at.
    assert deep.cast(*east, 20.0, circles=[[2.0, 0.0, 0.5]])[0] == pytest.approx(1.5, abs=1e-12)
    assert deep.cast(*east, 20.0, circles=[[5.5, 0.0, 0.49]])[0] == pytest.approx(5.01, abs=1e-12)
    # max_range applies to the reported range.
    assert deep.sweep(np.zeros(3), AXES, 5.025).tolist() == pytest.approx([5.025] * 4, abs=1e-12)
    assert deep.sweep(np.zeros(3), AXES, 5.01).tolist() == [np.inf] * 4
    assert deep.cast(*east, 5.01)[0] == np.inf
    assert np.isnan(deep.cast(np.array([[np.nan, 0.0]]), np.array([0.0]), 20.0)[0])
    with pytest.raises(ValueError, match="depth"):
        SegmentRaycaster(square(), depth=-0.01)


def test_nan_rays_give_nan_and_bad_input_is_refused():
    caster = SegmentRaycaster(square(), cell_size=0.5)
    ranges = caster.cast(np.array([[np.nan, 0.0], [0.0, 0.0]]), np.array([0.0, np.nan]), 10.0)
    assert np.isnan(ranges).all()
    with pytest.raises(ValueError, match="segments"):
        SegmentRaycaster(np.zeros((3, 3)))
    with pytest.raises(ValueError, match="cell_size"):
        SegmentRaycaster(square(), cell_size=0.0)
    with pytest.raises(ValueError, match="max_range"):
        caster.sweep(np.zeros(3), AXES, max_range=np.inf)
    with pytest.raises(ValueError, match="max_range"):
        caster.cast(np.zeros((1, 2)), np.zeros(1), max_range=0.0)
    with pytest.raises(ValueError, match="pose"):
        caster.sweep(np.zeros(2), AXES, 5.0)
    with pytest.raises(ValueError, match="origins"):
        caster.cast(np.zeros((3, 2)), np.zeros(2), 5.0)
    with pytest.raises(ValueError, match="circles"):
        caster.sweep(np.zeros(3), AXES, 5.0, circles=[[0.0, 0.0, -1.0]])
    with pytest.raises(ValueError, match="extra_segments"):
        caster.sweep(np.zeros(3), AXES, 5.0, extra_segments=[[0.0, 0.0, 1.0]])


def test_the_coarse_atan2_that_picks_a_segments_beams_is_within_1e5_rad():
    angles = np.linspace(-np.pi, np.pi, 2001)
    for radius in (1e-3, 1.0, 40.0):
        for angle in angles:
            y, x = radius * math.sin(angle), radius * math.cos(angle)
            assert abs(_coarse_atan2(y, x) - math.atan2(y, x)) < 1e-5
    for y, x in ((0.0, 1.0), (1.0, 0.0), (0.0, -1.0), (-1.0, 0.0), (0.0, 0.0)):
        assert _coarse_atan2(y, x) == pytest.approx(math.atan2(y, x), abs=1e-5)
