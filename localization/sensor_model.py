"""The 4-part beam sensor model of the RSS localization lab, with its precomputed table.

For a beam whose expected range is ``d`` and measured range ``z`` (both in table pixels, clipped to ``[0, z_max]``
and rounded), the likelihood is the mixture

    p(z | d) = alpha_hit p_hit + alpha_short p_short + alpha_max p_max + alpha_rand p_rand

with ``p_hit`` a Gaussian around ``d`` (``sigma_hit`` pixels) normalised over ``z`` in each column before mixing,
``p_short = 2 / d (1 - z / d)`` for ``0 <= z <= d`` (``d != 0``), ``p_max = 1`` at ``z = z_max`` and
``p_rand = 1 / z_max``. The mixed table is normalised per column, ``sensor_model_table[z, d]``. A scan's
likelihood at a particle is the product over beams raised to ``squash_exponent`` (1 / 2.2), computed as a sum of
logs so that any number of beams stays finite.

A table pixel is ``max_range / z_max`` metres of the lidar's (``z_max = table_width - 1``), so the table spans
the lidar's range: measured ranges are divided by it, and ray-cast ranges, in map metres, are first multiplied by
``lidar_scale_to_map_scale`` (lidar metres per map metre). Rays are cast no farther than ``max_range`` and a return
at or beyond it is a max-range return (``z = z_max``). ``table_width = 0`` sizes the table to keep the lab's pixel,
:data:`TABLE_PIXEL_M` (its 10 m over 201 pixels), at any range (:func:`table_width_for`). ``sigma_hit`` is in these
pixels: 8 px is 0.4 m with the lab's pixel, but the lab's fixed ``table_width`` of 201 on a 30 m lidar makes it
1.2 m.

What does not depend on how a beam is scored is :class:`LidarModel`, the base of this model and of the likelihood
field (:mod:`localization.likelihood_field`): the settings, the beams scored from a full scan
(:meth:`~LidarModel.select_beams`), the lidar's pose ``lidar_offset_x`` ahead of a particle and which ranges are
valid. :class:`SensorConfig` holds both models' settings; its ``sensor_model`` names the one the filter builds
(:func:`localization.sensor_models.sensor_model_from_config`).
"""

from __future__ import annotations

import abc
import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numba
import numpy as np

from localization import raycast
from localization.cell_table import CellTable
from localization.lane_table import lane_range, start_is_free
from localization.map import OccupancyGrid
from localization.raycast import LookupRangeMethod, heading_bins, lookup_column, lookup_row
from localization.settings import check_settings, setting

TABLE_PIXEL_M = 0.05
"""The table pixel ``table_width = 0`` keeps, lidar metres: the lab's, its 10 m over 200 pixels."""

MAX_TABLE_WIDTH = 4001
"""The widest table ``table_width = 0`` makes (128 MB of float64, its float32 logs half that): the lab's pixel up to
200 m of range; beyond, the pixel grows."""

INVALID_RANGE_POLICIES = ("max", "drop")
DROPPED_BEAM = -1
SENSOR_MODEL_NAMES = ("beam", "likelihood_field")
"""The sensor models :class:`SensorConfig`'s ``sensor_model`` chooses from (built by
:func:`localization.sensor_models.sensor_model_from_config`)."""


@numba.njit(cache=True, inline="always")
def _expected_px(range_m: float, inv_px: float, z_max: int) -> int:
    d = int(range_m * inv_px + 0.5)  # truncation rounds: ranges are never negative
    return z_max if d > z_max else d


@numba.njit(cache=True, parallel=True)
def _log_likelihood_cells(
    table: np.ndarray,
    free_index: np.ndarray,
    grid_poses: np.ndarray,
    beam_bins: np.ndarray,
    bins_per_radian: float,
    quantum: float,
    z_px: np.ndarray,
    log_table: np.ndarray,
    inv_px: float,
    out: np.ndarray,
) -> None:
    """Fused ray lookup in a :class:`CellTable` and table scoring: the sum over beams of ``log p(z | d)``."""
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


