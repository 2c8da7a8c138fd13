"""Map-aware motion: walls stop particles, as they stop the car.

Odometry from the wheels keeps counting while the car is pinned against a wall, and a motion model alone then
carries the whole cloud through the wall. Here a particle whose move would put any of a few points of the car in a
blocked cell or off the map does not make that move: base_link, the lidar (``lidar_offset_x`` ahead, which must see
out of free space) and the front and the back of the body (``body_front`` ahead, ``body_rear`` behind), all on the
particle's heading. It keeps its new heading if that pose is clear, else it stays where it was. The car is where
its particles can be, so the scan weighs them where the bumper touches the wall, not beyond it.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numba
import numpy as np

from localization.map import OccupancyGrid


@numba.njit(cache=True, inline="always")
def _blocked_at(
    blocked: np.ndarray, x: float, y: float, origin: np.ndarray, cos_yaw: float, sin_yaw: float, inv_res: float
) -> bool:
    dx = x - origin[0]
    dy = y - origin[1]
    gx = (dx * cos_yaw + dy * sin_yaw) * inv_res
    gy = (dy * cos_yaw - dx * sin_yaw) * inv_res
    if not (gx >= 0.0 and gy >= 0.0 and gx < blocked.shape[1] and gy < blocked.shape[0]):  # False for NaN
        return True
    return blocked[int(gy), int(gx)]


@numba.njit(cache=True, inline="always")
def _pose_blocked(
    blocked: np.ndarray,
    x: float,
    y: float,
    theta: float,
    offsets: np.ndarray,
    origin: np.ndarray,
    cos_yaw: float,
    sin_yaw: float,
    inv_res: float,
) -> bool:
    c = math.cos(theta)
    s = math.sin(theta)
    for k in range(offsets.shape[0]):
        if _blocked_at(blocked, x + offsets[k] * c, y + offsets[k] * s, origin, cos_yaw, sin_yaw, inv_res):
            return True
    return False


@numba.njit(cache=True, parallel=True)
def _stop_at_walls(
    previous: np.ndarray,
    moved: np.ndarray,
    blocked: np.ndarray,
    offsets: np.ndarray,
    origin: np.ndarray,
    cos_yaw: float,
    sin_yaw: float,
    inv_res: float,
) -> int:
    """Undo, in place, the moves in ``moved`` that end in a wall; returns how many particles were stopped."""
    stopped = 0
    for i in numba.prange(moved.shape[0]):
        x0, y0, t0 = previous[i, 0], previous[i, 1], previous[i, 2]
        if not _pose_blocked(
            blocked, moved[i, 0], moved[i, 1], moved[i, 2], offsets, origin, cos_yaw, sin_yaw, inv_res
        ):
            continue
        if _pose_blocked(blocked, x0, y0, t0, offsets, origin, cos_yaw, sin_yaw, inv_res):
            continue  # it started in a wall (an initial guess, a rebuilt map): nothing to stop it at
        stopped += 1
        if _pose_blocked(blocked, x0, y0, moved[i, 2], offsets, origin, cos_yaw, sin_yaw, inv_res):
            moved[i, 2] = t0
        moved[i, 0] = x0
        moved[i, 1] = y0
    return stopped


@lru_cache(maxsize=16)
def _offsets(offsets_m: tuple[float, ...]) -> np.ndarray:
    """The distinct points to check, base_link (0) among them, sorted: read-only, built once per ``offsets_m``
    (``np.unique`` costs nearly as much as the kernel itself for the lab's 200 particles)."""
    offsets = np.unique(np.array([0.0, *offsets_m], dtype=float))
    offsets.setflags(write=False)
    return offsets


def stop_at_walls(previous: np.ndarray, moved: np.ndarray, grid: OccupancyGrid, offsets_m: tuple[float, ...]) -> int:
    """Undo, in place, the moves that end in a wall.

    Parameters
    ----------
    previous : ndarray, shape (N, 3)
        The particles before the motion update, map frame, m and rad.
    moved : ndarray, shape (N, 3)
        The same particles after it; modified in place.
    grid : OccupancyGrid
        Its blocked cells (occupied, and unknown if so configured) and the outside of the map stop particles.
    offsets_m : tuple of float
        The points of the car that must stay in free space, m ahead of the particle along its heading (negative:
        behind); base_link (0) is always one of them.

    Returns
    -------
    int
        How many particles were stopped. A particle that was already blocked before the move (placed in a wall)
        moves freely, so that it can leave.
    """
    return _stop_at_walls(
        previous,
        moved,
        np.ascontiguousarray(grid.blocked),
        _offsets(tuple(offsets_m)),
        grid.origin,
        grid.cos_yaw,
        grid.sin_yaw,
        1.0 / grid.resolution,
    )
