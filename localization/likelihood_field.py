"""The likelihood field sensor model (Probabilistic Robotics table 6.3), the default of nav2 amcl and of Beluga.

A beam measured at range ``z`` and angle ``a`` from a lidar at ``(x, y, theta)`` ends at
``(x + z cos(theta + a), y + z sin(theta + a))``. The model scores it by the distance ``d`` from that end to the
nearest obstacle of the map, clipped at ``likelihood_max_distance``:

    p(z) = likelihood_z_hit N(d; 0, likelihood_sigma_hit) + likelihood_z_rand / max_range

with ``N`` the normalised Gaussian density. An end off the map is ``likelihood_max_distance`` from everything.
Max-range returns (``z >= max_range``) and invalid readings (NaN, infinite, negative, below ``range_min``) are
skipped, as in nav2 amcl, whatever ``invalid_ranges`` says. A scan's log-likelihood at a particle is
``squash_exponent * sum_b log p(z_b)`` over the scored beams: the product of beam likelihoods raised to
``squash_exponent``, as the beam model squashes it.

No ray is cast. ``log p`` is precomputed once for every cell of the map (float32, ``(height, width)``), from the
exact Euclidean distance between the cell's centre and the nearest surface: a blocked cell (unknown cells
included where the grid blocks them, as for ray casting) next to a free one, where a beam can end. The inside of
a blocked region is not a surface, so a beam that ends deep in unknown space or inside a thick wall (a wrong pose
seeing through a wall) scores as far from any obstacle, not as a hit; scoring a beam is one lookup. Only cells
of the map are obstacles: unlike
:attr:`OccupancyGrid.distance_field <localization.map.OccupancyGrid.distance_field>`, which counts a ring around
the map as blocked so that sphere tracing stops at the edge, the map's edge is not a wall
here. Measured ranges are lidar metres and become map metres through ``lidar_scale_to_map_scale``;
``likelihood_sigma_hit`` and ``likelihood_max_distance`` are map metres (the same at the usual scale of 1).

Where nav2 amcl's ``LikelihoodFieldModel`` differs: it leaves the Gaussian unnormalised (``z_hit exp(-d^2 / (2
sigma^2))``) and combines beams as ``1 + sum_b p_b^3`` instead of the product; this model follows the book, so its
log-likelihoods are comparable with the beam model's.
"""

from __future__ import annotations

import math
from typing import Any

import numba
import numpy as np
from scipy import ndimage

from localization.map import OccupancyGrid
from localization.sensor_model import LidarModel, SensorConfig, skipping_sum


@numba.njit(cache=True, parallel=True)
def _log_likelihood_field(
    log_field: np.ndarray, log_off_map: float, grid_poses: np.ndarray, ends: np.ndarray, out: np.ndarray
) -> None:
    """Sum over beams of ``log p`` at each pose: one lookup per beam end.

    Parameters
    ----------
    log_field : ndarray of float32, shape (height, width)
        ``log p`` of a beam ending in each cell.
    log_off_map : float
        ``log p`` of a beam ending off the map.
    grid_poses : ndarray, shape (N, 3)
        Lidar poses in the grid: cells and radians.
    ends : ndarray, shape (K, 2)
        The scored beams' ends in the lidar's frame, cells.
    out : ndarray, shape (N,)
        Filled with the sums.
    """
    height, width = log_field.shape
    for p in numba.prange(grid_poses.shape[0]):
        gx = grid_poses[p, 0]
        gy = grid_poses[p, 1]
        c = math.cos(grid_poses[p, 2])
        s = math.sin(grid_poses[p, 2])
        total = 0.0
        for b in range(ends.shape[0]):
            ex = gx + c * ends[b, 0] - s * ends[b, 1]
            ey = gy + s * ends[b, 0] + c * ends[b, 1]
            if 0.0 <= ex < width and 0.0 <= ey < height:  # False for NaN
                total += log_field[int(ey), int(ex)]  # truncation is floor here: both are non-negative
            else:
                total += log_off_map
        out[p] = total