@numba.njit(cache=True, parallel=True)
def _log_likelihood_lanes(
    lanes: tuple,
    blocked: np.ndarray,
    grid_poses: np.ndarray,
    beam_bins: np.ndarray,
    bins_per_radian: float,
    n_bins: int,
    max_cells: float,
    resolution: float,
    z_px: np.ndarray,
    log_table: np.ndarray,
    inv_px: float,
    out: np.ndarray,
) -> None:
    """Fused ray lookup in a :class:`~localization.lane_table.LaneTable` and table scoring, per pose."""
    z_max = log_table.shape[0] - 1
    for p in numba.prange(grid_poses.shape[0]):
        gx = grid_poses[p, 0]
        gy = grid_poses[p, 1]
        free = start_is_free(blocked, gx, gy)
        base = heading_bins(grid_poses[p, 2], bins_per_radian, n_bins)
        total = 0.0
        for b in range(beam_bins.shape[0]):
            z = z_px[b]
            if z == DROPPED_BEAM:
                continue
            d = 0
            if free:
                cells = min(lane_range(lanes, gx, gy, lookup_column(base, beam_bins[b], n_bins)), max_cells)
                d = _expected_px(cells * resolution, inv_px, z_max)
            total += log_table[z, d]
        out[p] = total


@numba.njit(cache=True)
def _lidar_grid_poses(
    particles: np.ndarray, offset: float, origin: np.ndarray, cos_yaw: float, sin_yaw: float, resolution: float
) -> np.ndarray:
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


@numba.njit(cache=True, inline="always")
def _is_valid_range(z: float, range_min: float) -> bool:
    """Whether a measured range (m) is a reading at all: finite, not negative and not below ``range_min``."""
    return math.isfinite(z) and z >= range_min and z >= 0.0


@numba.njit(cache=True)
def _valid_ranges(observation: np.ndarray, range_min: float) -> np.ndarray:
    """Ranges ``(B,)`` in metres to ``(B,)`` bool: which are valid readings (:func:`_is_valid_range`)."""
    out = np.empty(observation.shape[0], dtype=np.bool_)
    for b in range(observation.shape[0]):
        out[b] = _is_valid_range(observation[b], range_min)
    return out


@numba.njit(cache=True)
def _measured_pixels(
    observation: np.ndarray, range_min: float, pixel_m: float, z_max: int, invalid_value: int
) -> np.ndarray:
    """Ranges ``(B,)`` in metres to table rows; NaN, infinite, negative or short ranges get ``invalid_value``."""
    out = np.empty(observation.shape[0], dtype=np.int64)
    for b in range(observation.shape[0]):
        z = observation[b]
        if _is_valid_range(z, range_min):
            out[b] = math.floor(min(z / pixel_m, z_max) + 0.5)  # capped first: a huge z overflows an int64
        else:
            out[b] = invalid_value
    return out


@numba.njit(cache=True, parallel=True)
def _log_likelihood_ranges(
    ranges: np.ndarray, z_px: np.ndarray, log_table: np.ndarray, inv_px: float, out: np.ndarray
) -> None:
    """Table scoring of ray-cast ranges ``(N, B)`` in metres: the sum over beams of ``log p(z | d)``."""
    z_max = log_table.shape[0] - 1
    for p in numba.prange(ranges.shape[0]):
        total = 0.0
        for b in range(ranges.shape[1]):
            z = z_px[b]
            if z != DROPPED_BEAM:
                total += log_table[z, _expected_px(ranges[p, b], inv_px, z_max)]
        out[p] = total


