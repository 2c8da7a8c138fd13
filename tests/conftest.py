"""Shared fixtures: small maps built in code, and the real Stata basement map from the search path."""

from __future__ import annotations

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


@pytest.fixture(scope="session")
def stata_map():
    """The Stata basement map from ``$RACELAB_MAP_PATH`` (the CI script points it at ../shared/maps)."""
    try:
        return load_map("stata_basement")
    except MapNotFoundError as exc:
        pytest.skip(f"Stata basement map not on the map search path: {exc}")