@numba.njit(cache=True, parallel=True)
def _log_likelihood_field_skipping(
    log_field: np.ndarray,
    log_off_map: float,
    obstacle_distance: np.ndarray,
    agree_m: float,
    min_agreeing: float,
    max_skipped_share: float,
    grid_poses: np.ndarray,
    ends: np.ndarray,
    out: np.ndarray,
) -> int:
    """:func:`_log_likelihood_field` with beam skipping (:func:`~localization.sensor_model.skipping_sum`), a beam
    agreeing with a particle when its end is within ``agree_m`` of an obstacle (``obstacle_distance``, metres per
    cell). Returns how many beams were left out."""
    height, width = log_field.shape
    n = grid_poses.shape[0]
    beams = ends.shape[0]
    logs = np.empty((n, beams))
    agrees = np.zeros((n, beams), dtype=np.bool_)
    for p in numba.prange(n):
        gx = grid_poses[p, 0]
        gy = grid_poses[p, 1]
        c = math.cos(grid_poses[p, 2])
        s = math.sin(grid_poses[p, 2])
        for b in range(beams):
            ex = gx + c * ends[b, 0] - s * ends[b, 1]
            ey = gy + s * ends[b, 0] + c * ends[b, 1]
            if 0.0 <= ex < width and 0.0 <= ey < height:  # False for NaN
                logs[p, b] = log_field[int(ey), int(ex)]
                agrees[p, b] = obstacle_distance[int(ey), int(ex)] <= agree_m
            else:
                logs[p, b] = log_off_map
    return skipping_sum(logs, agrees, np.ones(beams, dtype=np.bool_), min_agreeing, max_skipped_share, out)


def obstacle_distances(grid: OccupancyGrid, max_distance_m: float) -> np.ndarray:
    """Distance from each cell's centre to the nearest surface cell's centre (a blocked cell with a free one among
    its 8 neighbours), clipped at ``max_distance_m``.

    Parameters
    ----------
    grid : OccupancyGrid
    max_distance_m : float
        The clip, metres; every cell's distance when no cell is blocked.

    Returns
    -------
    ndarray, shape (height, width)
        Metres, 0 in surface cells. Cells outside the map are not obstacles.
    """
    surface = grid.blocked & ndimage.binary_dilation(grid.free, structure=np.ones((3, 3), dtype=bool))
    if not surface.any():
        return np.full(surface.shape, float(max_distance_m))
    distances = ndimage.distance_transform_edt(~surface, sampling=grid.resolution)
    return np.minimum(distances, max_distance_m)