@numba.njit(cache=True, parallel=True)
def skipping_sum(
    logs: np.ndarray,
    agrees: np.ndarray,
    valid: np.ndarray,
    min_agreeing: float,
    max_skipped_share: float,
    out: np.ndarray,
) -> int:
    """Beam skipping, shared by the sensor models: the sum of each particle's beam log-likelihoods over the beams
    kept, scaled to every valid beam.

    Parameters
    ----------
    logs : ndarray, shape (N, B)
        ``log p`` of each beam at each particle (read for valid beams only).
    agrees : ndarray of bool, shape (N, B)
        Whether each beam agrees with each particle (False for invalid beams).
    valid : ndarray of bool, shape (B,)
        The beams scored at all.
    min_agreeing : float
        Fewest agreeing particles a beam is kept with.
    max_skipped_share : float
        When more than this share of the valid beams would be left out, every valid beam is kept.
    out : ndarray, shape (N,)
        Filled with the sums over the kept beams times (valid beams / kept beams), 0 when no beam is valid.

    Returns
    -------
    int
        How many valid beams were left out.
    """
    n, beams = logs.shape
    agreeing = np.zeros(beams, dtype=np.int64)
    for p in range(n):
        for b in range(beams):
            agreeing[b] += agrees[p, b]
    keep = valid & (agreeing >= min_agreeing)
    n_valid = np.count_nonzero(valid)
    n_kept = np.count_nonzero(keep)
    if n_kept < (1.0 - max_skipped_share) * n_valid:
        keep = valid.copy()
        n_kept = n_valid
    scale = n_valid / n_kept if n_kept else 0.0
    for p in numba.prange(n):
        total = 0.0
        for b in range(beams):
            if keep[b]:
                total += logs[p, b]
        out[p] = total * scale
    return n_valid - n_kept


@numba.njit(cache=True, parallel=True)
def _log_likelihood_ranges_skipping(
    ranges: np.ndarray,
    z_px: np.ndarray,
    log_table: np.ndarray,
    inv_px: float,
    agree_px: float,
    min_agreeing: float,
    max_skipped_share: float,
    out: np.ndarray,
) -> int:
    """:func:`_log_likelihood_ranges` with beam skipping (:func:`skipping_sum`), a beam agreeing with a particle
    whose expected range is within ``agree_px`` of the measured one. Returns how many beams were left out."""
    n, beams = ranges.shape
    z_max = log_table.shape[0] - 1
    valid = z_px != DROPPED_BEAM
    logs = np.zeros((n, beams))
    agrees = np.zeros((n, beams), dtype=np.bool_)
    for p in numba.prange(n):
        for b in range(beams):
            if valid[b]:
                d = _expected_px(ranges[p, b], inv_px, z_max)
                logs[p, b] = log_table[z_px[b], d]
                agrees[p, b] = abs(z_px[b] - d) <= agree_px
    return skipping_sum(logs, agrees, valid, min_agreeing, max_skipped_share, out)


