"""Occupancy-grid mapping with known poses: a log-odds grid from laser scans, saved as a ROS map_server map.

Each beam updates the cells it crosses with the inverse sensor model of Probabilistic Robotics (ch. 9, "occupancy
grid mapping"): the log-odds of a cell before the beam's end falls by ``l_miss = log(0.4 / 0.6)``, the log-odds of
the cell holding the return rises by ``l_hit = log(0.7 / 0.3)``, from a prior of 0.5. The cells a beam crosses are
those of an Amanatides-Woo traversal from the laser to the return, in a numba kernel. A beam without a return (at
the laser's maximum range) can clear cells up to a given distance, ending in a free cell, or be left out
(:mod:`experiments.carmen.dataset` says which, and why).

The cells the robot drove through are free, whatever the beams say: the robot was there. They are those within
:data:`ROBOT_HALF_WIDTH_M` of the segment from the robot to its laser at each scan, and of the segments joining
consecutive scans' robot positions and consecutive laser positions no longer than :data:`MAX_PATH_STEP_M`. Beams
alone leave a lane of unknown cells ahead of a forward-looking laser in a hallway longer than its range: the beams
that would cross it have no return, and the few that do, within a metre or two of the laser, are a degree apart.
With unknown cells blocking rays and particles (the filter's default), that lane stops the particles that follow the
robot. A 180-degree laser of 10 m range at 5 Hz (181 readings), driven at 2 m/s down the 2.2 m hallways of
``basement_loop``, left the robot's base in an unknown cell at 245 of 2,400 true poses, and the replay lost the pose
for good (14.7 m RMSE, lost 62 % of the time); with the driven cells free, at none after the first scan, and
0.066 m RMSE, none of it lost (0.074 m on the map the simulator drove in). The Intel and ACES maps do not change:
their 80 m lasers see the hallways' ends.

A cell is occupied when its probability is above 0.65 and free below 0.196: map_server's default
``occupied_thresh`` and ``free_thresh``, so that the trinary image (occupied 0, free 254, unknown 205) says what
map_server would read from an image of the probabilities themselves. The grid covers every beam's end and the
laser's positions with a margin, its origin on a multiple of the resolution, with yaw 0.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numba
import numpy as np
from PIL import Image
from scipy import ndimage

from localization.map import OccupancyGrid

LOG_ODDS_HIT = math.log(0.7 / 0.3)
LOG_ODDS_MISS = math.log(0.4 / 0.6)
OCCUPIED_THRESH, FREE_THRESH = 0.65, 0.196
PIXEL_OCCUPIED, PIXEL_FREE, PIXEL_UNKNOWN = 0, 254, 205
MAP_MARGIN_M = 1.0
ROBOT_HALF_WIDTH_M = 0.15
"""Half the width of the lane the robot drove, m: the narrowest robots that log a 2D laser (a 1/10-scale racecar,
0.3 m wide; a Pioneer is 0.38 m, a B21 0.52 m) fill it, so the lane holds no wall where a pose is right. Along the path
alone, particles 5 cm beside the path stood in unknown cells at up to 101 of the poses above."""
MAX_PATH_STEP_M = 1.0
"""Longest step between two scans' positions taken as driven straight through, m. A chord of a path that turns by
up to 90 degrees strays from it by at most ``0.21`` times its length (``L / 2 * tan(22.5 deg)``), 0.21 m for 1 m:
within the body of a robot that carries a laser. Longer steps (the ACES log's scans are up to 38 s apart) are left
out, as they may cut a corner through a wall."""


@dataclass(frozen=True, eq=False)
class Beams:
    """Laser beams in the world: where each starts and ends, and whether it ends in a return.

    Attributes
    ----------
    starts, ends : ndarray, shape (M, 2)
        World points, metres.
    hits : ndarray of bool, shape (M,)
        True where the beam ends in a return; False where it ends where its clearing stops (no return).
    """

    starts: np.ndarray
    ends: np.ndarray
    hits: np.ndarray


def scan_beams(laser_poses, ranges, angles, max_ranges, clear_no_return_m):
    """The beams of scans taken at known laser poses.

    Parameters
    ----------
    laser_poses : ndarray, shape (S, 3)
        World poses of the laser, m and rad.
    ranges, angles : list of S ndarrays, shape (B_s,)
        Each scan's readings (m) and beam angles in the laser frame (rad).
    max_ranges : ndarray, shape (S,)
        Each scan's maximum range, m: a reading at or beyond it is no return.
    clear_no_return_m : float
        How far a beam without a return clears, m (0: such beams are left out).

    Returns
    -------
    Beams
    """
    starts, ends, hits = [], [], []
    for pose, r, a, max_range in zip(laser_poses, ranges, angles, max_ranges, strict=True):
        hit = r < max_range
        keep = hit | (clear_no_return_m > 0.0)
        length = np.where(hit, r, min(clear_no_return_m, max_range))[keep]
        heading = pose[2] + a[keep]
        ends.append(pose[:2] + length[:, None] * np.column_stack([np.cos(heading), np.sin(heading)]))
        starts.append(np.broadcast_to(pose[:2], (length.size, 2)))
        hits.append(hit[keep])
    return Beams(np.concatenate(starts), np.concatenate(ends), np.concatenate(hits))


def robot_path(robot_poses, laser_poses, max_step_m=MAX_PATH_STEP_M):
    """The segments the robot drove along between its scans, as beams without a return.

    Parameters
    ----------
    robot_poses, laser_poses : ndarray, shape (S, 3)
        World poses of the robot and of its laser at each scan, in order, m and rad.
    max_step_m : float
        Longest step between consecutive scans joined by a segment, m.

    Returns
    -------
    Beams
        Each scan's robot-to-laser segment, then the steps of at most ``max_step_m`` from one scan's robot (and
        laser) position to the next one's; ``hits`` all False.
    """
    robot, laser = np.asarray(robot_poses)[:, :2], np.asarray(laser_poses)[:, :2]
    starts, ends = [robot], [laser]
    for points in (robot, laser):
        short = np.hypot(*np.diff(points, axis=0).T) <= max_step_m
        starts.append(points[:-1][short])
        ends.append(points[1:][short])
    starts, ends = np.concatenate(starts), np.concatenate(ends)
    return Beams(starts, ends, np.zeros(len(starts), dtype=bool))


@numba.njit(cache=True)
def _integrate_beams(log_odds, starts, ends, hits, hit_update, miss_update):
    """Add each beam's log-odds updates to ``log_odds`` ``(H, W)``; points in grid units (cells), ``(M, 2)``."""
    height, width = log_odds.shape
    for b in range(starts.shape[0]):
        x0, y0 = starts[b, 0], starts[b, 1]
        dx, dy = ends[b, 0] - x0, ends[b, 1] - y0
        cx, cy = math.floor(x0), math.floor(y0)
        remaining_x = abs(math.floor(ends[b, 0]) - cx)
        remaining_y = abs(math.floor(ends[b, 1]) - cy)
        step_x = 1 if dx > 0.0 else -1
        step_y = 1 if dy > 0.0 else -1
        # Ray parameter t in [0, 1] at the next vertical and horizontal cell boundary, and per cell.
        next_x = ((cx + (step_x > 0)) - x0) / dx if dx != 0.0 else math.inf
        next_y = ((cy + (step_y > 0)) - y0) / dy if dy != 0.0 else math.inf
        delta_x = abs(1.0 / dx) if dx != 0.0 else math.inf
        delta_y = abs(1.0 / dy) if dy != 0.0 else math.inf
        while remaining_x + remaining_y > 0:
            if 0 <= cx < width and 0 <= cy < height:
                log_odds[cy, cx] += miss_update
            if remaining_y == 0 or (remaining_x > 0 and next_x < next_y):
                cx += step_x
                next_x += delta_x
                remaining_x -= 1
            else:
                cy += step_y
                next_y += delta_y
                remaining_y -= 1
        if 0 <= cx < width and 0 <= cy < height:
            log_odds[cy, cx] += hit_update if hits[b] else miss_update


@dataclass(frozen=True, eq=False)
class LogOddsMap:
    """A log-odds occupancy grid: ``log_odds`` ``(H, W)``, row 0 at ``origin`` (x, y) of cell (0, 0)'s corner, and
    the cells the robot drove through, ``driven`` ``(H, W)`` bool."""

    log_odds: np.ndarray
    driven: np.ndarray
    resolution: float
    origin: tuple[float, float]

    def grid(self, name="<map>"):
        """The trinary :class:`~localization.map.OccupancyGrid` (thresholds in the module docstring; driven cells
        free)."""
        probability = 1.0 - 1.0 / (1.0 + np.exp(self.log_odds))
        occupied = (probability > OCCUPIED_THRESH) & ~self.driven
        known = occupied | (probability < FREE_THRESH) | self.driven
        return OccupancyGrid(occupied, known, self.resolution, [*self.origin, 0.0], name=name)


def build_map(beams, resolution, path=None):
    """Map ``beams`` at ``resolution`` metres per cell.

    Parameters
    ----------
    beams : Beams
    resolution : float
        Metres per cell.
    path : Beams, optional
        The segments the robot drove along (:func:`robot_path`): the cells they cross are free.

    Returns
    -------
    LogOddsMap
        Covering every beam's and path segment's start and end with :data:`MAP_MARGIN_M` around.
    """
    path = Beams(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0, dtype=bool)) if path is None else path
    points = np.concatenate([beams.starts, beams.ends, path.starts, path.ends])
    low = np.floor((points.min(axis=0) - MAP_MARGIN_M) / resolution) * resolution
    cells = np.ceil((points.max(axis=0) + MAP_MARGIN_M - low) / resolution).astype(np.int64)
    log_odds = np.zeros((cells[1], cells[0]), dtype=np.float64)
    _integrate_beams(
        log_odds,
        (beams.starts - low) / resolution,
        (beams.ends - low) / resolution,
        beams.hits,
        LOG_ODDS_HIT,
        LOG_ODDS_MISS,
    )
    crossed = np.zeros_like(log_odds)
    _integrate_beams(crossed, (path.starts - low) / resolution, (path.ends - low) / resolution, path.hits, 1.0, 1.0)
    radius = round(ROBOT_HALF_WIDTH_M / resolution)
    offsets = np.arange(-radius, radius + 1)
    disc = np.hypot(*np.meshgrid(offsets, offsets)) <= radius
    driven = ndimage.binary_dilation(crossed > 0.0, structure=disc)
    origin = (round(float(low[0]), 9), round(float(low[1]), 9))
    return LogOddsMap(log_odds, driven, float(resolution), origin)


