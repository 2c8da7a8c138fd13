"""Shared fixtures: small maps built in code, and the real Stata basement map from the search path."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from localization.map import MapNotFoundError, OccupancyGrid, load_map


def box_room(inner_m=10.0, resolution=0.05, wall_cells=1, origin_yaw=0.0):
    """A square room of ``inner_m`` free metres a side, walled by ``wall_cells`` occupied cells, centred on (0, 0).

    With ``origin_yaw = 0`` the free interior spans exactly ``[-inner_m / 2, inner_m / 2]`` on both axes.
    """
    inner = round(inner_m / resolution)
    size = inner + 2 * wall_cells
    occupied = np.ones((size, size), dtype=bool)
    occupied[wall_cells:-wall_cells, wall_cells:-wall_cells] = False
    corner = -(inner_m / 2 + wall_cells * resolution)
    c, s = np.cos(origin_yaw), np.sin(origin_yaw)
    origin = [c * corner - s * corner, s * corner + c * corner, origin_yaw]
    return OccupancyGrid(occupied, np.ones_like(occupied), resolution, origin, name="box_room")


# Rooms drawn with exact segments, for the scan matcher. An L-shaped room with a pillar: enough corners to fix all
# three degrees of freedom.
ROOM = [
    ((-4.0, -3.0), (6.0, -3.0)),
    ((6.0, -3.0), (6.0, 1.0)),
    ((6.0, 1.0), (2.0, 1.0)),
    ((2.0, 1.0), (2.0, 5.0)),
    ((2.0, 5.0), (-4.0, 5.0)),
    ((-4.0, 5.0), (-4.0, -3.0)),
    ((-1.0, 0.5), (-0.5, 0.5)),
    ((-0.5, 0.5), (-0.5, 1.0)),
    ((-0.5, 1.0), (-1.0, 1.0)),
    ((-1.0, 1.0), (-1.0, 0.5)),
]
# Two parallel walls, 2 m apart and 200 m long: nothing along the hallway to see.
HALLWAY = [((-100.0, -1.0), (100.0, -1.0)), ((-100.0, 1.0), (100.0, 1.0))]


def _ribs(x_m, y_from_m, y_to_m, pitch_m, depth_m):
    """A wall along y at ``x_m`` whose face zigzags ``depth_m`` deep every ``pitch_m``, as segments."""
    corners = [
        (x_m + depth_m * (k % 2), y_from_m + k * pitch_m) for k in range(round((y_to_m - y_from_m) / pitch_m) + 1)
    ]
    return list(itertools.pairwise(corners))


def _pillar(x_m, y_m, half_m):
    corners = [(x_m - half_m, y_m - half_m), (x_m + half_m, y_m - half_m), (x_m + half_m, y_m + half_m)]
    corners.append((x_m - half_m, y_m + half_m))
    return list(zip(corners, corners[1:] + corners[:1], strict=True))


# A ribbed wall 0.4 m east of the origin, 24 m long (0.3 m pitch, 0.1 m deep), and three pillars 5-10 m to the
# west: a car at the origin facing along the wall sees mostly the ribs, which repeat every 0.6 m.
RIBBED_WALL = _ribs(0.4, -12.0, 12.0, 0.3, 0.1) + _pillar(-6.0, 3.0, 0.3) + _pillar(-4.0, -5.0, 0.3)
RIBBED_WALL += _pillar(-7.0, 8.0, 0.4)


def segment_scan(segments, pose, angles, noise_m=0.0, rng=None):
    """Exact ranges (m) of beams at ``angles`` (rad) from a lidar at ``pose`` to the nearest of ``segments``
    (``((ax, ay), (bx, by))`` in metres), inf where a beam hits none; plus Gaussian noise of ``noise_m``."""
    x, y, theta = pose
    ranges = np.full(len(angles), np.inf)
    dx, dy = np.cos(theta + angles), np.sin(theta + angles)
    for (ax, ay), (bx, by) in segments:
        ex, ey = bx - ax, by - ay
        denominator = dx * ey - dy * ex
        with np.errstate(divide="ignore", invalid="ignore"):
            t = ((ax - x) * ey - (ay - y) * ex) / denominator  # along the beam
            u = ((ax - x) * dy - (ay - y) * dx) / denominator  # along the segment
        hit = (t > 0) & (u >= 0) & (u <= 1)
        ranges = np.where(hit & (t < ranges), t, ranges)
    if noise_m:
        ranges = ranges + rng.normal(0.0, noise_m, len(ranges))
    return ranges


@pytest.fixture(scope="session")
def stata_map():
    """The Stata basement map from ``$RACELAB_MAP_PATH`` (the CI script points it at ../shared/maps)."""
    try:
        return load_map("stata_basement")
    except MapNotFoundError as exc:
        pytest.skip(f"Stata basement map not on the map search path: {exc}")