@dataclass(frozen=True)
class SensorConfig:
    """The sensor models' settings and how a scan is read: the lab's names and defaults, one source for each.

    Distances the beam model's table works in are pixels of ``max_range / (table_width - 1)`` lidar metres. The
    likelihood field's settings (``likelihood_*``) take nav2 amcl's defaults (its ``z_hit``, ``z_rand``,
    ``sigma_hit`` and ``laser_likelihood_max_dist``).
    """

    num_beams_per_particle: int = setting(
        100, "lidar beams scored per particle, spread evenly over the field of view", "beams", minimum=1
    )
    scan_field_of_view: float = setting(4.71, "field of view the scored beams are spread over", "rad", above=0.0)
    scan_theta_discretization: int = setting(
        raycast.DEFAULT_THETA_DISCRETIZATION,
        "heading bins of the lookup and scan_simulator_2d range methods",
        "bins",
        minimum=1,
    )
    lidar_scale_to_map_scale: float = setting(
        1.0, "lidar metres per map metre: ray-cast ranges are multiplied by it before scoring", above=0.0
    )
    lidar_offset_x: float = setting(
        0.0, "lidar mounting offset ahead of the particle frame; 0 treats particles as lidar poses (the lab)", "m"
    )
    max_range: float = setting(
        raycast.DEFAULT_MAX_RANGE_M,
        "longest range of the lidar: rays are cast no farther, longer returns are max-range returns, and a table "
        "pixel is max_range / (table_width - 1); 10 for the RSS car's UST-10LX, 30 for the UST-30LX of F1TENTH "
        "cars, 80 for the SICK lasers of the CARMEN logs",
        "m",
        above=0.0,
    )
    range_method: str = setting(
        "lookup", f"ray casting method: {', '.join(raycast.RANGE_METHODS)}", choices=raycast.RANGE_METHODS
    )
    lookup_max_memory: float = setting(
        raycast.DEFAULT_LOOKUP_MAX_MEMORY_MB,
        "most memory of the lookup method's table: a map whose row of ranges per free cell would take more stores "
        "the free runs of heading lanes instead (CDDT, slower); one too large for those too is an error",
        "MB",
        above=0.0,
    )
    alpha_hit: float = setting(0.74, "mixture weight of the Gaussian hit", minimum=0.0)
    alpha_short: float = setting(0.07, "mixture weight of short returns", minimum=0.0)
    alpha_max: float = setting(0.07, "mixture weight of max-range returns", minimum=0.0)
    alpha_rand: float = setting(0.12, "mixture weight of uniform random returns", minimum=0.0)
    sigma_hit: float = setting(
        8.0,
        "standard deviation of the hit Gaussian, in table pixels (max_range / (table_width - 1): 8 px is 0.4 m with "
        "a 0.05 m pixel)",
        "px",
        above=0.0,
    )
    table_width: int = setting(
        201,
        "sensor model table side, z_max = table_width - 1; 0 sizes it to keep the lab's 0.05 m pixel at any "
        "max_range (max_range / 0.05 + 1, at most 4001)",
        "px",
        minimum=0,
    )
    squash_exponent: float = setting(1.0 / 2.2, "power applied to the product of beam likelihoods", above=0.0)
    invalid_ranges: str = setting(
        "max",
        "NaN, infinite, negative or too-short ranges become max-range returns (max) or are left out (drop)",
        choices=INVALID_RANGE_POLICIES,
    )
    range_min: float = setting(0.0, "lidar ranges below this are invalid", "m", minimum=0.0)
    beam_skip_distance: float = setting(
        0.0,
        "while the pose is tracked, a beam that agrees with fewer than beam_skip_threshold of the particles (an "
        "obstacle or a wall the map does not have) is left out of the weighting, as nav2 amcl's do_beamskip does; "
        "a beam agrees with a particle when its range is within this of the expected range (beam model) or its end "
        "within this of an obstacle (likelihood field); 0 is off",
        "m",
        minimum=0.0,
    )
    beam_skip_threshold: float = setting(
        0.3, "beam skipping: least share of the particles a beam must agree with to be kept", minimum=0.0, maximum=1.0
    )
    beam_skip_error_threshold: float = setting(
        0.9,
        "beam skipping: when more than this share of a scan's beams would be left out, the cloud is the one at "
        "fault, and every beam is kept",
        minimum=0.0,
        maximum=1.0,
    )
    sensor_model: str = setting(
        "beam",
        "sensor model: beam (the lab's 4-part beam model, on ray-cast ranges) or likelihood_field (Probabilistic "
        "Robotics' likelihood field, on each beam end's distance to the nearest obstacle; nav2 amcl's default)",
        choices=SENSOR_MODEL_NAMES,
    )
    likelihood_z_hit: float = setting(
        0.5,
        "likelihood_field model: weight of the Gaussian in a beam end's distance to the nearest obstacle",
        minimum=0.0,
    )
    likelihood_z_rand: float = setting(
        0.5, "likelihood_field model: weight of uniform random returns, of density 1 / max_range", minimum=0.0
    )
    likelihood_sigma_hit: float = setting(
        0.2,
        "likelihood_field model: standard deviation of the Gaussian in a beam end's distance to the nearest obstacle",
        "m",
        above=0.0,
    )
    likelihood_max_distance: float = setting(
        2.0,
        "likelihood_field model: distances to the nearest obstacle are clipped at this, and beam ends off the map "
        "are this far",
        "m",
        above=0.0,
    )

    def __post_init__(self) -> None:
        check_settings(self)
        alphas = (self.alpha_hit, self.alpha_short, self.alpha_max, self.alpha_rand)
        if sum(alphas) <= 0:
            raise ValueError(f"alpha_hit, alpha_short, alpha_max, alpha_rand: expected a positive sum, got {alphas}")
        weights = (self.likelihood_z_hit, self.likelihood_z_rand)
        if sum(weights) <= 0:
            raise ValueError(f"likelihood_z_hit, likelihood_z_rand: expected a positive sum, got {weights}")
        if self.table_width == 1:
            raise ValueError("table_width: expected 0 (one map cell per pixel) or at least 2, got 1")
        if not self.range_min < self.max_range:
            raise ValueError(
                f"range_min: expected less than max_range ({self.max_range} m): every beam would be invalid, got "
                f"{self.range_min} m"
            )


