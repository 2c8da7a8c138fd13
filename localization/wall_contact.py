"""Map-aware motion: walls stop particles, as they stop the car.

Odometry from the wheels keeps counting while the car is pinned against a wall, and a motion model alone then
carries the whole cloud through the wall. Here a particle whose move would put its base_link or its lidar (the
point ``lidar_offset_x`` ahead, which must see out of free space) in a blocked cell or off the map does not make
that move: it keeps its new heading if that pose is clear, else it stays where it was. The car is where its
particles can be, so the scan weighs them at the wall, not beyond it.
"""

from __future__ import annotations

import math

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
    offset: float,
    origin: np.ndarray,
    cos_yaw: float,
    sin_yaw: float,
    inv_res: float,
) -> bool:
    if _blocked_at(blocked, x, y, origin, cos_yaw, sin_yaw, inv_res):
        return True
    if offset == 0.0:
        return False
    return _blocked_at(
        blocked, x + offset * math.cos(theta), y + offset * math.sin(theta), origin, cos_yaw, sin_yaw, inv_res
    )


@numba.njit(cache=True, parallel=True)
def _stop_at_walls(
    previous: np.ndarray,
    moved: np.ndarray,
    blocked: np.ndarray,
    offset: float,
    origin: np.ndarray,
    cos_yaw: float,
    sin_yaw: float,
    inv_res: float,
    stopped: np.ndarray,
) -> None:
    for i in numba.prange(moved.shape[0]):
        stopped[i] = False
        if not _pose_blocked(blocked, moved[i, 0], moved[i, 1], moved[i, 2], offset, origin, cos_yaw, sin_yaw, inv_res):
            continue
        if _pose_blocked(
            blocked, previous[i, 0], previous[i, 1], previous[i, 2], offset, origin, cos_yaw, sin_yaw, inv_res
        ):
            continue  # it started in a wall (an initial guess, a rebuilt map): nothing to stop it at
        stopped[i] = True
        if _pose_blocked(
            blocked, previous[i, 0], previous[i, 1], moved[i, 2], offset, origin, cos_yaw, sin_yaw, inv_res
        ):
            moved[i, 2] = previous[i, 2]
        moved[i, 0] = previous[i, 0]
        moved[i, 1] = previous[i, 1]


def stop_at_walls(previous: np.ndarray, moved: np.ndarray, grid: OccupancyGrid, lidar_offset_x: float) -> int:
    """Undo, in place, the moves that end in a wall.

    Parameters
    ----------
    previous : ndarray, shape (N, 3)
        The particles before the motion update, map frame, m and rad.
    moved : ndarray, shape (N, 3)
        The same particles after it; modified in place.
    grid : OccupancyGrid
        Its blocked cells (occupied, and unknown if so configured) and the outside of the map stop particles.
    lidar_offset_x : float
        Distance of the lidar ahead of the particle frame, m; it must stay in free space too.

    Returns
    -------
    int
        How many particles were stopped. A particle that was already blocked before the move (placed in a wall)
        moves freely, so that it can leave.
    """
    stopped = np.empty(moved.shape[0], dtype=np.bool_)
    _stop_at_walls(
        previous,
        moved,
        np.ascontiguousarray(grid.blocked),
        float(lidar_offset_x),
        grid.origin,
        grid.cos_yaw,
        grid.sin_yaw,
        1.0 / grid.resolution,
        stopped,
    )
    return int(np.count_nonzero(stopped))
