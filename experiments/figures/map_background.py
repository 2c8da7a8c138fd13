"""The map under a run's trajectory: found from the run's manifest, drawn in world coordinates.

The manifest records the map's YAML path on the machine that ran it. A run folder copied elsewhere may not find it
there, so the map's name (the file's stem) is then looked up on the map search path; a run whose map is nowhere
is drawn on a blank background rather than not at all.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from localization.map import MapFileError, MapNotFoundError, load_map
from racesim.render import UNKNOWN_RGB, map_raster

_log = logging.getLogger(__name__)


def load_run_map(run):
    """The run's OccupancyGrid, or None (logged) when neither its recorded path nor its name finds it."""
    recorded = run.manifest.get("map")
    if not recorded:
        return None
    for candidate in (recorded, Path(recorded).stem):
        try:
            return load_map(candidate)
        except (MapNotFoundError, MapFileError, OSError):
            continue
    _log.warning(
        "%s: map %s not found (nor %r on the map search path): drawing without it",
        run.path,
        recorded,
        Path(recorded).stem,
    )
    return None


def map_bounds(grid):
    """World ``(x_range, y_range)`` of the whole map (its origin yaw honoured), m."""
    corners = grid.grid_to_world([[0, 0], [grid.width, 0], [0, grid.height], [grid.width, grid.height]])
    return (float(corners[:, 0].min()), float(corners[:, 0].max())), (
        float(corners[:, 1].min()),
        float(corners[:, 1].max()),
    )


def view_around(points, margin_m, limit=None):
    """The bounding box of ``points`` ``(N, 2)`` plus ``margin_m``, optionally clipped to ``limit``.

    Parameters
    ----------
    points : ndarray, shape (N, 2)
        World points, m; non-finite rows are ignored.
    margin_m : float
    limit : tuple of (x_range, y_range), optional
        The view never extends past this box.

    Returns
    -------
    tuple of (x_range, y_range)
    """
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    points = points[np.all(np.isfinite(points), axis=1)]
    if not len(points):
        points = np.zeros((1, 2))
    low, high = points.min(axis=0) - margin_m, points.max(axis=0) + margin_m
    if limit is not None:
        low = np.maximum(low, [limit[0][0], limit[1][0]])
        high = np.minimum(high, [limit[0][1], limit[1][1]])
    return (float(low[0]), float(high[0])), (float(low[1]), float(high[1]))


def draw_map(axes, grid, x_range, y_range, max_pixels=1200, interpolation="antialiased"):
    """Draw ``grid`` over ``x_range`` x ``y_range`` (m) on ``axes``, at most ``max_pixels`` across; equal aspect.

    Off the map reads as unknown (grey), as does the whole view without a map (``grid`` None). Returns the
    AxesImage (None without a map).
    """
    axes.set_facecolor(np.array(UNKNOWN_RGB) / 255.0)
    if grid is not None:
        pixel_m = max(grid.resolution, max(x_range[1] - x_range[0], y_range[1] - y_range[0]) / max_pixels)
        image = map_raster(grid, x_range, y_range, pixel_m)
        drawn = axes.imshow(image, extent=(*x_range, *y_range), interpolation=interpolation, zorder=0)
    else:
        drawn = None
    axes.set_xlim(x_range)
    axes.set_ylim(y_range)
    axes.set_aspect("equal")
    axes.grid(False)
    return drawn
