"""The segment grid: which cells list a segment, the CSR arrays, and refused input."""

from __future__ import annotations

import numpy as np
import pytest

from racesim.segment_grid import MAX_CELLS, SegmentGrid


def test_a_segment_is_listed_in_the_cells_it_crosses_not_its_bounding_box():
    segments = np.array([[0.13, 0.37, 3.71, 2.29], [1.0, 1.0, 1.0, 1.0]])
    grid = SegmentGrid(segments, cell_size=0.5)
    np.testing.assert_array_equal(grid.segments, segments[:1])  # the zero-length segment is dropped
    ny, nx = grid.shape
    assert grid.cell_start.shape == (nx * ny + 1,) and grid.cell_start[-1] == grid.cell_segments.size
    listed = {int(cid) for cid in np.nonzero(np.diff(grid.cell_start))[0]}
    # The cells holding densely spaced points along the segment, or touching them (the grid's origin puts the
    # segment's ends on cell boundaries, where the cells on both sides list it).
    points = segments[0, :2] + np.linspace(0.0, 1.0, 100_001)[:, None] * (segments[0, 2:] - segments[0, :2])
    nudges = np.array([[0.0, 0.0], [1e-7, 1e-7], [1e-7, -1e-7], [-1e-7, 1e-7], [-1e-7, -1e-7]])
    nudged = (points[:, None, :] + nudges).reshape(-1, 2)
    cells = np.floor((nudged - grid.origin) / grid.cell_size).astype(int)
    crossed = {int(j * nx + i) for i, j in np.unique(cells, axis=0)}
    assert listed == crossed
    assert len(crossed) < 8 * 4  # its bounding box spans 8 x 4 cells


def test_the_grid_covers_the_segments_with_a_cell_to_spare_and_lists_them_in_order():
    # A square of side 2 from (1, 1) to (3, 3), in cells of 0.5 m: the grid spans [0.5, 3.5] on both axes.
    segments = np.array([[1.0, 1.0, 3.0, 1.0], [3.0, 1.0, 3.0, 3.0], [3.0, 3.0, 1.0, 3.0], [1.0, 3.0, 1.0, 1.0]])
    grid = SegmentGrid(segments, cell_size=0.5)
    assert grid.origin == (0.5, 0.5) and grid.shape == (6, 6)
    # Cell (1, 1), whose top-right corner is the square's corner (1, 1) grown by the margin, lists the two walls
    # that meet there, in increasing index order; the centre cells list nothing.
    corner = 1 * 6 + 1
    np.testing.assert_array_equal(grid.cell_segments[grid.cell_start[corner] : grid.cell_start[corner + 1]], [0, 3])
    centre = 3 * 6 + 3
    assert grid.cell_start[centre] == grid.cell_start[centre + 1]
    # cell_data holds each entry's segment as start and direction.
    np.testing.assert_array_equal(grid.cell_data[grid.cell_start[corner]], [1.0, 1.0, 2.0, 0.0])
    expected = np.column_stack([segments[:, :2], segments[:, 2:] - segments[:, :2]])[grid.cell_segments]
    np.testing.assert_array_equal(grid.cell_data, expected)
    # Each wall lies on a row (or column) of cell boundaries: it is listed by the 4 cells along it on both sides,
    # and, through the margin, by the 2 cells on each side that its ends touch: 12 entries a wall.
    assert repr(grid) == "SegmentGrid(4 segments, 6x6 cells of 0.5 m, 48 cell entries)"


def test_no_segments_make_one_empty_cell():
    grid = SegmentGrid(np.empty((0, 4)), cell_size=2.0)
    assert grid.shape == (1, 1) and grid.origin == (0.0, 0.0)
    assert grid.cell_start.tolist() == [0, 0] and grid.cell_segments.size == 0 and grid.cell_data.shape == (0, 4)


def test_bad_input_is_refused():
    with pytest.raises(ValueError, match="segments must have shape"):
        SegmentGrid(np.zeros((3, 3)))
    with pytest.raises(ValueError, match="segments must be finite"):
        SegmentGrid([[0.0, 0.0, np.inf, 1.0]])
    with pytest.raises(ValueError, match="cell_size"):
        SegmentGrid(np.zeros((0, 4)), cell_size=0.0)
    with pytest.raises(ValueError, match="cell_size"):
        SegmentGrid(np.zeros((0, 4)), cell_size=np.nan)
    with pytest.raises(ValueError, match=f"more than {MAX_CELLS}"):
        SegmentGrid([[0.0, 0.0, 10.0, 10.0]], cell_size=1e-4)  # 10^10 cells
