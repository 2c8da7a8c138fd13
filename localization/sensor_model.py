"""The 4-part beam sensor model of the RSS localization lab, with its precomputed table.

For a beam whose expected range is ``d`` and measured range ``z`` (both in pixels: metres divided by
``resolution * lidar_scale_to_map_scale``, clipped to ``[0, z_max]`` and rounded), the likelihood is the mixture

    p(z | d) = alpha_hit p_hit + alpha_short p_short + alpha_max p_max + alpha_rand p_rand

with ``p_hit`` a Gaussian around ``d`` (``sigma_hit`` pixels) normalised over ``z`` in each column before mixing,
``p_short = 2 / d (1 - z / d)`` for ``0 <= z <= d`` (``d != 0``), ``p_max = 1`` at ``z = z_max`` and
``p_rand = 1 / z_max``. The mixed table is normalised per column, ``sensor_model_table[z, d]``. A scan's
likelihood at a particle is the product over beams raised to ``squash_exponent`` (1 / 2.2), computed as a sum of
logs so that any number of beams stays finite.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from localization import raycast
from localization.raycast import LookupRangeMethod, heading_bins, lookup_column, lookup_row

INVALID_RANGE_POLICIES = ("max", "drop")
DROPPED_BEAM = -1


@numba.njit(cache=True, inline="always")
def _expected_px(range_m, inv_px, z_max):
    d = int(range_m * inv_px + 0.5)  # truncation rounds: ranges are never negative
    return z_max if d > z_max else d


@numba.njit(cache=True, parallel=True)
def _log_likelihood_lookup(
    table, free_index, grid_poses, beam_bins, bins_per_radian, quantum, z_px, log_table, inv_px, out
):
    """Fused ray lookup and table scoring: the sum over beams of ``log p(z | d)`` for each pose."""
    n_bins = table.shape[1]
    z_max = log_table.shape[0] - 1
    for p in numba.prange(grid_poses.shape[0]):
        row = lookup_row(free_index, grid_poses[p, 0], grid_poses[p, 1])
        base = heading_bins(grid_poses[p, 2], bins_per_radian, n_bins)
        total = 0.0
        for b in range(beam_bins.shape[0]):
            z = z_px[b]
            if z == DROPPED_BEAM:
                continue
            d = 0
            if row >= 0:
                d = _expected_px(table[row, lookup_column(base, beam_bins[b], n_bins)] * quantum, inv_px, z_max)
            total += log_table[z, d]
        out[p] = total


@numba.njit(cache=True)
def _lidar_grid_poses(particles, offset, origin, cos_yaw, sin_yaw, resolution):
    """World particle poses ``(N, 3)`` to the grid poses (cells, grid heading) of lidars ``offset`` m ahead."""
    out = np.empty_like(particles)
    for i in range(particles.shape[0]):
        theta = particles[i, 2]
        dx = particles[i, 0] + offset * math.cos(theta) - origin[0]
        dy = particles[i, 1] + offset * math.sin(theta) - origin[1]
        out[i, 0] = (dx * cos_yaw + dy * sin_yaw) / resolution
        out[i, 1] = (dy * cos_yaw - dx * sin_yaw) / resolution
        out[i, 2] = theta - origin[2]
    return out


@numba.njit(cache=True)
def _measured_pixels(observation, range_min, pixel_m, z_max, invalid_value):
    """Ranges ``(B,)`` in metres to table rows; NaN, infinite, negative or short ranges get ``invalid_value``."""
    out = np.empty(observation.shape[0], dtype=np.int64)
    for b in range(observation.shape[0]):
        z = observation[b]
        if math.isfinite(z) and z >= range_min and z >= 0.0:
            out[b] = min(math.floor(z / pixel_m + 0.5), z_max)
        else:
            out[b] = invalid_value
    return out


@numba.njit(cache=True, parallel=True)
def _log_likelihood_ranges(ranges, z_px, log_table, inv_px, out):
    """Table scoring of ray-cast ranges ``(N, B)`` in metres: the sum over beams of ``log p(z | d)``."""
    z_max = log_table.shape[0] - 1
    for p in numba.prange(ranges.shape[0]):
        total = 0.0
        for b in range(ranges.shape[1]):
            z = z_px[b]
            if z != DROPPED_BEAM:
                total += log_table[z, _expected_px(ranges[p, b], inv_px, z_max)]
        out[p] = total


class SensorModel:
    """Beam sensor model with the lab's parameters and precomputed table.

    Parameters
    ----------
    grid : OccupancyGrid
        The map rays are cast in.
    alpha_hit, alpha_short, alpha_max, alpha_rand : float
        Mixture weights (lab: 0.74, 0.07, 0.07, 0.12).
    sigma_hit : float
        Standard deviation of ``p_hit``, pixels (lab: 8.0).
    table_width : int
        Table side; ``z_max = table_width - 1`` pixels (lab: 201).
    squash_exponent : float
        Power applied to the product over beams (lab: 1 / 2.2).
    lidar_scale_to_map_scale : float
        Scale between lidar metres and map metres (lab: 1.0).
    num_beams_per_particle : int
        Beams used per scan, spread evenly over the field of view (lab: 100).
    scan_field_of_view : float
        Field of view the beams are spread over, radians (lab: 4.71).
    scan_theta_discretization : int
        Heading bins of the ``lookup`` range method (lab: 500).
    range_method : {"lookup", "ray_marching", "exact"}
        How expected ranges are computed (see :mod:`localization.raycast`).
    lidar_offset_x : float
        The lidar's distance ahead of the particle's frame, metres; 0 treats particles as lidar poses (the lab).
    invalid_ranges : {"max", "drop"}
        What a NaN, infinite, negative or below-``range_min`` measurement becomes: a max-range return (``"max"``,
        as a lidar reports no echo) or a beam left out of the product (``"drop"``).
    range_min : float
        Measurements below this are invalid, metres.
    """

    def __init__(
        self,
        grid,
        alpha_hit=0.74,
        alpha_short=0.07,
        alpha_max=0.07,
        alpha_rand=0.12,
        sigma_hit=8.0,
        table_width=201,
        squash_exponent=1.0 / 2.2,
        lidar_scale_to_map_scale=1.0,
        num_beams_per_particle=100,
        scan_field_of_view=4.71,
        scan_theta_discretization=500,
        range_method="lookup",
        lidar_offset_x=0.0,
        invalid_ranges="max",
        range_min=0.0,
    ):
        alphas = (alpha_hit, alpha_short, alpha_max, alpha_rand)
        if min(alphas) < 0 or sum(alphas) <= 0:
            raise ValueError(f"sensor model alphas must be non-negative with a positive sum, got {alphas}")
        if not sigma_hit > 0:
            raise ValueError(f"sigma_hit must be a positive number of pixels, got {sigma_hit!r}")
        if int(table_width) != table_width or table_width < 2:
            raise ValueError(f"table_width must be an integer >= 2, got {table_width!r}")
        if int(num_beams_per_particle) != num_beams_per_particle or num_beams_per_particle < 1:
            raise ValueError(f"num_beams_per_particle must be a positive integer, got {num_beams_per_particle!r}")
        if invalid_ranges not in INVALID_RANGE_POLICIES:
            raise ValueError(f"invalid_ranges must be one of {list(INVALID_RANGE_POLICIES)}, got {invalid_ranges!r}")
        if not lidar_scale_to_map_scale > 0:
            raise ValueError(f"lidar_scale_to_map_scale must be positive, got {lidar_scale_to_map_scale!r}")
        self.grid = grid
        self.alpha_hit, self.alpha_short, self.alpha_max, self.alpha_rand = (float(a) for a in alphas)
        self.sigma_hit = float(sigma_hit)
        self.table_width = int(table_width)
        self.z_max = self.table_width - 1
        self.squash_exponent = float(squash_exponent)
        self.lidar_scale_to_map_scale = float(lidar_scale_to_map_scale)
        self.num_beams_per_particle = int(num_beams_per_particle)
        self.scan_field_of_view = float(scan_field_of_view)
        self.lidar_offset_x = float(lidar_offset_x)
        self.invalid_ranges = invalid_ranges
        self.range_min = float(range_min)
        self.pixel_m = grid.resolution * self.lidar_scale_to_map_scale
        self.max_range = self.z_max * self.pixel_m
        self.beam_angles = np.linspace(
            -self.scan_field_of_view / 2, self.scan_field_of_view / 2, self.num_beams_per_particle
        )
        options = {"theta_discretization": scan_theta_discretization} if range_method == "lookup" else {}
        self.range_method = raycast.range_method(grid, range_method, max_range=self.max_range, **options)
        self.sensor_model_table = None
        self.precompute_sensor_model()

    def precompute_sensor_model(self):
        """Fill :attr:`sensor_model_table`: ``(table_width, table_width)``, indexed ``[z_px, d_px]``, unit columns."""
        z = np.arange(self.table_width, dtype=float)[:, None]
        d = np.arange(self.table_width, dtype=float)[None, :]
        p_hit = np.exp(-0.5 * ((z - d) / self.sigma_hit) ** 2) / (self.sigma_hit * math.sqrt(2 * math.pi))
        p_hit = p_hit / p_hit.sum(axis=0, keepdims=True)
        with np.errstate(divide="ignore", invalid="ignore"):
            p_short = np.where((z <= d) & (d > 0), 2.0 / d * (1.0 - z / d), 0.0)
        p_max = np.where(z == self.z_max, 1.0, 0.0) * np.ones_like(d)
        p_rand = np.full((self.table_width, self.table_width), 1.0 / self.z_max)
        table = self.alpha_hit * p_hit + self.alpha_short * p_short + self.alpha_max * p_max + self.alpha_rand * p_rand
        self.sensor_model_table = table / table.sum(axis=0, keepdims=True)
        # float32 halves the table to 160 kB so that it stays in the L2 cache of the scoring loop.
        self._log_table = np.log(np.maximum(self.sensor_model_table, np.finfo(np.float32).tiny)).astype(np.float32)

    def measured_pixels(self, observation):
        """Measured ranges ``(B,)`` in metres to table rows ``(B,)`` int64; invalid beams per ``invalid_ranges``.

        Invalid beams (NaN, infinite, negative, below ``range_min``) become ``z_max`` or ``-1`` (dropped).
        """
        observation = np.asarray(observation, dtype=float).reshape(-1)
        invalid = self.z_max if self.invalid_ranges == "max" else DROPPED_BEAM
        return _measured_pixels(observation, float(self.range_min), float(self.pixel_m), int(self.z_max), invalid)

    def lidar_poses(self, particles):
        """Particle poses ``(N, 3)`` to the lidar's poses ``lidar_offset_x`` ahead of them, ``(N, 3)``."""
        particles = np.atleast_2d(np.asarray(particles, dtype=float))
        if self.lidar_offset_x == 0.0:
            return particles
        lidar = particles.copy()
        lidar[:, 0] += self.lidar_offset_x * np.cos(particles[:, 2])
        lidar[:, 1] += self.lidar_offset_x * np.sin(particles[:, 2])
        return lidar

    def log_likelihood(self, particles, observation, angles=None):
        """Squashed log-likelihood of a scan at each particle.

        Parameters
        ----------
        particles : ndarray, shape (N, 3)
            Particle poses in the world.
        observation : ndarray, shape (B,)
            Measured ranges, metres.
        angles : ndarray, shape (B,), optional
            Beam angles relative to the lidar, radians; :attr:`beam_angles` when omitted.

        Returns
        -------
        ndarray, shape (N,)
            ``squash_exponent * sum_b log p(z_b | d_b)``, finite.
        """
        angles = self.beam_angles if angles is None else np.asarray(angles, dtype=float)
        observation = np.asarray(observation, dtype=float)
        if observation.shape != angles.shape:
            raise ValueError(f"observation has shape {observation.shape} but there are {angles.shape[0]} beam angles")
        z_px = self.measured_pixels(observation)
        inv_px = 1.0 / self.pixel_m
        method = self.range_method
        if isinstance(method, LookupRangeMethod):
            grid = self.grid
            particles = np.ascontiguousarray(np.atleast_2d(np.asarray(particles, dtype=float)))
            grid_poses = _lidar_grid_poses(
                particles, self.lidar_offset_x, grid.origin, grid.cos_yaw, grid.sin_yaw, grid.resolution
            )
            out = np.empty(grid_poses.shape[0])
            _log_likelihood_lookup(
                method.table,
                method.free_index,
                grid_poses,
                method.beam_bins(angles),
                method.bins_per_radian,
                method.quantum,
                z_px,
                self._log_table,
                inv_px,
                out,
            )
        else:
            lidar = self.lidar_poses(particles)
            out = np.empty(lidar.shape[0])
            ranges = method.ranges(lidar, angles)
            _log_likelihood_ranges(ranges, z_px, self._log_table, inv_px, out)
        return out * self.squash_exponent

    def evaluate(self, particles, observation):
        """The lab's sensor model: the squashed product of beam likelihoods at each particle.

        Parameters
        ----------
        particles : ndarray, shape (N, 3)
        observation : ndarray, shape (num_beams_per_particle,)
            Ranges in metres, already downsampled to the beams of :attr:`beam_angles`.

        Returns
        -------
        ndarray, shape (N,)
            ``prod_b p(z_b | d_b) ** squash_exponent``. With very many beams this can underflow to 0; the
            particle filter uses :meth:`log_likelihood`, which cannot.
        """
        return np.exp(self.log_likelihood(particles, observation))

    def select_beams(self, scan_angles):
        """Indices of ``num_beams_per_particle`` beams of a full scan, evenly spread over the field of view.

        Parameters
        ----------
        scan_angles : ndarray, shape (M,)
            Increasing beam angles of the full scan relative to the lidar, radians.

        Returns
        -------
        ndarray of int64, shape (num_beams_per_particle,)
            Indices into the scan, nearest to evenly spaced angles over ``scan_field_of_view`` (clipped to the
            scan's own extent).
        """
        scan_angles = np.asarray(scan_angles, dtype=float)
        if scan_angles.size < 2:
            return np.zeros(self.num_beams_per_particle if scan_angles.size else 0, dtype=np.int64)
        half = self.scan_field_of_view / 2
        lo, hi = max(-half, scan_angles[0]), min(half, scan_angles[-1])
        targets = np.linspace(lo, hi, self.num_beams_per_particle)
        right = np.clip(np.searchsorted(scan_angles, targets), 1, scan_angles.size - 1)
        left = right - 1
        nearer_left = (targets - scan_angles[left]) <= (scan_angles[right] - targets)
        return np.where(nearer_left, left, right)
