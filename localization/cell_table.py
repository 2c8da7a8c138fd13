"""A row of ranges per free cell: the lookup range method's table when it fits in memory.

Row ``free_index[iy, ix]`` holds the ranges from the centre of free cell ``(ix, iy)`` for ``n`` headings
``2 pi k / n``, cast with :func:`~localization.raycast.cast_exact` and stored as uint16 in steps of
``quantum = max_range / 65535``. A particle's beams read one contiguous row, which makes this the fastest range
method; its memory is ``2 n`` bytes per free cell (the Stata basement at 500 headings: 319 MB, a 100 m x 100 m
maze: 2.5 GB), which is why :class:`~localization.raycast.LookupRangeMethod` keeps it only below its memory cap.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import IO, TYPE_CHECKING

import numba
import numpy as np

from localization.raycast import cast_exact, heading_bins, lookup_column, lookup_row

if TYPE_CHECKING:
    from localization.map import OccupancyGrid

UINT16_MAX = 65535


@numba.njit(cache=True, parallel=True)
def _build(
    blocked: np.ndarray,
    free_cells: np.ndarray,
    n_bins: int,
    max_cells: float,
    cells_per_quantum: float,
    table: np.ndarray,
) -> None:
    for row in numba.prange(free_cells.shape[0]):
        gx = free_cells[row, 0] + 0.5
        gy = free_cells[row, 1] + 0.5
        for k in range(n_bins):
            theta = 2.0 * math.pi * k / n_bins
            table[row, k] = np.uint16(round(cast_exact(blocked, gx, gy, theta, max_cells) * cells_per_quantum))


@numba.njit(cache=True, parallel=True)
def _ranges(
    table: np.ndarray,
    free_index: np.ndarray,
    grid_poses: np.ndarray,
    beam_bins: np.ndarray,
    bins_per_radian: float,
    quantum: float,
    out: np.ndarray,
) -> None:
    n_bins = table.shape[1]
    for p in numba.prange(grid_poses.shape[0]):
        row = lookup_row(free_index, grid_poses[p, 0], grid_poses[p, 1])
        if row < 0:
            out[p, :] = 0.0
            continue
        base = heading_bins(grid_poses[p, 2], bins_per_radian, n_bins)
        for b in range(beam_bins.shape[0]):
            out[p, b] = table[row, lookup_column(base, beam_bins[b], n_bins)] * quantum


class CellTable:
    """Ranges from every free cell centre of a map for ``n_bins`` headings.

    Build one with :meth:`build` (or :meth:`load` a saved one); :meth:`bytes_needed` tells its size first.

    Parameters
    ----------
    grid : OccupancyGrid
    quantum : float
        Metres per stored step.
    rows : ndarray of uint16, shape (free cells, n_bins)
        Row per free cell in row-major order of the grid; a read-only memory map when loaded.

    Attributes
    ----------
    free_index : ndarray of int32, shape (height, width)
        Table row of each free cell, -1 for blocked cells.
    """

    kind = "cells"

    def __init__(self, grid: OccupancyGrid, quantum: float, rows: np.ndarray) -> None:
        free_rows, free_cols = np.nonzero(grid.free)
        if rows.dtype != np.uint16 or rows.ndim != 2 or rows.shape[0] != free_rows.size:
            raise ValueError(f"a {rows.dtype} table of shape {rows.shape} does not fit {grid.name}")
        self.free_index = np.full(grid.free.shape, -1, dtype=np.int32)
        self.free_index[free_rows, free_cols] = np.arange(free_rows.size, dtype=np.int32)
        self.quantum = quantum
        self.rows = rows

    @staticmethod
    def bytes_needed(grid: OccupancyGrid, n_bins: int) -> int:
        """Memory of the table for ``grid`` at ``n_bins`` headings, with its row index, bytes."""
        return int(np.count_nonzero(grid.free)) * n_bins * 2 + grid.free.size * 4

    @classmethod
    def build(cls, grid: OccupancyGrid, n_bins: int, max_range: float) -> CellTable:
        """Cast ``n_bins`` rays of at most ``max_range`` metres from every free cell centre."""
        free_rows, free_cols = np.nonzero(grid.free)
        quantum = max_range / UINT16_MAX
        rows = np.empty((free_rows.size, n_bins), dtype=np.uint16)
        _build(
            np.ascontiguousarray(grid.blocked),
            np.column_stack([free_cols, free_rows]).astype(np.int64),
            n_bins,
            max_range / grid.resolution,
            grid.resolution / quantum,
            rows,
        )
        return cls(grid, quantum, rows)

    @classmethod
    def load(cls, path: Path, grid: OccupancyGrid, n_bins: int, max_range: float) -> CellTable | None:
        """The table saved at ``path`` by :meth:`save`, memory-mapped, or None if missing, damaged or another's."""
        try:
            rows = np.load(path, mmap_mode="r")
        except (OSError, ValueError):
            return None
        if rows.ndim != 2 or rows.shape[1] != n_bins:
            return None
        try:
            return cls(grid, max_range / UINT16_MAX, rows)
        except ValueError:
            return None

    def save(self, file: IO[bytes]) -> None:
        """Write the table as ``.npy`` to an open binary file."""
        np.save(file, np.asarray(self.rows))

    def cast(self, grid_poses: np.ndarray, beam_bins: np.ndarray, bins_per_radian: float, out: np.ndarray) -> None:
        """Fill ``out`` ``(N, B)`` with ranges in metres for grid poses ``(N, 3)`` and beams in bins ``(B,)``."""
        _ranges(self.rows, self.free_index, grid_poses, beam_bins, bins_per_radian, self.quantum, out)

    @property
    def nbytes(self) -> int:
        """Memory of the table and its row index, bytes."""
        return int(self.rows.nbytes) + self.free_index.nbytes
