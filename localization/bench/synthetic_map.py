"""A large map drawn in code for the benchmarks and tests: a maze of long corridors, any size.

The maze is laid out on square blocks of ``BLOCK_M`` (4 m): each block holds a ``CORRIDOR_M`` (2.4 m) square of
free space, walled from its neighbours by 1.6 m of occupied cells, and a passage opens the wall between two
blocks. A seeded depth-first walk that keeps its direction when it can (``STRAIGHT_ODDS``) joins every block into
one maze of long corridors, and a few rows and columns of blocks are then opened end to end, so that many beams
run to any lidar's max range and the corridors form loops, as on a race track or a large building. At 0.05 m a
2000 x 2000 map is 100 m a side, 62 % of it (2.5 million cells) free.
"""

from __future__ import annotations

import numpy as np

from localization.map import OccupancyGrid

BLOCK_M = 4.0
CORRIDOR_M = 2.4
STRAIGHT_ODDS = 0.7
AVENUES_PER_BLOCK = 0.1
"""Rows (and as many columns) of blocks opened end to end, per block along a side."""

_STEPS = ((1, 0), (0, 1), (-1, 0), (0, -1))


def maze_map(size_cells: int = 2000, resolution: float = 0.05, seed: int = 0) -> OccupancyGrid:
    """A square maze of long corridors, ``size_cells`` a side, centred on the world origin.

    Parameters
    ----------
    size_cells : int
        Cells along each side; at least two blocks (``2 * BLOCK_M / resolution``).
    resolution : float
        Cell edge length, metres.
    seed : int
        Seed of the maze's random walk: the same seed draws the same map.

    Returns
    -------
    OccupancyGrid
        Every cell known, named ``maze_<size>``; free cells form one connected region.
    """
    block = round(BLOCK_M / resolution)
    corridor = round(CORRIDOR_M / resolution)
    blocks = size_cells // block
    if blocks < 2:
        raise ValueError(f"size_cells must hold two {BLOCK_M} m blocks ({2 * block} cells), got {size_cells}")
    rng = np.random.default_rng(seed)
    margin = (size_cells - blocks * block) // 2 + (block - corridor) // 2
    free = np.zeros((size_cells, size_cells), dtype=bool)

    def start(index: int) -> int:
        return margin + index * block

    def open_block(i: int, j: int) -> None:
        free[start(j) : start(j) + corridor, start(i) : start(i) + corridor] = True

    def open_passage(i: int, j: int, di: int, dj: int) -> None:
        """Open the walls between block (i, j) and block (i + di, j + dj) in the same row or column."""
        x0, y0 = start(min(i, i + di)), start(min(j, j + dj))
        x1, y1 = start(max(i, i + di)) + corridor, start(max(j, j + dj)) + corridor
        free[y0:y1, x0:x1] = True

    visited = np.zeros((blocks, blocks), dtype=bool)
    stack = [(0, 0, 0)]
    visited[0, 0] = True
    open_block(0, 0)
    while stack:
        i, j, heading = stack[-1]
        ahead = [k for k, (di, dj) in enumerate(_STEPS) if _unvisited(visited, i + di, j + dj)]
        if not ahead:
            stack.pop()
            continue
        k = heading if heading in ahead and rng.random() < STRAIGHT_ODDS else int(rng.choice(ahead))
        di, dj = _STEPS[k]
        open_passage(i, j, di, dj)
        visited[j + dj, i + di] = True
        open_block(i + di, j + dj)
        stack.append((i + di, j + dj, k))
    avenues = max(1, round(AVENUES_PER_BLOCK * blocks))
    for j in rng.choice(blocks, avenues, replace=False):
        open_passage(0, int(j), blocks - 1, 0)
    for i in rng.choice(blocks, avenues, replace=False):
        open_passage(int(i), 0, 0, blocks - 1)
    half = size_cells * resolution / 2
    return OccupancyGrid(~free, np.ones_like(free), resolution, [-half, -half, 0.0], name=f"maze_{size_cells}")


def _unvisited(visited: np.ndarray, i: int, j: int) -> bool:
    return 0 <= i < visited.shape[1] and 0 <= j < visited.shape[0] and not visited[j, i]
