"""Monte Carlo Localization: the particle filter of the RSS localization lab.

Odometry moves the particles through the motion model (:meth:`ParticleFilter.predict`), and walls stop them
(``walls_stop_particles``, :mod:`localization.wall_contact`); each lidar scan weights them with the sensor model
and resamples (:meth:`ParticleFilter.update`). The pose estimate is the weighted mean position with the circular
mean heading.

After each scan the filter scores its own health from the scan (:class:`~localization.health.ScanHealth`: the
share of returns that agree with the map seen from the estimate) and a detector with hysteresis decides whether
the pose is lost (:class:`~localization.health.LostDetector`). Recovery (``recovery``):

- ``"health"`` (the default): once the pose is lost and either its smoothed health has fallen below
  ``recovery_below`` times the detector's baseline (a pose far off, not one a little off: false alarms sit well
  above it) or, on ``recovery_margin_scans`` scans in a row, one of ``recovery_candidates`` x N poses drawn over
  free space fits the scan better than every particle by ``recovery_margin`` per beam, and until the pose is found,
  ``recovery_rate`` of the particles per second are replaced at resampling: drawn around the estimate
  (``recovery_local_std``) for the first ``recovery_local_s`` seconds, then over free space, each the pick by
  likelihood on the scan of ``recovery_candidates`` uniform poses. A search that went over the whole map goes on
  for ``recovery_confirm_s`` after the pose is found, at the particle count tracking keeps: the place it settled on
  may be a look-alike of the car's;
- ``"augmented"``: augmented MCL (Probabilistic Robotics table 8.3) on the per-beam scan likelihood: particles are
  drawn over free space when its fast average falls below its slow one;
- ``"off"``.

With ``"health"``, an opt-in watch (``recovery_watch_candidates`` > 0, :mod:`localization.rival_poses`) also flags
a pose that is not flagged lost, and searches the whole map at once, when rival poses far from the estimate keep
fitting the scans better than every particle (a cloud in a room's mirror image).

Injected particles count in the estimate, its covariance and the convergence only once a scan has weighed them, so
that a handful of random guesses across the map does not drag the estimate away from a well-localised cloud. With
``kld_sampling`` on, each resampling draws as many particles as KLD sampling asks for
(:mod:`localization.kld_sampling`), so the count changes from scan to scan.

All methods may be called from different threads (odometry and scan callbacks on the car): one lock serialises
them.
"""

from __future__ import annotations

import math
import threading
from typing import Any

import numba
import numpy as np

from localization.config import FilterConfig
from localization.geometry import wrap_angle
from localization.health import LostDetector, ScanHealth, detector_says_searching
from localization.kld_sampling import kld_sample_count, kld_systematic_resample
from localization.map import OccupancyGrid
from localization.motion_model import AnyMotionModel, motion_model_from_config
from localization.pose_estimate import PoseEstimate
from localization.resampling import RESAMPLERS, effective_sample_size
from localization.rival_poses import RivalPoses
from localization.sensor_models import AnySensorModel, sensor_model_from_config
from localization.wall_contact import stop_at_walls

_MEAN_CHUNKS = 16
"""Above :data:`_SERIAL_MEAN_PARTICLES` particles the weighted mean sums this many fixed chunks in parallel."""
_SERIAL_MEAN_PARTICLES = 2048
"""Up to this many particles the weighted mean is one serial sum: faster than starting threads for so few."""
NOMINAL_SCAN_PERIOD_S = 0.025
"""The time between scans the lost detector and recovery assume when scans come without a stamp (the UST-10LX's
40 Hz)."""


@numba.njit(cache=True, inline="always")
def _pose_sums(particles: np.ndarray, weights: np.ndarray, start: int, stop: int, out: np.ndarray) -> None:
    """``out[:] = sum over i in [start, stop) of w_i * (x_i, y_i, cos theta_i, sin theta_i)``, summed in order."""
    x = y = c = s = 0.0
    for i in range(start, stop):
        w = weights[i]
        x += w * particles[i, 0]
        y += w * particles[i, 1]
        c += w * math.cos(particles[i, 2])
        s += w * math.sin(particles[i, 2])
    out[0], out[1], out[2], out[3] = x, y, c, s


def _checked_step(step: Any) -> np.ndarray:
    """``step`` as a float ``(3,)`` array; ValueError unless it is three finite numbers."""
    step = np.asarray(step, dtype=float)
    if step.shape != (3,) or not all(map(math.isfinite, step.tolist())):
        raise ValueError(f"odometry must be three finite numbers [dx, dy, dtheta], got {step!r}")
    return step


