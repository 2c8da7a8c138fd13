"""The reference that :meth:`SegmentRaycaster.sweep` is checked against: every beam of a scan walked through the grid.

Each beam is cast as :meth:`SegmentRaycaster.cast` casts a ray (the same cell walk and hit kernels), with the
direction that ``sweep`` gives it: ``(cos theta cos a - sin theta sin a, sin theta cos a + cos theta sin a)`` for
pose heading ``theta`` and beam angle ``a``, so that the two agree bit for bit. Tests only: the simulator's lidar
uses ``sweep``.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from racesim.raycaster import _cast_walls, _hit_obstacles, _reported


@numba.njit(cache=True, error_model="numpy")
def _walk_poses(
    poses, cos_beam, sin_beam, max_range, depth, x0, y0, cell, nx, ny, cell_start, cell_data, circles, extra, out
):
    for p in range(poses.shape[0]):
        px, py = poses[p, 0], poses[p, 1]
        cos_t, sin_t = math.cos(poses[p, 2]), math.sin(poses[p, 2])
        for b in range(cos_beam.shape[0]):
            c = cos_t * cos_beam[b] - sin_t * sin_beam[b]
            s = sin_t * cos_beam[b] + cos_t * sin_beam[b]
            t = _cast_walls(px, py, c, s, max_range, x0, y0, cell, nx, ny, cell_start, cell_data)
            out[p, b] = _reported(t, depth, _hit_obstacles(px, py, c, s, circles, extra), max_range)


def scan_many(caster, poses, angles, max_range, circles=None, extra_segments=None):
    """Cast the same beams from many sensor poses by walking each beam through ``caster``'s grid.

    Parameters
    ----------
    caster : SegmentRaycaster
    poses : ndarray, shape (N, 3)
        Sensor poses ``[x, y, theta]`` in the world, metres and radians.
    angles : ndarray, shape (B,)
        Beam angles relative to each pose's heading, radians (any spacing).
    max_range : float
        Range cap, metres.
    circles : ndarray, shape (K, 3), optional
        Circular obstacles ``[cx, cy, r]``, metres.
    extra_segments : ndarray, shape (P, 4), optional
        More segments ``[x0, y0, x1, y1]``, metres.

    Returns
    -------
    ndarray of float64, shape (N, B)
        Metres (a wall ``caster.depth`` further), ``inf`` for no hit within ``max_range``.
    """
    poses = np.ascontiguousarray(poses, dtype=np.float64).reshape(-1, 3)
    angles = np.ascontiguousarray(angles, dtype=np.float64)
    circles = np.ascontiguousarray(np.empty((0, 3)) if circles is None else circles, dtype=np.float64).reshape(-1, 3)
    extra = np.ascontiguousarray(np.empty((0, 4)) if extra_segments is None else extra_segments, dtype=np.float64)
    grid = caster.grid
    ny, nx = grid.shape
    out = np.empty((poses.shape[0], angles.size))
    _walk_poses(
        poses,
        np.cos(angles),
        np.sin(angles),
        float(max_range),
        caster.depth,
        *grid.origin,
        grid.cell_size,
        nx,
        ny,
        grid.cell_start,
        grid.cell_data,
        circles,
        extra.reshape(-1, 4),
        out,
    )
    return out


def scan(caster, pose, angles, max_range, circles=None, extra_segments=None):
    """:func:`scan_many` from one pose ``(3,)``: ranges ``(B,)``, metres."""
    return scan_many(caster, np.reshape(pose, (1, 3)), angles, max_range, circles, extra_segments)[0]
