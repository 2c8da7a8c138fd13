"""Edits of an occupancy grid: the world as it is when it is no longer the map the filter was given.

A map is a snapshot. Since it was made a door was closed, a box put down, a wall moved. :func:`apply_edits` returns
a copy of a grid with such edits applied in order, for the simulator to trace its walls and cast its lidar in,
while the filter keeps the original map:

- :class:`RegionEdit` ``fill``: the cells whose centres lie in a rectangle become occupied (a closed door, an
  added box, the new place of a moved wall); ``clear``: they become free (an opened door, a removed box);
- :class:`WallShift`: the walls are cut into pieces of at most ``piece`` metres, a seeded random set of them
  totalling ``fraction`` of the wall length is chosen, and each chosen piece's face moves ``shift`` metres along
  its normal (rounded to whole cells): into the free side for a positive shift, the cells in front of it becoming
  occupied, back into the blocked side for a negative one, the cells behind it becoming free.

Walls are the edges between free and blocked cells, as :func:`racesim.world.wall_segments` traces them; here each
edge also knows which side is free, so a piece has one normal.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from localization.map import OccupancyGrid
from racesim.world import Rectangle, edge_runs

REGION_EDIT_KINDS = ("fill", "clear")


def _edited(grid, occupied, known):
    return OccupancyGrid(
        occupied, known, grid.resolution, grid.origin, grid.unknown_is_occupied, name=f"{grid.name} (edited)"
    )


def cells_in(grid, region):
    """The cells of ``grid`` whose centres lie in ``region`` (a :class:`~racesim.world.Rectangle`, map frame).

    Returns
    -------
    ndarray of bool, shape (height, width)
    """
    mask = np.zeros((grid.height, grid.width), dtype=bool)
    corners = grid.world_to_grid(region.corners())
    # Clipped before the cast: a rectangle far off the map has no int cell.
    lo = np.clip(np.floor(corners.min(axis=0)), 0, [grid.width, grid.height]).astype(int)
    hi = np.clip(np.ceil(corners.max(axis=0)), 0, [grid.width, grid.height]).astype(int)
    cols, rows = np.meshgrid(np.arange(lo[0], hi[0]), np.arange(lo[1], hi[1]))
    centres = grid.cell_to_world(np.column_stack([cols.ravel(), rows.ravel()]))
    mask[rows.ravel(), cols.ravel()] = region.contains(centres)
    return mask


@dataclass(frozen=True)
class RegionEdit:
    """``fill`` (the cells whose centres lie in ``region`` become occupied) or ``clear`` (they become free).

    Attributes
    ----------
    kind : str
        ``"fill"`` or ``"clear"``.
    region : racesim.world.Rectangle
        Map frame.
    """

    kind: str
    region: Rectangle

    def __post_init__(self):
        if self.kind not in REGION_EDIT_KINDS:
            raise ValueError(f"region edit: kind must be one of {list(REGION_EDIT_KINDS)}, got {self.kind!r}")

    def apply(self, grid):
        """The grid with this edit applied (a new OccupancyGrid)."""
        mask = cells_in(grid, self.region)
        occupied = grid.occupied | mask if self.kind == "fill" else grid.occupied & ~mask
        return _edited(grid, occupied, grid.known | mask)


@dataclass(frozen=True)
class WallPieces:
    """Straight pieces of wall in grid cells, each with the side its free space lies on.

    Attributes
    ----------
    vertical : ndarray of bool, shape (P,)
        Whether the piece lies along a column line (an edge ``x = line`` between columns ``line - 1`` and
        ``line``), else along a row line (``y = line``).
    line : ndarray of int, shape (P,)
        The grid line the piece lies on.
    first, end : ndarray of int, shape (P,)
        The rows (vertical) or columns (horizontal) it spans, ``[first, end)``.
    normal : ndarray of int, shape (P,)
        +1 when the free side is towards higher column (row) indices, -1 otherwise.
    """

    vertical: np.ndarray
    line: np.ndarray
    first: np.ndarray
    end: np.ndarray
    normal: np.ndarray

    @property
    def lengths(self):
        """Piece lengths ``(P,)`` in cells."""
        return self.end - self.first


def wall_pieces(grid, piece_cells):
    """The walls of ``grid`` cut into pieces of at most ``piece_cells`` cells, free side known (see the module).

    Returns
    -------
    WallPieces
    """
    free = np.pad(grid.free, 1, constant_values=False)
    # Column lines: [r, c] is the edge x = c of row r, between free[.., c] and free[.., c + 1] of the padded grid;
    # row lines: [r, c] is the edge y = r of column c.
    sided = (
        (True, +1, (free[1:-1, 1:] & ~free[1:-1, :-1]).T),
        (True, -1, (free[1:-1, :-1] & ~free[1:-1, 1:]).T),
        (False, +1, free[1:, 1:-1] & ~free[:-1, 1:-1]),
        (False, -1, free[:-1, 1:-1] & ~free[1:, 1:-1]),
    )
    parts = []
    for vertical, normal, edges in sided:
        line, first, end = edge_runs(edges)
        count = -(-(end - first) // piece_cells)  # pieces per run, rounded up
        run = np.repeat(np.arange(line.size), count)
        start = first[run] + piece_cells * (np.arange(run.size) - np.repeat(np.cumsum(count) - count, count))
        stop = np.minimum(start + piece_cells, end[run])
        parts.append((np.full(run.size, vertical), line[run], start, stop, np.full(run.size, normal)))
    return WallPieces(*(np.concatenate(column) for column in zip(*parts, strict=True)))


@dataclass(frozen=True)
class WallShift:
    """A seeded random set of wall pieces totalling ``fraction`` of the wall length, each moved ``shift`` metres.

    Attributes
    ----------
    fraction : float
        Share of the wall length moved, in [0, 1].
    shift : float
        How far each chosen piece's face moves along its normal, m: into the free space when positive, back into
        the blocked cells when negative; rounded to whole cells, at least one.
    seed : int
        Seeds the choice of pieces (``numpy.random.default_rng(seed)``): the same world whatever the run's seed.
    piece : float
        Longest piece, m (the walls' straight runs are cut into pieces of this length and a shorter rest).
    """

    fraction: float
    shift: float
    seed: int = 0
    piece: float = 1.0

    def __post_init__(self):
        if not 0.0 <= self.fraction <= 1.0:
            raise ValueError(f"shift_walls: fraction must lie in [0, 1], got {self.fraction!r}")
        if not (self.piece > 0 and math.isfinite(self.piece)):
            raise ValueError(f"shift_walls: piece must be a positive length, got {self.piece!r}")

    def chosen(self, grid):
        """The pieces this edit moves: the walls cut into pieces, in the seeded random order, until their length
        reaches ``fraction`` of the whole (the last one may overshoot it by less than a piece).

        Returns
        -------
        WallPieces
        """
        pieces = wall_pieces(grid, max(1, round(self.piece / grid.resolution)))
        order = np.random.default_rng(self.seed).permutation(pieces.lengths.size)
        reached = np.cumsum(pieces.lengths[order])
        target = self.fraction * reached[-1] if reached.size else 0.0
        count = 0 if target <= 0 else min(int(np.searchsorted(reached, target)) + 1, reached.size)
        keep = order[:count]
        return WallPieces(*(getattr(pieces, f.name)[keep] for f in fields(WallPieces)))

    def apply(self, grid):
        """The grid with the chosen pieces moved (a new OccupancyGrid); ValueError for a shift under half a cell."""
        depth = round(abs(self.shift) / grid.resolution)
        if depth < 1:
            raise ValueError(
                f"shift_walls: shift {self.shift} m is less than half a cell ({grid.resolution / 2} m) of {grid.name}"
            )
        pieces = self.chosen(grid)
        # The band of cells in front of each face (towards its free side) or, for a negative shift, behind it.
        towards = pieces.normal if self.shift > 0 else -pieces.normal
        band_start = np.where(towards > 0, pieces.line, pieces.line - depth)
        mask = np.zeros((grid.height, grid.width), dtype=bool)
        for vertical, start, first, end in zip(pieces.vertical, band_start, pieces.first, pieces.end, strict=True):
            across = slice(max(start, 0), max(start + depth, 0))
            if vertical:
                mask[first:end, across] = True
            else:
                mask[across, first:end] = True
        occupied = grid.occupied | mask if self.shift > 0 else grid.occupied & ~mask
        return _edited(grid, occupied, grid.known | mask)


def apply_edits(grid, edits):
    """``grid`` with ``edits`` (:class:`RegionEdit`, :class:`WallShift`) applied in order; ``grid`` itself if none."""
    for edit in edits:
        grid = edit.apply(grid)
    return grid