@numba.njit(cache=True, parallel=True)
def _weighted_pose_mean(particles: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Weighted mean position and weighted circular mean heading in ``[-pi, pi)`` of ``(N, 3)`` particles.

    The sums run over fixed chunks (one for up to :data:`_SERIAL_MEAN_PARTICLES` particles, :data:`_MEAN_CHUNKS`
    in parallel above), each summed in order on one thread, and the chunks are added in order: the bits depend on
    N only, never on numba's thread count.
    """
    n = particles.shape[0]
    chunks = 1 if n <= _SERIAL_MEAN_PARTICLES else _MEAN_CHUNKS
    size = (n + chunks - 1) // chunks
    partial = np.zeros((chunks, 4))
    if chunks == 1:
        _pose_sums(particles, weights, 0, n, partial[0])
    else:
        for chunk in numba.prange(chunks):
            _pose_sums(particles, weights, chunk * size, min(n, (chunk + 1) * size), partial[chunk])
    x = y = c = s = 0.0
    for chunk in range(chunks):
        x += partial[chunk, 0]
        y += partial[chunk, 1]
        c += partial[chunk, 2]
        s += partial[chunk, 3]
    heading = math.atan2(s, c)
    return np.array([x, y, -math.pi if heading >= math.pi else heading])


@numba.njit(cache=True)
def _spread(particles: np.ndarray, weights: np.ndarray, mean: np.ndarray, radius: float) -> tuple[np.ndarray, float]:
    """The cloud's spread about ``mean``: weighted covariance ``(3, 3)`` (heading residuals wrapped), and the total
    weight of the particles within ``radius`` of the mean position."""
    covariance = np.zeros((3, 3))
    residual = np.empty(3)
    within = 0.0
    for i in range(particles.shape[0]):
        w = weights[i]
        residual[0] = particles[i, 0] - mean[0]
        residual[1] = particles[i, 1] - mean[1]
        residual[2] = (particles[i, 2] - mean[2] + math.pi) % (2.0 * math.pi) - math.pi
        for a in range(3):
            for b in range(3):
                covariance[a, b] += w * residual[a] * residual[b]
        if math.hypot(residual[0], residual[1]) <= radius:
            within += w
    return covariance, within


@numba.njit(cache=True)
def _posterior_weights(log_prior: np.ndarray, log_likelihood: np.ndarray, out: np.ndarray) -> float:
    """Normalised ``exp(log_prior + log_likelihood)`` into ``out``; NaN counts as -inf.

    Returns the log of the normaliser, ``log sum exp(log_prior + log_likelihood)``: -inf when no particle has a
    finite log-weight, in which case ``out`` is left untouched.
    """
    n = out.shape[0]
    peak = -math.inf
    for i in range(n):
        value = log_prior[i] + log_likelihood[i]
        if value > peak:  # False for NaN
            peak = value
    if peak == -math.inf:
        return peak
    total = 0.0
    for i in range(n):
        value = log_prior[i] + log_likelihood[i]
        out[i] = math.exp(value - peak) if value > -math.inf else 0.0
        total += out[i]
    for i in range(n):
        out[i] /= total
    return peak + math.log(total)


def _logsumexp(values: np.ndarray) -> float:
    """``log(sum(exp(values)))`` without overflow; -inf when every value is -inf (lighter than scipy's)."""
    peak = np.max(values)
    if not np.isfinite(peak):
        return peak
    return peak + np.log(np.sum(np.exp(values - peak)))


class ParticleFilter:
    """A particle filter on an occupancy grid.

    Parameters
    ----------
    grid : OccupancyGrid
        The map.
    num_particles : int, optional
        Number of particles (default: the lab's 200); with ``kld_sampling`` on, the count placed around an initial
        pose, which resampling then adapts.
    rng : numpy.random.Generator, optional
        Source of every random draw; from ``seed`` (or fresh entropy) when omitted.
    motion_model, sensor_model : optional
        Model objects to use instead of those built from the settings; any object with the same ``evaluate`` /
        ``log_likelihood`` interface.
    config : FilterConfig, optional
        All the settings at once, instead of ``num_particles`` and ``**params`` (its ``motion_model`` setting
        names the model to build, which the ``motion_model`` argument cannot).
    **params
        Any setting of :class:`~localization.config.FilterConfig` by its flat name, except ``motion_model``.
    """

    def __init__(
        self,
        grid: OccupancyGrid,
        num_particles: int | None = None,
        rng: np.random.Generator | None = None,
        motion_model: Any = None,
        sensor_model: Any = None,
        *,
        config: FilterConfig | None = None,
        **params: Any,
    ) -> None:
        if config is None:
            if num_particles is not None:
                params["num_particles"] = num_particles
            config = FilterConfig.from_mapping(params, source="ParticleFilter")
        elif params or num_particles is not None:
            raise TypeError("pass either config or num_particles and settings, not both")
        self.config = config
        self.grid = grid
        if rng is None:
            rng = np.random.default_rng(None if config.seed < 0 else config.seed)
        self.rng = rng
        self.motion_model: AnyMotionModel = motion_model or motion_model_from_config(config.motion, rng)
        self.sensor_model: AnySensorModel = sensor_model or sensor_model_from_config(grid, config.sensor)
        self._resample = RESAMPLERS[config.resampling.resampler]
        self._lock = threading.RLock()
        if not grid.free.any():
            raise ValueError(f"{grid.name}: the map has no free cell to put particles in")
        self._beam_cache: tuple[tuple[int, float, float] | None, np.ndarray, np.ndarray] = (
            None,
            np.zeros(0, dtype=np.int64),
            np.zeros(0),
        )
        self._log_w_slow: float | None = None
        self._log_w_fast: float | None = None
        self.last_injected = 0
        self.last_stopped = 0
        self._scan_health = ScanHealth(
            grid, config.sensor, config.health.health_tolerance, config.health.health_min_beams
        )
        self._detector = LostDetector(config.health)
        self.health = 0.0
        self._last_scan_s: float | None = None
        self._lost_since_s: float | None = None
        self._searching = False
        self._searching_elsewhere = False
        self._rivals = RivalPoses()
        self._elsewhere_scans = 0  # lost scans in a row on which a candidate beat the particles by recovery_margin
        self._searched_map = False  # the search of the pose now lost has guessed over the whole map
        self._confirm_until_s = -math.inf  # until then the pose just found is confirmed by guesses over the map
        self._last_estimate: np.ndarray | None = None  # at the previous scan: the distance travelled between scans
        # Weights for the estimate when they differ from _weights (after an injection).
        self._belief: np.ndarray | None = None
        n = self._initial_count(config.num_particles)
        self._particles = np.zeros((n, 3))
        self._weights = np.full(n, 1.0 / n)
        self._weights_uniform = True

    def _initial_count(self, count: int) -> int:
        """``count`` particles, within KLD sampling's bounds when it is on."""
        kld = self.config.kld
        return min(max(count, kld.min_particles), kld.max_particles) if kld.kld_sampling else count

    @property
    def num_particles(self) -> int:
        """The number of particles now (it changes at each resampling with ``kld_sampling``)."""
        return self._particles.shape[0]

    @property
    def lost(self) -> bool:
        """The lost detector's verdict after the latest scan."""
        return self._detector.lost

    @property
    def particles(self) -> np.ndarray:
        """Particle poses ``(N, 3)``, a copy."""
        with self._lock:
            return self._particles.copy()

    @property
    def weights(self) -> np.ndarray:
        """Normalised particle weights ``(N,)``, a copy."""
        with self._lock:
            return self._weights.copy()

    def initialize(self, pose: Any, std: Any = None, covariance: Any = None) -> None:
        """Draw the particles around a pose.

        Parameters
        ----------
        pose : array_like, shape (3,)
            ``[x, y, theta]``, metres and radians.
        std : array_like, shape (3,), optional
            Standard deviations in x, y, theta; ``(initial_position_std, initial_position_std,
            initial_heading_std)`` when omitted (0.1 m, 0.1 m, 0.1 rad).
        covariance : array_like, shape (3, 3), optional
            A full covariance (as /initialpose carries) instead of ``std``.
        """
        pose = np.asarray(pose, dtype=float)
        if pose.shape != (3,) or not np.all(np.isfinite(pose)):
            raise ValueError(f"initial pose must be three finite numbers [x, y, theta], got {pose!r}")
        n = self._initial_count(self.config.num_particles)
        with self._lock:
            if covariance is not None:
                covariance = np.asarray(covariance, dtype=float)
                if covariance.shape != (3, 3) or not np.all(np.isfinite(covariance)):
                    raise ValueError(f"initial covariance must be a finite 3x3 matrix, got shape {covariance.shape}")
                # eigh of the symmetric part tolerates the semi-definite covariances RViz sends.
                values, vectors = np.linalg.eigh(covariance / 2 + covariance.T / 2)
                offsets = (self.rng.standard_normal((n, 3)) * np.sqrt(np.clip(values, 0.0, None))) @ vectors.T
            else:
                c = self.config
                std = (c.initial_position_std, c.initial_position_std, c.initial_heading_std) if std is None else std
                std = np.asarray(std, dtype=float)
                if std.shape != (3,) or not np.all(np.isfinite(std)) or np.any(std < 0):
                    raise ValueError(f"initial std must be three non-negative numbers, got {std!r}")
                offsets = self.rng.standard_normal((n, 3)) * std
            self._set_particles(pose + offsets)

    def initialize_global(self) -> None:
        """Spread the particles uniformly over free space with uniform headings (global localisation).

        With ``kld_sampling`` on, ``max_particles`` of them: a belief spread over the whole map needs them all. The
        pose is lost until it is found, and with ``recovery = "health"`` the filter searches the whole map as after
        a kidnap (and goes on for ``recovery_confirm_s`` once it is found): the first place the cloud gathers may be
        a look-alike of the car's.
        """
        kld = self.config.kld
        count = kld.max_particles if kld.kld_sampling else self.config.num_particles
        with self._lock:
            self._set_particles(self.grid.sample_free_poses(count, self.rng))
            self._detector.flag_lost()
            self._searching = self._searching_elsewhere = self.config.recovery == "health"

    def set_particles(self, particles: Any, weights: Any = None) -> None:
        """Replace the particle set (e.g. to restore a saved belief).

        Parameters
        ----------
        particles : array_like, shape (M, 3)
            Any number of particles (at least one), m and rad.
        weights : array_like, shape (M,), optional
            Non-negative, normalised here; uniform when omitted.
        """
        particles = np.array(particles, dtype=float)
        if particles.ndim != 2 or particles.shape[1] != 3 or len(particles) == 0 or not np.all(np.isfinite(particles)):
            raise ValueError(f"particles must be finite with shape (M, 3), M >= 1, got {particles.shape}")
        with self._lock:
            self._set_particles(particles)
            if weights is not None:
                weights = np.asarray(weights, dtype=float)
                if weights.shape != (len(particles),) or not np.all(np.isfinite(weights)) or weights.sum() <= 0:
                    raise ValueError("weights must be finite, non-negative and not all zero, one per particle")
                self._weights = weights / weights.sum()
                self._weights_uniform = False
                self._belief = None

    def _set_particles(self, particles: np.ndarray) -> None:
        n = len(particles)
        particles[:, 2] = wrap_angle(particles[:, 2])
        self._particles = particles
        self._weights = np.full(n, 1.0 / n)
        self._weights_uniform = True
        self._belief = None
        self._log_w_slow = self._log_w_fast = None
        self._detector.reset()
        self.health = 0.0
        self._last_scan_s = self._lost_since_s = None
        self._searching = self._searching_elsewhere = False
        self._rivals.clear()
        self._elsewhere_scans = 0
        self._searched_map = False
        self._confirm_until_s = -math.inf
        self._last_estimate = None

    def predict(self, odometry: Any, every: int = 1, others: Any = None) -> None:
        """Move the particles by body-frame odometry ``[dx, dy, dtheta]`` (metres, radians) through the motion model.

        Parameters
        ----------
        odometry : array_like, shape (3,)
        every : int, optional
            Move only every ``every``-th particle (the first, then each ``every``-th after it); 1 moves them all.
            Half the cloud takes a motion that two sources disagree on, and the next scan weighs the two halves.
        others : array_like, shape (3,), optional
            The step the particles that ``every`` leaves out take instead (the other source's), and the rival poses
            with them; None leaves them where they are. With ``every = 1`` the rivals take ``odometry``.

        Raises
        ------
        ValueError
            If a step is not three finite numbers; the particles are left as they were.
        """
        odometry = _checked_step(odometry)
        others = None if others is None else _checked_step(others)
        with self._lock:
            if every == 1:
                self._particles, self.last_stopped = self._moved(self._particles, odometry)
                if self._rivals.poses.size:
                    self._rivals.poses = self.motion_model.evaluate(self._rivals.poses, odometry)
                return
            particles = self._particles.copy()
            particles[::every], self.last_stopped = self._moved(particles[::every], odometry)
            if others is not None:
                rest = np.ones(len(particles), dtype=bool)
                rest[::every] = False
                particles[rest], stopped = self._moved(particles[rest], others)
                self.last_stopped += stopped
                if self._rivals.poses.size:
                    self._rivals.poses = self.motion_model.evaluate(self._rivals.poses, others)
            self._particles = particles

    def _moved(self, particles: np.ndarray, odometry: np.ndarray) -> tuple[np.ndarray, int]:
        """The particles moved by one step, and how many of them the walls stopped."""
        moved = self.motion_model.evaluate(particles, odometry)
        if not self.config.walls_stop_particles:
            return moved, 0
        c = self.config
        points = (c.sensor.lidar_offset_x, c.body_front, -c.body_rear)
        return moved, stop_at_walls(particles, moved, self.grid, points)

    def update(self, ranges: Any, angles: Any) -> np.ndarray:
        """Weight the particles by a lidar scan and resample: :meth:`weigh`, then :meth:`estimate`.

        Parameters
        ----------
        ranges : array_like, shape (M,)
            The full scan's ranges, metres; NaN, infinite or negative values are handled per ``invalid_ranges``.
        angles : array_like, shape (M,)
            Increasing beam angles relative to the lidar, radians. The filter scores ``num_beams_per_particle``
            of them spread evenly over ``scan_field_of_view``.

        Returns
        -------
        ndarray, shape (3,)
            The pose estimate after the update.
        """
        with self._lock:
            self.weigh(ranges, angles)
            return self._estimate()

    def weigh(self, ranges: Any, angles: Any, stamp_s: float | None = None) -> None:
        """Weight the particles by a lidar scan, score the health, and resample, as :meth:`update` does, without
        the estimate. While the pose is tracked, a scan with fewer than ``min_scan_returns`` returns among its
        scored beams changes nothing.

        Parameters
        ----------
        ranges, angles : array_like, shape (M,)
            As :meth:`update`.
        stamp_s : float, optional
            The scan's time, s, for the lost detector's smoothing and the recovery rate; scans
            :data:`NOMINAL_SCAN_PERIOD_S` apart when omitted.

        Raises
        ------
        ValueError
            If the ranges and angles differ in shape or are empty, or an angle is not finite; the particles are
            left as they were.
        """
        ranges = np.asarray(ranges, dtype=float)
        angles = np.asarray(angles, dtype=float)
        if ranges.shape != angles.shape or ranges.ndim != 1 or ranges.size == 0:
            raise ValueError(f"a scan needs as many ranges as angles, got {ranges.shape} and {angles.shape}")
        beams, beam_angles = self.beams_for(angles)
        with self._lock:
            if stamp_s is None:
                stamp_s = (self._last_scan_s or 0.0) + NOMINAL_SCAN_PERIOD_S
            beam_ranges = ranges[beams]
            tracking = not (self.lost or self._searching)
            if tracking and self._count_returns(beam_ranges) < self.config.min_scan_returns:
                return
            log_likelihood = self.sensor_model.log_likelihood(
                self._particles, beam_ranges, beam_angles, skip_beams=tracking
            )
            self._weigh(log_likelihood, beams.size, beam_ranges, beam_angles, float(stamp_s))

    def _count_returns(self, ranges: np.ndarray) -> int:
        """How many of the ``ranges`` ``(B,)`` (lidar metres) are returns: readings short of ``max_range``."""
        returns = self.sensor_model.valid_ranges(ranges) & (ranges < self.config.sensor.max_range)
        return int(np.count_nonzero(returns))

    def beams_for(self, angles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The scored beams' indices into a scan and their angles (read-only), computed once per scan geometry.

        A scan with the first and last angle and the count of the previous one has its geometry (a lidar sends
        the same in every scan), so the angles are checked and the beams chosen only when these change.
        """
        key = (angles.size, angles[0], angles[-1])
        cached_key, beams, beam_angles = self._beam_cache
        if cached_key != key:
            if not np.all(np.isfinite(angles)):
                raise ValueError("scan angles must be finite")
            beams = self.sensor_model.select_beams(angles)
            beam_angles = angles[beams]
            beam_angles.flags.writeable = False
            self._beam_cache = (key, beams, beam_angles)
        return beams, beam_angles

    def _weigh(
        self, log_likelihood: np.ndarray, beam_count: int, ranges: np.ndarray, angles: np.ndarray, stamp_s: float
    ) -> None:
        n = self.num_particles
        if self._weights_uniform:
            log_prior = np.full(n, -math.log(n))
        else:
            with np.errstate(divide="ignore"):  # a weight that underflowed to 0 is a log-weight of -inf
                log_prior = np.log(self._weights)
        posterior = np.empty(n)
        dt = NOMINAL_SCAN_PERIOD_S if self._last_scan_s is None else max(stamp_s - self._last_scan_s, 0.0)
        self._last_scan_s = stamp_s
        if _posterior_weights(log_prior, log_likelihood, posterior) == -math.inf:
            return  # the scan tells nothing (every particle equally impossible): keep the current belief
        self._weights = posterior
        self._weights_uniform = False
        self._belief = None
        estimate = _weighted_pose_mean(self._particles, posterior)
        health = self._scan_health(estimate, ranges, angles)
        if not math.isnan(health):  # a scan without returns confirms nothing and denies nothing: hold the last
            self.health = health
        previous, self._last_estimate = self._last_estimate, estimate
        travelled = 0.0 if previous is None else math.hypot(*(estimate[:2] - previous[:2]))
        lost = self._detector.update(stamp_s, health, travelled)
        if lost and self._detector.lost_on_evidence:
            # A health a little short wherever the car drives: a look-alike place, which a search near it cannot
            # leave.
            self._searching = self._searching_elsewhere = True
        if lost:
            self._rivals.clear()
        elif self._watch_sees_better_pose(log_likelihood, estimate, ranges, angles):
            self._detector.flag_lost()
            lost = self._searching = self._searching_elsewhere = True
        if not lost:
            if self._searched_map:
                self._confirm_until_s = stamp_s + self.config.recovery_confirm_s
            self._searched_map = False
            self._lost_since_s = None
            self._searching = self._searching_elsewhere = False
            self._elsewhere_scans = 0
        elif self._lost_since_s is None:
            self._lost_since_s = stamp_s
        # Once far off, the search goes on until the pose is found, whatever the guesses do to the health meanwhile.
        self._searching = self._searching or (
            lost
            and self.config.recovery == "health"
            and (
                detector_says_searching(self._detector, self.config.recovery_below)
                or self._fits_better_elsewhere_again(log_likelihood, ranges, angles)
            )
        )
        lost_for_s = 0.0 if self._lost_since_s is None else stamp_s - self._lost_since_s
        recovery = self.config.recovery
        local = confirming = False
        if recovery == "augmented":
            inject = self._injection_probability(log_prior, log_likelihood, beam_count)
        elif recovery == "health" and (self._searching or stamp_s < self._confirm_until_s):
            inject = -math.expm1(-self.config.recovery_rate * dt)
            confirming = not self._searching
            local = self._searching and not self._searching_elsewhere and lost_for_s < self.config.recovery_local_s
            self._searched_map = self._searching and (self._searched_map or not local)
        else:
            inject = 0.0
        resampling = self.config.resampling
        wants_resample = resampling.resample_when == "always" or (
            effective_sample_size(posterior) < resampling.ess_threshold * n
        )
        if wants_resample or inject > 0:
            self._resample_particles(inject, estimate if local else None, ranges, angles, confirming)

    def _injection_probability(self, log_prior: np.ndarray, log_likelihood: np.ndarray, beam_count: int) -> float:
        """Augmented MCL on the per-beam likelihood, so that the rates do not depend on the number of beams."""
        scale = self.sensor_model.squash_exponent * max(beam_count, 1)
        per_beam = np.nan_to_num(log_likelihood, nan=-np.inf) / scale
        log_w_avg = _logsumexp(log_prior + per_beam)
        if self._log_w_slow is None:
            self._log_w_slow = self._log_w_fast = log_w_avg
        a_slow, a_fast = self.config.alpha_slow, self.config.alpha_fast
        self._log_w_slow = np.logaddexp(np.log1p(-a_slow) + self._log_w_slow, np.log(a_slow) + log_w_avg)
        self._log_w_fast = np.logaddexp(np.log1p(-a_fast) + self._log_w_fast, np.log(a_fast) + log_w_avg)
        return max(0.0, 1.0 - float(np.exp(self._log_w_fast - self._log_w_slow)))

    def _resample_particles(
        self,
        inject_probability: float,
        near: np.ndarray | None,
        ranges: np.ndarray,
        angles: np.ndarray,
        confirming: bool = False,
    ) -> None:
        """Resample, each new particle being a random guess with probability ``inject_probability`` (around
        ``near`` with ``recovery_local_std`` if given, else over free space: :meth:`_global_guesses` on the scan
        ``ranges`` (m) at beam ``angles`` (rad)) and a draw from the weights otherwise.

        With ``kld_sampling`` on, a filter that searches the whole map (guesses over free space) keeps
        ``max_particles``; one ``confirming`` a pose it has found draws the count KLD keeps for the cloud and puts
        the guesses in place of some of its particles. Otherwise the guesses are interleaved with the draws before
        KLD sampling counts the bins, as nav2 amcl does, and the count falls back once the cloud is tight again.
        """
        kld = self.config.kld
        systematic_kld = kld.kld_sampling and self.config.resampling.resampler == "systematic"
        if systematic_kld and (inject_probability == 0 or confirming):
            # Tracking, the common case, or confirming a pose found: draw only the particles KLD keeps for the
            # cloud, not max_particles of them.
            kept = kld_systematic_resample(self._weights, self._particles, self.rng, kld)
            particles = np.take(self._particles, kept, axis=0)
            guessed = None
            injected = 0
            if inject_probability > 0:
                guessed = self.rng.random(len(particles)) < inject_probability
                injected = int(np.count_nonzero(guessed))
                if injected:
                    particles[guessed] = self._global_guesses(injected, ranges, angles)
            self._resampled(particles, injected, guessed)
            return
        searching = kld.kld_sampling and inject_probability > 0 and near is None and not confirming
        count = kld.max_particles if kld.kld_sampling else self.num_particles
        particles = np.take(self._particles, self._resample(self._weights, self.rng, count), axis=0)
        guessed = self.rng.random(count) < inject_probability if inject_probability > 0 else np.zeros(count, bool)
        injected = int(np.count_nonzero(guessed))
        if injected:
            if near is None:
                particles[guessed] = self._global_guesses(injected, ranges, angles)
            else:
                guesses = near + self.rng.standard_normal((injected, 3)) * np.asarray(self.config.recovery_local_std)
                guesses[:, 2] = wrap_angle(guesses[:, 2])
                free = self.grid.is_free(guesses[:, :2])  # a guess in a wall stays the particle it would replace
                slots = np.flatnonzero(guessed)
                particles[slots[free]] = guesses[free]
                guessed[slots[~free]] = False
                injected = int(np.count_nonzero(guessed))
        if kld.kld_sampling and not searching:
            order = self.rng.permutation(count)  # the count is decided on a prefix: it must be a random one
            order = order[: kld_sample_count(particles[order], kld)]
            particles, guessed = particles[order], guessed[order]
            injected = int(np.count_nonzero(guessed))
        self._resampled(particles, injected, guessed)

    def _resampled(self, particles: np.ndarray, injected: int, guessed: np.ndarray | None) -> None:
        """Take the resampled ``particles`` ``(n, 3)``, ``injected`` of them (``guessed``, ``(n,)`` bool) guesses."""
        n = len(particles)
        self._belief = None
        if 0 < injected < n and guessed is not None:
            # Until a scan has weighed them, random particles are guesses, not belief: keep them out of the
            # estimate, its covariance and the convergence, which they would drag across the map.
            self._belief = np.where(guessed, 0.0, 1.0 / (n - injected))
        self.last_injected = injected
        self._particles = particles
        self._weights = np.full(n, 1.0 / n)
        self._weights_uniform = True

    def _scored_candidates(self, count: int, ranges: np.ndarray, angles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``count`` uniform poses over free space ``(count, 3)`` and their log-likelihood on the scan ``(count,)``
        (``-inf`` where it is not a number)."""
        candidates = self.grid.sample_free_poses(count, self.rng)
        return candidates, np.nan_to_num(self.sensor_model.log_likelihood(candidates, ranges, angles), nan=-np.inf)

    def _fits_better_elsewhere(self, log_likelihood: np.ndarray, ranges: np.ndarray, angles: np.ndarray) -> bool:
        """Whether one of ``recovery_candidates`` x N poses drawn over free space explains the scan (``ranges``
        ``(B,)`` m at ``angles`` ``(B,)`` rad) better than every particle does (``log_likelihood`` ``(N,)``), by
        ``recovery_margin`` per beam: the evidence that a pose flagged lost is really off."""
        per_particle = self.config.recovery_candidates
        if per_particle == 1 or ranges.size == 0:
            return False
        _, scores = self._scored_candidates(per_particle * self.num_particles, ranges, angles)
        best_particle = np.max(np.nan_to_num(log_likelihood, nan=-np.inf))
        return bool(np.max(scores) - best_particle > self.config.recovery_margin * ranges.size)

    def _fits_better_elsewhere_again(self, log_likelihood: np.ndarray, ranges: np.ndarray, angles: np.ndarray) -> bool:
        """Whether :meth:`_fits_better_elsewhere` has held on ``recovery_margin_scans`` lost scans in a row, this one
        (``log_likelihood`` ``(N,)`` of the particles on ``ranges`` ``(B,)`` m at ``angles`` ``(B,)`` rad) the last."""
        fits = self._fits_better_elsewhere(log_likelihood, ranges, angles)
        self._elsewhere_scans = self._elsewhere_scans + 1 if fits else 0
        return self._elsewhere_scans >= self.config.recovery_margin_scans

    def _watch_sees_better_pose(
        self, log_likelihood: np.ndarray, estimate: np.ndarray, ranges: np.ndarray, angles: np.ndarray
    ) -> bool:
        """The watch over a pose not flagged lost: whether the rival poses more than the local search's spread from
        the ``estimate`` (:class:`RivalPoses`, with ``recovery_watch_candidates`` new poses over free space at each
        scan) have beaten every particle (``log_likelihood`` ``(N,)``) on the scans (this one: ``ranges`` ``(B,)``
        m at ``angles`` ``(B,)`` rad) by enough evidence (``recovery_watch_drift``, ``recovery_watch_evidence``).
        So a pose that fits the scan almost as well as the true one (a room's mirror image) is found out once the
        scans keep preferring another."""
        count = self.config.recovery_watch_candidates
        if self.config.recovery != "health" or count == 0 or ranges.size == 0:
            return False
        candidates = np.concatenate([self._rivals.poses, self.grid.sample_free_poses(count, self.rng)])
        scores = np.nan_to_num(self.sensor_model.log_likelihood(candidates, ranges, angles), nan=-np.inf)
        best_rival = self._rivals.keep(candidates, scores, estimate, max(self.config.recovery_local_std[:2]))
        best_particle = np.max(np.nan_to_num(log_likelihood, nan=-np.inf))
        c = self.config
        return self._rivals.weigh_evidence(
            (best_rival - best_particle) / ranges.size, c.recovery_watch_drift, c.recovery_watch_evidence
        )

    def _global_guesses(self, count: int, ranges: np.ndarray, angles: np.ndarray) -> np.ndarray:
        """``count`` poses ``(count, 3)`` over free space, each drawn from ``recovery_candidates`` uniform ones by
        their likelihood on the scan: a proposal that puts the search's guesses where the scan fits."""
        per_guess = self.config.recovery_candidates
        if per_guess == 1:
            return self.grid.sample_free_poses(count, self.rng)
        candidates, log_likelihood = self._scored_candidates(count * per_guess, ranges, angles)
        best = float(np.max(log_likelihood))
        if not math.isfinite(best):
            return candidates[:count]
        probabilities = np.exp(log_likelihood - best)
        return candidates[self.rng.choice(candidates.shape[0], size=count, p=probabilities / probabilities.sum())]

    def estimate(self) -> np.ndarray:
        """The pose estimate ``[x, y, theta]``: weighted mean position and weighted circular mean heading.

        Particles injected by recovery at the last update, not yet weighed by a scan, are left out.
        """
        with self._lock:
            return self._estimate()

    def _estimate(self) -> np.ndarray:
        return _weighted_pose_mean(self._particles, self._belief_weights())

    def _belief_weights(self) -> np.ndarray:
        """The weights of the estimate: the particle weights, with particles injected at the last update at 0."""
        return self._weights if self._belief is None else self._belief

    def covariance(self) -> np.ndarray:
        """Weighted covariance ``(3, 3)`` of the particles about the estimate, heading residuals wrapped."""
        with self._lock:
            return _spread(self._particles, self._belief_weights(), self._estimate(), 0.0)[0]

    def effective_sample_size(self) -> float:
        """``1 / sum(w^2)`` of the normalised weights: N for uniform weights, 1 when one particle holds all."""
        with self._lock:
            return float(1.0 / np.dot(self._weights, self._weights))  # the weights are kept normalised

    def convergence(self, radius: float | None = None) -> float:
        """Percentage of the particle weight within ``radius`` (default ``convergence_radius``, 0.1 m) of the mean.

        With uniform weights (after every resampling) this is the seed report's percentage of particles.
        """
        radius = self.config.convergence_radius if radius is None else radius
        with self._lock:
            return 100.0 * _spread(self._particles, self._belief_weights(), self._estimate(), float(radius))[1]

    def pose_estimate(self, stamp_ns: int = 0) -> PoseEstimate:
        """The estimate with its covariance, convergence and effective sample size, from one weighted mean.

        Parameters
        ----------
        stamp_ns : int, optional
            The stamp of the scan it answers, nanoseconds.
        """
        with self._lock:
            weights = self._belief_weights()
            mean = _weighted_pose_mean(self._particles, weights)
            covariance, within = _spread(self._particles, weights, mean, self.config.convergence_radius)
            return PoseEstimate(
                stamp_ns=int(stamp_ns),
                mean=mean,
                covariance=covariance,
                convergence_pct=100.0 * within,
                ess=float(1.0 / np.dot(self._weights, self._weights)),
                num_particles=self.num_particles,
                health=self.health,
                lost=self._detector.lost,
            )