def endpoints_near_occupied(grid, points):
    """Fraction of world ``points`` ``(N, 2)`` in an occupied cell or one of its eight neighbours (0 to 1)."""
    near = ndimage.binary_dilation(grid.occupied, structure=np.ones((3, 3), dtype=bool))
    cells = grid.world_to_cell(points)
    inside = grid.contains_cell(cells)
    cols, rows = np.where(inside, cells[:, 0], 0), np.where(inside, cells[:, 1], 0)
    return float(np.mean(inside & near[rows, cols]))


def save_map_server(grid, yaml_path):
    """Write ``grid`` as a map_server map: ``yaml_path`` and a trinary PGM beside it, named after it.

    Returns
    -------
    Path
        The image written.
    """
    yaml_path = Path(yaml_path)
    image_path = yaml_path.with_suffix(".pgm")
    pixels = np.full(grid.occupied.shape, PIXEL_UNKNOWN, dtype=np.uint8)
    pixels[grid.known] = PIXEL_FREE
    pixels[grid.occupied] = PIXEL_OCCUPIED
    Image.fromarray(pixels[::-1]).save(image_path)  # the image's top row is the map's far edge
    x, y, yaw = (float(v) for v in grid.origin)
    yaml_path.write_text(
        f"image: {image_path.name}\n"
        f"resolution: {grid.resolution}\n"
        f"origin: [{x!r}, {y!r}, {yaw!r}]\n"
        "negate: 0\n"
        f"occupied_thresh: {OCCUPIED_THRESH}\n"
        f"free_thresh: {FREE_THRESH}\n"
        "mode: trinary\n"
    )
    return image_path
