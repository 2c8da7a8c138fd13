"""A uniform grid of coarse cells listing the world line segments that cross each cell.

The simulator's walls are line segments (the pymunk ``Segment`` shapes traced from the occupancy map). A
:class:`SegmentGrid` indexes them once, so that a ray or a sweep (:mod:`racesim.raycaster`) tests only the
segments of the cells it visits. Cells are squares of ``cell_size`` metres; the lists are in CSR layout
(``cell_start``, ``cell_segments``). A segment is listed in every cell it actually crosses (not every cell of its
bounding box), each cell grown by a margin far above rounding error, so that a hit on a cell boundary is found
from the cells on both sides.
"""

from __future__ import annotations

import math

import numba
import numpy as np

MAX_CELLS = 20_000_000
"""Most coarse cells a grid may have (160 MB of ``cell_start``), against a ``cell_size`` typed in cm."""

_CELL_MARGIN = 1e-9
"""How far each coarse cell is grown, as a fraction of ``cell_size``, when segments are registered in cells."""


@numba.njit(cache=True)
def _crosses_box(ax, ay, bx, by, lo_x, lo_y, hi_x, hi_y):
    """Whether segment ``a b`` meets the box, given that their bounding boxes overlap (separating axis test)."""
    ex = bx - ax
    ey = by - ay
    # Signed side of each box corner with respect to the segment's line; all strictly on one side: no contact.
    d0 = ex * (lo_y - ay) - ey * (lo_x - ax)
    d1 = ex * (lo_y - ay) - ey * (hi_x - ax)
    d2 = ex * (hi_y - ay) - ey * (lo_x - ax)
    d3 = ex * (hi_y - ay) - ey * (hi_x - ax)
    return not ((d0 > 0.0 and d1 > 0.0 and d2 > 0.0 and d3 > 0.0) or (d0 < 0.0 and d1 < 0.0 and d2 < 0.0 and d3 < 0.0))


@numba.njit(cache=True)
def _register(segments, x0, y0, cell, nx, ny, fill, cell_start, cell_segments):
    """Count (``fill`` False) or list (``fill`` True) the cells each segment crosses, cells grown by a margin.

    Counting adds into ``cell_start[cid + 1]``; listing writes into ``cell_segments`` at positions advanced in a
    copy of ``cell_start``, so each cell lists its segments in increasing index order.
    """
    margin = _CELL_MARGIN * cell
    cursor = cell_start[:-1].copy()
    for m in range(segments.shape[0]):
        ax, ay, bx, by = segments[m, 0], segments[m, 1], segments[m, 2], segments[m, 3]
        i_lo = max(math.floor((min(ax, bx) - margin - x0) / cell), 0)
        i_hi = min(math.floor((max(ax, bx) + margin - x0) / cell), nx - 1)
        j_lo = max(math.floor((min(ay, by) - margin - y0) / cell), 0)
        j_hi = min(math.floor((max(ay, by) + margin - y0) / cell), ny - 1)
        for j in range(j_lo, j_hi + 1):
            lo_y = y0 + j * cell - margin
            hi_y = y0 + (j + 1) * cell + margin
            for i in range(i_lo, i_hi + 1):
                lo_x = x0 + i * cell - margin
                hi_x = x0 + (i + 1) * cell + margin
                if _crosses_box(ax, ay, bx, by, lo_x, lo_y, hi_x, hi_y):
                    cid = j * nx + i
                    if fill:
                        cell_segments[cursor[cid]] = m
                        cursor[cid] += 1
                    else:
                        cell_start[cid + 1] += 1


class SegmentGrid:
    """World line segments indexed by the coarse cells they cross.

    The grid covers the segments' extent plus one cell on every side, so every segment lies at least a cell
    inside it.

    Parameters
    ----------
    segments : ndarray, shape (M, 4)
        World line segments ``[x0, y0, x1, y1]``, metres. Zero-length segments are ignored.
    cell_size : float
        Edge of the coarse cells, metres. About the length of a typical wall piece is a good choice; what a ray
        hits does not depend on it.

    Attributes
    ----------
    segments : ndarray, shape (M', 4)
        The indexed segments (zero-length ones dropped), read-only.
    cell_size : float
        Metres.
    origin : tuple of float
        World ``(x, y)`` of the grid's lower-left corner, metres.
    shape : tuple of int
        ``(ny, nx)`` coarse cells; cell ``(i, j)`` (column ``i``, row ``j``) has id ``j * nx + i``.
    cell_start : ndarray of int64, shape (nx * ny + 1,)
        Cell ``cid`` lists ``cell_segments[cell_start[cid]:cell_start[cid + 1]]``.
    cell_segments : ndarray of int64, shape (K,)
        Indices into :attr:`segments`, in increasing order within each cell.
    cell_data : ndarray of float64, shape (K, 4)
        For each entry of ``cell_segments``, its segment as ``[ax, ay, ex, ey]`` (start and direction, metres),
        copied so that a cell's segments are contiguous in memory for a ray that walks the cells.
    """

    def __init__(self, segments, cell_size=0.5):
        segments = np.ascontiguousarray(segments, dtype=np.float64)
        if segments.ndim != 2 or segments.shape[1] != 4:
            raise ValueError(f"segments must have shape (M, 4) [x0, y0, x1, y1], got {segments.shape}")
        if not np.all(np.isfinite(segments)):
            raise ValueError("segments must be finite")
        if not (cell_size > 0.0 and math.isfinite(cell_size)):
            raise ValueError(f"cell_size must be a positive finite number of metres, got {cell_size!r}")
        keep = (segments[:, 0] != segments[:, 2]) | (segments[:, 1] != segments[:, 3])
        segments = np.ascontiguousarray(segments[keep])
        segments.setflags(write=False)
        self.segments = segments
        self.cell_size = float(cell_size)
        if segments.shape[0]:
            xs, ys = segments[:, 0::2], segments[:, 1::2]
            lo = np.array([xs.min(), ys.min()]) - self.cell_size
            hi = np.array([xs.max(), ys.max()]) + self.cell_size
        else:
            lo, hi = np.zeros(2), np.full(2, self.cell_size)
        nx, ny = (int(n) for n in np.maximum(np.ceil((hi - lo) / self.cell_size), 1))
        if nx * ny > MAX_CELLS:
            raise ValueError(
                f"cell_size {cell_size} m makes {nx} x {ny} coarse cells over the segments' extent, more than "
                f"{MAX_CELLS}; choose a larger cell_size"
            )
        self.origin = (float(lo[0]), float(lo[1]))
        self.shape = (ny, nx)
        cell_start = np.zeros(nx * ny + 1, dtype=np.int64)
        no_entries = np.empty(0, dtype=np.int64)
        _register(segments, lo[0], lo[1], self.cell_size, nx, ny, False, cell_start, no_entries)
        np.cumsum(cell_start, out=cell_start)
        cell_segments = np.empty(cell_start[-1], dtype=np.int64)
        _register(segments, lo[0], lo[1], self.cell_size, nx, ny, True, cell_start, cell_segments)
        self.cell_start = cell_start
        self.cell_segments = cell_segments
        listed = segments[cell_segments]
        self.cell_data = np.ascontiguousarray(
            np.column_stack([listed[:, 0], listed[:, 1], listed[:, 2] - listed[:, 0], listed[:, 3] - listed[:, 1]])
        ).reshape(-1, 4)

    def __repr__(self):
        ny, nx = self.shape
        return (
            f"SegmentGrid({self.segments.shape[0]} segments, {nx}x{ny} cells of {self.cell_size} m, "
            f"{self.cell_segments.size} cell entries)"
        )
