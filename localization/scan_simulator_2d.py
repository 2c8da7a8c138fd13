"""The RSS lab's scan simulator: ray marching on the distance transform of the map's cell centres.

The lab's sensor model ray-casts with ``ScanSimulator2D`` of mit-racecar/racecar_simulator
(``src/scan_simulator_2d.cpp`` and ``src/distance_transform.cpp``, wrapped for Python as ``PyScanSimulator2D``), and
f1tenth_gym's laser model is the same algorithm. This module is that algorithm, written for numba, so that the
``scan_simulator_2d`` range method (:class:`localization.raycast.ScanSimulator2DRangeMethod`) gives the lab's ranges:

1. Distance transform, once per map: for every cell, the Euclidean distance from its centre to the nearest blocked
   cell's centre, a ring of blocked cells just outside the map included (the lab runs Felzenszwalb and
   Huttenlocher's transform with a boundary value of 0; scipy's exact transform gives the same distances). The
   squared distance, in cells squared, is capped at 99999, the value the lab gives free cells before the transform.
2. Headings in bins: a beam's world heading ``theta`` is replaced by bin ``k = floor(n theta / 2 pi + 0.5)`` of
   ``n = theta_discretization`` bins over a full turn (``theta`` wrapped to ``[0, 2 pi)`` first), whose direction is
   ``(cos, sin)(2 pi k / n)``.
3. Marching from the sensor's position: read the distance ``d`` of the cell the point lies in (0 off the map), add
   it to the range and step ``d`` along the beam, until ``d <= epsilon`` (the lab's sensor model passes 0.01 m).
   Every free cell's distance is at least one cell, so the march ends at the first point that lands in a blocked
   cell or off the map: anywhere from the cell's face to one cell past it along the beam, half a cell on average.
   The lab's loop has no iteration cap (each step is at least a cell, so it ends at the map's edge at the latest);
   here the march also ends when the range reaches ``max_range``, as the other range methods cap theirs.

A sensor in a blocked cell or off the map gets a range of 0.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from scipy import ndimage

DEFAULT_EPSILON_M = 0.01
"""The march's stopping distance, metres: the lab's sensor model passes 0.01 m (the simulator node's default is
1e-4 m). Below one cell it only stops the march in blocked cells and off the map."""

SQUARED_DISTANCE_CAP_CELLS2 = 99999.0
"""Cap on the squared distance transform, cells squared: the lab's initial value for free cells (about 316 cells)."""


def distance_transform(blocked: np.ndarray) -> np.ndarray:
    """The lab's distance transform of a grid.

    Parameters
    ----------
    blocked : ndarray of bool, shape (height, width)

    Returns
    -------
    ndarray of float64, shape (height, width)
        Distance from each cell centre to the nearest blocked cell centre (the ring just outside the map counts as
        blocked), in cells, at most ``sqrt(SQUARED_DISTANCE_CAP_CELLS2)``; 0 in blocked cells.
    """
    free = np.pad(~np.asarray(blocked, dtype=bool), 1, constant_values=False)
    squared = ndimage.distance_transform_edt(free)[1:-1, 1:-1] ** 2
    # The exact transform's squared values are whole numbers of cells squared; rounding removes sqrt's error.
    return np.sqrt(np.minimum(np.rint(squared), SQUARED_DISTANCE_CAP_CELLS2))


def heading_table(theta_discretization: int) -> tuple[np.ndarray, np.ndarray]:
    """Cosines and sines ``(n + 1,)`` of the ``n`` heading bins ``2 pi k / n``, ``k = 0 .. n`` (bin ``n`` is bin 0).

    Raises
    ------
    ValueError
        If ``theta_discretization`` is not a positive integer.
    """
    if int(theta_discretization) != theta_discretization or theta_discretization < 1:
        raise ValueError(f"theta_discretization must be a positive integer, got {theta_discretization!r}")
    theta = 2.0 * math.pi * np.arange(int(theta_discretization) + 1) / int(theta_discretization)
    return np.cos(theta), np.sin(theta)


@numba.njit(cache=True, inline="always")
def _distance_at(distance_cells: np.ndarray, gx: float, gy: float) -> float:
    height, width = distance_cells.shape
    if gx < 0.0 or gy < 0.0 or gx >= width or gy >= height:
        return 0.0
    return distance_cells[math.floor(gy), math.floor(gx)]


@numba.njit(cache=True)
def march(
    distance_cells: np.ndarray, gx: float, gy: float, dx: float, dy: float, epsilon_cells: float, max_cells: float
) -> float:
    """Range in cells of one beam from grid point ``(gx, gy)`` along the unit grid direction ``(dx, dy)``.

    Parameters
    ----------
    distance_cells : ndarray of float64, shape (height, width)
        The map's :func:`distance_transform`, cells.
    gx, gy : float
        Start point in grid units (cells).
    dx, dy : float
        Unit beam direction in the grid frame.
    epsilon_cells : float
        The march stops where the distance is at most this, cells.
    max_cells : float
        Range cap, cells.

    Returns
    -------
    float
        The sum of the march's steps, in ``[0, max_cells]``.
    """
    d = _distance_at(distance_cells, gx, gy)
    total = d
    while d > epsilon_cells and total < max_cells:
        gx += d * dx
        gy += d * dy
        d = _distance_at(distance_cells, gx, gy)
        total += d
    return min(total, max_cells)


@numba.njit(cache=True, parallel=True)
def ranges_into(
    distance_cells: np.ndarray,
    grid_poses: np.ndarray,
    angles: np.ndarray,
    origin_yaw: float,
    cosines: np.ndarray,
    sines: np.ndarray,
    epsilon_cells: float,
    max_cells: float,
    resolution: float,
    out: np.ndarray,
) -> None:
    """Fill ``out`` ``(N, B)`` with the ranges in metres of beams ``angles`` ``(B,)`` from grid poses ``(N, 3)``.

    ``cosines`` and ``sines`` are :func:`heading_table`'s; a beam's world heading is its grid heading plus
    ``origin_yaw``, binned in the world frame as the lab bins it, then turned into the grid frame.
    """
    n_bins = cosines.shape[0] - 1
    bins_per_radian = n_bins / (2.0 * math.pi)
    c_yaw = math.cos(origin_yaw)
    s_yaw = math.sin(origin_yaw)
    n_beams = angles.shape[0]
    for i in numba.prange(grid_poses.shape[0] * n_beams):
        p = i // n_beams
        b = i - p * n_beams
        index = (grid_poses[p, 2] + origin_yaw + angles[b]) * bins_per_radian
        index -= math.floor(index / n_bins) * n_bins
        k = int(index + 0.5)
        c = cosines[k]
        s = sines[k]
        dx = c * c_yaw + s * s_yaw
        dy = s * c_yaw - c * s_yaw
        cells = march(distance_cells, grid_poses[p, 0], grid_poses[p, 1], dx, dy, epsilon_cells, max_cells)
        out[p, b] = cells * resolution