class LikelihoodFieldModel(LidarModel):
    """The likelihood field model: each beam end scored by its distance to the nearest obstacle.

    The same interface as :class:`~localization.sensor_model.SensorModel` for the particle filter
    (:meth:`log_likelihood`, :meth:`select_beams`, :attr:`squash_exponent`, :meth:`evaluate`,
    :meth:`lidar_poses`), from the same :class:`~localization.sensor_model.SensorConfig`; it uses the
    ``likelihood_*`` settings, ``max_range``, ``range_min``, ``lidar_offset_x``, ``lidar_scale_to_map_scale``,
    ``squash_exponent`` and the beam selection settings, and casts no ray (``range_method`` and the beam model's
    table settings do not apply).

    Parameters
    ----------
    grid : OccupancyGrid
        The map.
    config : SensorConfig, optional
        The settings; :class:`~localization.sensor_model.SensorConfig`'s defaults when omitted.
    **settings
        Any :class:`~localization.sensor_model.SensorConfig` field, overriding ``config``.

    Attributes
    ----------
    obstacle_distance : ndarray of float32, shape (height, width)
        Distance from each cell's centre to the nearest obstacle, clipped at ``likelihood_max_distance``, map
        metres.
    log_field : ndarray of float32, shape (height, width)
        ``log p`` of a beam ending in each cell (read-only).
    log_off_map : float
        ``log p`` of a beam ending off the map: that of ``likelihood_max_distance``.

    Raises
    ------
    ValueError
        For a setting of the wrong type or out of range, naming it.
    """

    def __init__(self, grid: OccupancyGrid, config: SensorConfig | None = None, **settings: Any) -> None:
        super().__init__(grid, config, **settings)
        max_distance = self.config.likelihood_max_distance
        self.obstacle_distance = obstacle_distances(grid, max_distance).astype(np.float32)
        # float32 halves the field (9 MB on the Stata basement) for the scoring loop's random lookups.
        self.log_field = self.beam_log_likelihood(self.obstacle_distance).astype(np.float32)
        self.log_field.setflags(write=False)
        self.log_off_map = float(np.float32(self.beam_log_likelihood(np.array([max_distance]))[0]))
        self._cells_per_lidar_m = 1.0 / (self.config.lidar_scale_to_map_scale * grid.resolution)

    def beam_log_likelihood(self, distance_m: np.ndarray) -> np.ndarray:
        """``log p`` of beams ending ``distance_m`` map metres (any shape) from the nearest obstacle, float64.

        ``log(likelihood_z_hit N(d; 0, likelihood_sigma_hit) + likelihood_z_rand / max_range)`` with ``d`` clipped
        at ``likelihood_max_distance``; at least ``log`` of float32's smallest normal number, so always finite.
        """
        c = self.config
        sigma = c.likelihood_sigma_hit
        d = np.minimum(np.asarray(distance_m, dtype=float), c.likelihood_max_distance)
        hit = np.exp(-0.5 * (d / sigma) ** 2) / (sigma * math.sqrt(2.0 * math.pi))
        p = c.likelihood_z_hit * hit + c.likelihood_z_rand / c.max_range
        return np.log(np.maximum(p, np.finfo(np.float32).tiny))

    def scored_beams(self, observation: np.ndarray) -> np.ndarray:
        """Which measured ranges ``(B,)`` (m) the model scores, ``(B,)`` bool: valid readings short of
        ``max_range``."""
        observation = np.asarray(observation, dtype=float).reshape(-1)
        scored = self.valid_ranges(observation)
        scored[scored] = observation[scored] < self.max_range
        return scored

    def log_likelihood(
        self,
        particles: np.ndarray,
        observation: np.ndarray,
        angles: np.ndarray | None = None,
        skip_beams: bool = False,
    ) -> np.ndarray:
        """Squashed log-likelihood of a scan at each particle.

        Parameters
        ----------
        particles : ndarray, shape (N, 3)
            Particle poses in the world, m and rad; the lidar is ``lidar_offset_x`` ahead of each.
        observation : ndarray, shape (B,)
            Measured ranges, metres.
        angles : ndarray, shape (B,), optional
            Beam angles relative to the lidar, radians; :attr:`beam_angles` when omitted.
        skip_beams : bool, optional
            With ``beam_skip_distance`` above 0, leave out the beams whose ends lie farther than it from every
            obstacle at too many particles (``beam_skip_threshold``, ``beam_skip_error_threshold``) and scale the
            sum up to every scored beam. :attr:`skipped_beams` says how many were left out.

        Returns
        -------
        ndarray, shape (N,)
            ``squash_exponent * sum_b log p(z_b)`` over the scored beams (:meth:`scored_beams`), finite; 0 when
            no beam is scored.

        Raises
        ------
        ValueError
            If there are not as many ranges as angles.
        """
        observation, angles = self._scan(observation, angles)
        scored = self.scored_beams(observation)
        reach = observation[scored] * self._cells_per_lidar_m
        beam = angles[scored]
        ends = np.column_stack([reach * np.cos(beam), reach * np.sin(beam)])
        grid_poses = self.lidar_grid_poses(particles)
        out = np.empty(grid_poses.shape[0])
        config = self.config
        if skip_beams and config.beam_skip_distance > 0:
            self.skipped_beams = _log_likelihood_field_skipping(
                self.log_field,
                self.log_off_map,
                self.obstacle_distance,
                config.beam_skip_distance,
                config.beam_skip_threshold * grid_poses.shape[0],
                config.beam_skip_error_threshold,
                grid_poses,
                ends,
                out,
            )
        else:
            self.skipped_beams = 0
            _log_likelihood_field(self.log_field, self.log_off_map, grid_poses, ends, out)
        return out * self.squash_exponent