class LidarModel(abc.ABC):
    """What the sensor models of a lidar scan share: the settings, the beams scored and where the lidar is.

    A subclass scores a scan at each particle in :meth:`log_likelihood`; :meth:`evaluate` is its exponential.

    Parameters
    ----------
    grid : OccupancyGrid
        The map.
    config : SensorConfig, optional
        The settings; :class:`SensorConfig`'s defaults (the lab's) when omitted.
    **settings
        Any :class:`SensorConfig` field, overriding ``config``.

    Attributes
    ----------
    config : SensorConfig
    grid : OccupancyGrid
    squash_exponent : float
        Power applied to the product of beam likelihoods, so a factor on the sum of their logs.
    max_range : float
        The lidar's range, metres.
    beam_angles : ndarray, shape (num_beams_per_particle,)
        The beams' angles relative to the lidar when a scan comes already downsampled, radians.
    skipped_beams : int
        How many beams the last :meth:`log_likelihood` left out (0 unless it was asked to skip).

    Raises
    ------
    ValueError
        For a setting of the wrong type or out of range, naming it.
    """

    def __init__(self, grid: OccupancyGrid, config: SensorConfig | None = None, **settings: Any) -> None:
        config = SensorConfig() if config is None else config
        if settings:
            config = dataclasses.replace(config, **settings)
        self.config = config
        self.grid = grid
        self.squash_exponent = config.squash_exponent
        self.max_range = config.max_range
        half = config.scan_field_of_view / 2
        self.beam_angles = np.linspace(-half, half, config.num_beams_per_particle)
        self.skipped_beams = 0

    @abc.abstractmethod
    def log_likelihood(
        self,
        particles: np.ndarray,
        observation: np.ndarray,
        angles: np.ndarray | None = None,
        skip_beams: bool = False,
    ) -> np.ndarray:
        """Squashed log-likelihood ``(N,)`` of a scan (``observation`` ``(B,)`` m at ``angles`` ``(B,)`` rad) at
        each particle ``(N, 3)``; finite. ``skip_beams`` applies ``beam_skip_distance`` (the filter asks for it
        while it tracks the pose), and :attr:`skipped_beams` then says how many beams were left out."""

    def evaluate(self, particles: np.ndarray, observation: np.ndarray) -> np.ndarray:
        """The lab's sensor model interface: the squashed product of beam likelihoods at each particle.

        Parameters
        ----------
        particles : ndarray, shape (N, 3)
        observation : ndarray, shape (num_beams_per_particle,)
            Ranges in metres, already downsampled to the beams of :attr:`beam_angles`.

        Returns
        -------
        ndarray, shape (N,)
            ``prod_b p_b ** squash_exponent``, ``exp`` of :meth:`log_likelihood`. With very many beams this can
            underflow to 0; the particle filter uses :meth:`log_likelihood`, which cannot.
        """
        return np.exp(self.log_likelihood(particles, observation))

    def lidar_poses(self, particles: np.ndarray) -> np.ndarray:
        """Particle poses ``(N, 3)`` to the lidar's poses ``lidar_offset_x`` ahead of them, ``(N, 3)``."""
        particles = np.atleast_2d(np.asarray(particles, dtype=float))
        if self.config.lidar_offset_x == 0.0:
            return particles
        lidar = particles.copy()
        lidar[:, 0] += self.config.lidar_offset_x * np.cos(particles[:, 2])
        lidar[:, 1] += self.config.lidar_offset_x * np.sin(particles[:, 2])
        return lidar

    def lidar_grid_poses(self, particles: np.ndarray) -> np.ndarray:
        """Particle poses ``(N, 3)`` in the world to the lidar's grid poses ``(N, 3)``: cells, heading in the grid.

        The lidar is ``lidar_offset_x`` metres ahead of each particle, as in :meth:`lidar_poses`.
        """
        grid = self.grid
        particles = np.ascontiguousarray(np.atleast_2d(np.asarray(particles, dtype=float)))
        return _lidar_grid_poses(
            particles, self.config.lidar_offset_x, grid.origin, grid.cos_yaw, grid.sin_yaw, grid.resolution
        )

    def valid_ranges(self, observation: np.ndarray) -> np.ndarray:
        """Which measured ranges ``(B,)`` (m) are readings, ``(B,)`` bool: False for NaN, infinite, negative or
        below ``range_min``. Ranges of ``max_range`` or more are valid (max-range returns)."""
        observation = np.asarray(observation, dtype=float).reshape(-1)
        return _valid_ranges(observation, float(self.config.range_min))

    def _scan(self, observation: np.ndarray, angles: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        """A scan's ranges and beam angles as float arrays, :attr:`beam_angles` when ``angles`` is None.

        Raises
        ------
        ValueError
            If there are not as many ranges as angles.
        """
        angles = self.beam_angles if angles is None else np.asarray(angles, dtype=float)
        observation = np.asarray(observation, dtype=float)
        if observation.shape != angles.shape:
            raise ValueError(f"observation has shape {observation.shape} but there are {angles.shape[0]} beam angles")
        return observation, angles

    def select_beams(self, scan_angles: np.ndarray) -> np.ndarray:
        """Indices of ``num_beams_per_particle`` beams of a full scan, evenly spread over the field of view.

        Parameters
        ----------
        scan_angles : ndarray, shape (M,)
            Increasing beam angles of the full scan relative to the lidar, radians.

        Returns
        -------
        ndarray of int64, shape (B,)
            Increasing indices into the scan, nearest to ``num_beams_per_particle`` evenly spaced angles over
            ``scan_field_of_view`` (clipped to the scan's own extent). Each beam is scored once, so ``B`` is
            smaller than asked for when the field of view holds fewer beams.
        """
        scan_angles = np.asarray(scan_angles, dtype=float)
        if scan_angles.size < 2:
            return np.zeros(scan_angles.size, dtype=np.int64)
        half = self.config.scan_field_of_view / 2
        lo, hi = max(-half, scan_angles[0]), min(half, scan_angles[-1])
        targets = np.linspace(lo, hi, self.config.num_beams_per_particle)
        right = np.clip(np.searchsorted(scan_angles, targets), 1, scan_angles.size - 1)
        left = right - 1
        nearer_left = (targets - scan_angles[left]) <= (scan_angles[right] - targets)
        return np.unique(np.where(nearer_left, left, right))


def table_width_for(config: SensorConfig) -> int:
    """The table side that keeps the lab's pixel, :data:`TABLE_PIXEL_M`, for ``table_width = 0``.

    Parameters
    ----------
    config : SensorConfig
        Its ``max_range``, lidar metres.

    Returns
    -------
    int
        ``round(max_range / TABLE_PIXEL_M) + 1``, between 3 and :data:`MAX_TABLE_WIDTH` (201 for the lab's 10 m).
    """
    return min(max(round(config.max_range / TABLE_PIXEL_M), 2) + 1, MAX_TABLE_WIDTH)


class SensorModel(LidarModel):
    """Beam sensor model with the lab's parameters and precomputed table.

    Parameters
    ----------
    grid : OccupancyGrid
        The map rays are cast in.
    config : SensorConfig, optional
        The settings; :class:`SensorConfig`'s defaults (the lab's) when omitted.
    **settings
        Any :class:`SensorConfig` field, overriding ``config`` (the lab's ``SensorModel(grid, sigma_hit=8.0)``).

    Attributes
    ----------
    config : SensorConfig
    table_width : int
        The table's side, pixels: ``config.table_width``, or :func:`table_width_for` when that is 0.
    z_max : int
        Largest table row and column, pixels.
    max_range : float
        The lidar's range, metres: measured ranges at or beyond it are max-range returns.
    pixel_m : float
        Lidar metres per table pixel, ``max_range / z_max``.
    map_pixel_m : float
        Map metres per table pixel, ``pixel_m / lidar_scale_to_map_scale``; rays are cast no farther than
        ``z_max * map_pixel_m``.
    beam_angles : ndarray, shape (num_beams_per_particle,)
        The beams' angles relative to the lidar when a scan comes already downsampled, radians.

    Raises
    ------
    ValueError
        For a setting of the wrong type or out of range, naming it.
    """

    def __init__(self, grid: OccupancyGrid, config: SensorConfig | None = None, **settings: Any) -> None:
        super().__init__(grid, config, **settings)
        config = self.config
        self.table_width = config.table_width or table_width_for(config)
        self.z_max = self.table_width - 1
        self.pixel_m = config.max_range / self.z_max
        self.map_pixel_m = self.pixel_m / config.lidar_scale_to_map_scale
        binned = config.range_method in ("lookup", "scan_simulator_2d")  # the methods that bin headings
        options: dict[str, Any] = {"theta_discretization": config.scan_theta_discretization} if binned else {}
        if config.range_method == "lookup":
            options["max_memory_mb"] = config.lookup_max_memory
        cast_range = config.max_range / config.lidar_scale_to_map_scale
        self.range_method = raycast.range_method(grid, config.range_method, max_range=cast_range, **options)
        self.sensor_model_table: np.ndarray | None = None
        self._bins_cache: tuple[np.ndarray | None, np.ndarray] = (None, np.zeros(0))
        self.precompute_sensor_model()

    def precompute_sensor_model(self) -> None:
        """Fill :attr:`sensor_model_table`: ``(table_width, table_width)``, indexed ``[z_px, d_px]``, unit columns."""
        z = np.arange(self.table_width, dtype=float)[:, None]
        d = np.arange(self.table_width, dtype=float)[None, :]
        p_hit = np.exp(-0.5 * ((z - d) / self.config.sigma_hit) ** 2) / (self.config.sigma_hit * math.sqrt(2 * math.pi))
        p_hit = p_hit / p_hit.sum(axis=0, keepdims=True)
        with np.errstate(divide="ignore", invalid="ignore"):
            p_short = np.where((z <= d) & (d > 0), 2.0 / d * (1.0 - z / d), 0.0)
        p_max = np.where(z == self.z_max, 1.0, 0.0) * np.ones_like(d)
        p_rand = np.full((self.table_width, self.table_width), 1.0 / self.z_max)
        table = (
            self.config.alpha_hit * p_hit
            + self.config.alpha_short * p_short
            + self.config.alpha_max * p_max
            + self.config.alpha_rand * p_rand
        )
        self.sensor_model_table = table / table.sum(axis=0, keepdims=True)
        # float32 halves the table to 160 kB so that it stays in the L2 cache of the scoring loop.
        self._log_table = np.log(np.maximum(self.sensor_model_table, np.finfo(np.float32).tiny)).astype(np.float32)

    def measured_pixels(self, observation: np.ndarray) -> np.ndarray:
        """Measured ranges ``(B,)`` in metres to table rows ``(B,)`` int64; invalid beams per ``invalid_ranges``.

        Ranges of ``max_range`` or more become ``z_max``, max-range returns; invalid beams (NaN, infinite,
        negative, below ``range_min``) become ``z_max`` or ``-1`` (dropped).
        """
        observation = np.asarray(observation, dtype=float).reshape(-1)
        invalid = self.z_max if self.config.invalid_ranges == "max" else DROPPED_BEAM
        return _measured_pixels(
            observation, float(self.config.range_min), float(self.pixel_m), int(self.z_max), invalid
        )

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
            Particle poses in the world.
        observation : ndarray, shape (B,)
            Measured ranges, metres.
        angles : ndarray, shape (B,), optional
            Beam angles relative to the lidar, radians; :attr:`beam_angles` when omitted.
        skip_beams : bool, optional
            With ``beam_skip_distance`` above 0, leave out the beams that too few particles agree with
            (``beam_skip_threshold``, ``beam_skip_error_threshold``) and scale the sum up to all the valid beams,
            so that it compares with a score of every beam. :attr:`skipped_beams` says how many were left out.

        Returns
        -------
        ndarray, shape (N,)
            ``squash_exponent * sum_b log p(z_b | d_b)``, finite.
        """
        observation, angles = self._scan(observation, angles)
        z_px = self.measured_pixels(observation)
        inv_px = 1.0 / self.map_pixel_m
        method = self.range_method
        config = self.config
        if skip_beams and config.beam_skip_distance > 0:
            out = np.empty(particles.shape[0])
            self.skipped_beams = _log_likelihood_ranges_skipping(
                method.ranges(self.lidar_poses(particles), angles),
                z_px,
                self._log_table,
                inv_px,
                config.beam_skip_distance / self.pixel_m,
                config.beam_skip_threshold * particles.shape[0],
                config.beam_skip_error_threshold,
                out,
            )
            return out * self.squash_exponent
        self.skipped_beams = 0
        if isinstance(method, LookupRangeMethod):
            grid = self.grid
            grid_poses = self.lidar_grid_poses(particles)
            out = np.empty(grid_poses.shape[0])
            table = method.table
            beam_bins = self._beam_bins(method, angles)
            if isinstance(table, CellTable):
                _log_likelihood_cells(
                    table.rows,
                    table.free_index,
                    grid_poses,
                    beam_bins,
                    method.bins_per_radian,
                    table.quantum,
                    z_px,
                    self._log_table,
                    inv_px,
                    out,
                )
            else:
                _log_likelihood_lanes(
                    table.arrays,
                    table.blocked,
                    grid_poses,
                    beam_bins,
                    method.bins_per_radian,
                    method.theta_discretization,
                    method.max_cells,
                    grid.resolution,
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

    def _beam_bins(self, method: LookupRangeMethod, angles: np.ndarray) -> np.ndarray:
        """The lookup's heading bins of the beams; kept for the last read-only angles array (the filter passes the
        same one for every scan of a lidar)."""
        cached_angles, bins = self._bins_cache
        if angles is not cached_angles:
            bins = method.beam_bins(angles)
            self._bins_cache = (angles if not angles.flags.writeable else None, bins)
        return bins
