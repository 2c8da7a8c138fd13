"""The one place where sensor messages become particle filter calls: for the simulator, bag replay and the car.

:class:`Localizer` takes the four message streams a localization node listens to, as plain values:

- :meth:`Localizer.on_map`: a map (the filter is built, or rebuilt keeping the particles, when it changes);
- :meth:`Localizer.on_initial_pose`: a pose and its covariance, as /initialpose carries them;
- :meth:`Localizer.on_odometry`: a stamped body-frame twist, integrated between stamps into motion updates
  (:class:`~localization.odometry.TwistIntegrator`);
- :meth:`Localizer.on_scan`: a stamped scan. The particles are first carried to the scan's stamp with the latest
  twist, then weighed and resampled, and the answer is a :class:`~localization.pose_estimate.PoseEstimate`.

The closed-loop runner, the bag replay and the ROS node all drive the filter through this class and nothing else,
so the harness measures the code that runs on the car, and one message stream gives the same bits on every path.

A bad message never raises out of a handler: it is dropped, or used with a safe fallback, and a
:class:`PipelineWarning` says what happened. Warnings go to the ``on_warning`` callback (the node logs them), or
are kept in :attr:`Localizer.warnings` (the runner and the replay write them to ``events.json``). Every method
may be called from any thread: one lock serialises them.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numba
import numpy as np

from localization.config import FilterConfig
from localization.map import OccupancyGrid
from localization.motion_model import motion_model_from_config
from localization.odometry import DEFAULT_MAX_DT, TwistIntegrator
from localization.particle_filter import ParticleFilter
from localization.pose_estimate import PoseEstimate
from localization.scan_motion import ScanMotion

SCAN_GAP_WARNING_S = 1.0
"""A scan arriving this long after the previous one is used, with a warning (dropped messages, a paused source)."""

SCAN_CLOCK_TOLERANCE_S = 1.0
"""How far, s, a scan's stamp may stray from the odometry's and from the scans' own clock before it is dropped.

A scan stamped this much ahead of both the newest odometry message and the previous scan, or stamped back by any
amount while the odometry clock has not gone back too, is dropped with a warning. A second scan that continues
the dropped one's clock (within this tolerance after it) is used: the lidar's clock really moved (a reset, dead
odometry), and the scans cannot be held back for ever.
"""


@dataclass(frozen=True)
class PipelineWarning:
    """Something wrong with one message, and what the pipeline did about it.

    Attributes
    ----------
    stamp_ns : int or None
        The message's stamp, nanoseconds, when it has a usable one.
    source : {"map", "initial_pose", "odometry", "scan"}
        The stream the message came on.
    message : str
        What was wrong and what was done.
    """

    stamp_ns: int | None
    source: str
    message: str

    def __str__(self) -> str:
        where = "" if self.stamp_ns is None else f"t={self.stamp_ns / 1e9:.3f}: "
        return f"{where}{self.source}: {self.message}"


@numba.njit(cache=True)
def _count_suspicious(ranges: np.ndarray) -> int:
    """How many ranges are NaN or finite and negative (REP 117's +-inf are not faults)."""
    count = 0
    for r in ranges:
        if math.isnan(r) or (math.isfinite(r) and r < 0.0):
            count += 1
    return count


def _covariance_fault(covariance: np.ndarray, grid: OccupancyGrid) -> str | None:
    """Why a covariance of x, y, theta (m^2, rad^2) cannot spread the initial particles, or None.

    Beyond the map's diagonal in position, or a full turn in heading, a spread says nothing the map does not.
    """
    if covariance.shape != (3, 3) or not np.all(np.isfinite(covariance)):
        return "is not finite or not 3x3"
    variances = np.diag(covariance)
    if np.any(variances < 0.0):
        return f"has a negative variance ({variances.tolist()})"
    diagonal_m = math.hypot(grid.width, grid.height) * grid.resolution
    if max(variances[0], variances[1]) > diagonal_m**2 or variances[2] > (2 * math.pi) ** 2:
        return f"spreads beyond the map ({diagonal_m:.1f} m across) or a full turn: variances {variances.tolist()}"
    return None


def _seconds(stamp_ns: Any) -> float:
    """Integer nanoseconds as float seconds; NaN for anything that is not a number."""
    try:
        return float(stamp_ns) / 1e9
    except (TypeError, ValueError):
        return math.nan


class Localizer:
    """Monte Carlo Localization fed by message streams.

    Parameters
    ----------
    grid : OccupancyGrid, optional
        The map; without one the localizer waits for :meth:`on_map`.
    config : FilterConfig, optional
        The filter's settings (the defaults when omitted).
    rng : numpy.random.Generator, optional
        Every random draw of the filter, across map changes; from ``config.seed`` when omitted.
    max_odometry_dt : float, optional
        Longest interval, s, one odometry message's twist is integrated over (and a scan extrapolated to).
    on_warning : callable, optional
        Called with each :class:`PipelineWarning`; when omitted they are kept in :attr:`warnings`.

    Raises
    ------
    ValueError
        If ``grid`` has no free cell, or ``max_odometry_dt`` is not a positive number of seconds.

    Attributes
    ----------
    config : FilterConfig
    warnings : list of PipelineWarning
        The warnings so far, when no ``on_warning`` callback was given.
    """

    def __init__(
        self,
        grid: OccupancyGrid | None = None,
        config: FilterConfig | None = None,
        rng: np.random.Generator | None = None,
        *,
        max_odometry_dt: float = DEFAULT_MAX_DT,
        on_warning: Callable[[PipelineWarning], None] | None = None,
    ) -> None:
        self.config = FilterConfig() if config is None else config
        seed = self.config.seed
        self.rng = np.random.default_rng(None if seed < 0 else seed) if rng is None else rng
        self.warnings: list[PipelineWarning] = []
        self._on_warning = on_warning if on_warning is not None else self.warnings.append
        motion = self.config.motion
        self._twists = TwistIntegrator(max_odometry_dt, motion.max_odometry_speed, motion.max_odometry_yaw_rate)
        self._lock = threading.RLock()
        self._filter: ParticleFilter | None = None
        self._initialized = False
        self._last_scan_ns: int | None = None  # the latest scan used
        self._received_scan_ns: int | None = None  # the latest scan with an integer stamp, used or not
        self._latest: PoseEstimate | None = None
        self._checked_angles: np.ndarray | None = None
        self._beam_geometry: tuple[int, float, float] | None = None  # (count, first, last) of the latest scan
        self._scan_motion = (
            ScanMotion(self.config.scan_motion, self.config.sensor, motion_model_from_config(motion).sigma)
            if self.config.scan_motion.scan_matching
            else None
        )
        if grid is not None:
            self._filter = ParticleFilter(grid, rng=self.rng, config=self.config)

    @property
    def filter(self) -> ParticleFilter | None:
        """The particle filter, once a map is in (for reading its particles; feed it through the handlers)."""
        return self._filter

    @property
    def initialized(self) -> bool:
        """Whether the particles have been placed (an initial pose or global localisation)."""
        return self._initialized

    @property
    def latest(self) -> PoseEstimate | None:
        """The estimate of the latest scan used, or None before the first."""
        return self._latest

    @property
    def odometry_clock_s(self) -> float | None:
        """Stamp, seconds, of the newest odometry message integrated, or None before the first."""
        return self._twists.latest_message_stamp

    def _warn(self, stamp_ns: int | None, source: str, message: str) -> None:
        self._on_warning(PipelineWarning(stamp_ns, source, message))

    # --- the map and the initial belief -------------------------------------------------------------------------

    def on_map(self, grid: OccupancyGrid) -> bool:
        """Use a map: build the filter on it, carrying the particles over if they were placed on an earlier map.

        Returns
        -------
        bool
            True if the filter was (re)built; False for the same map again (map_server republishing it) or a map
            that cannot be used (with a warning).
        """
        with self._lock:
            previous = self._filter
            if previous is not None and previous.grid.digest == grid.digest:
                return False
            try:
                pf = ParticleFilter(grid, rng=self.rng, config=self.config)
            except ValueError as exc:
                self._warn(None, "map", f"ignored a map that cannot be used: {exc}")
                return False
            if previous is not None and self._initialized:
                pf.set_particles(previous.particles, previous.weights)
            self._filter = pf
            return True

    def on_initial_pose(self, pose: Any, covariance: Any = None, stamp_ns: int | None = None) -> bool:
        """Draw the particles around a pose, as /initialpose asks.

        Parameters
        ----------
        pose : array_like, shape (3,)
            ``[x, y, theta]`` in the map frame, metres and radians.
        covariance : array_like, shape (3, 3), optional
            Of x, y and theta (m^2, rad^2). A diagonal one draws each axis independently with the square roots of
            its diagonal as standard deviations; a full one draws from it. When omitted, or not finite (with a
            warning), the cloud has ``initial_position_std`` and ``initial_heading_std``.
        stamp_ns : int, optional
            The message's stamp, for the warnings.

        Returns
        -------
        bool
            Whether the particles were placed; False (with a warning) before a map or for a pose that is not three
            finite numbers.
        """
        with self._lock:
            pf = self._filter
            if pf is None:
                self._warn(stamp_ns, "initial_pose", "no map yet: ignored the initial pose")
                return False
            try:
                pose = np.asarray(pose, dtype=float)
            except (TypeError, ValueError):
                pose = np.full(3, np.nan)
            if pose.shape != (3,) or not np.all(np.isfinite(pose)):
                self._warn(stamp_ns, "initial_pose", f"ignored an initial pose that is not 3 finite numbers: {pose}")
                return False
            if covariance is None:
                pf.initialize(pose)
            else:
                self._initialize_with_covariance(pf, pose, covariance, stamp_ns)
            self._placed()
            return True

    def _initialize_with_covariance(
        self, pf: ParticleFilter, pose: np.ndarray, covariance: Any, stamp_ns: int | None
    ) -> None:
        try:
            covariance = np.asarray(covariance, dtype=float)
        except (TypeError, ValueError):
            covariance = np.full((3, 3), np.nan)
        fault = _covariance_fault(covariance, pf.grid)
        if fault is not None:
            self._warn(
                stamp_ns,
                "initial_pose",
                f"the initial pose's covariance {fault}; spreading the particles by initial_position_std and "
                "initial_heading_std instead",
            )
            pf.initialize(pose)
        elif np.count_nonzero(covariance - np.diag(np.diag(covariance))) == 0:
            pf.initialize(pose, std=np.sqrt(np.diag(covariance)))
        else:
            pf.initialize(pose, covariance=covariance)

    def initialize_global(self) -> bool:
        """Spread the particles uniformly over the map's free space; False (with a warning) before a map."""
        with self._lock:
            if self._filter is None:
                self._warn(None, "initial_pose", "no map yet: cannot spread the particles over it")
                return False
            self._filter.initialize_global()
            self._placed()
            return True

    def _placed(self) -> None:
        """The particles were placed anew: the odometry since the keyframe no longer says how they moved."""
        self._initialized = True
        if self._scan_motion is not None:
            self._scan_motion.reset()

    # --- the sensor streams -------------------------------------------------------------------------------------

    def on_odometry(self, stamp_ns: int, vx: float, vy: float, omega: float) -> bool:
        """Integrate one body-frame twist (m/s, m/s, rad/s) since the previous message and move the particles.

        Odometry is integrated from the first message on, so that the first motion update after the particles are
        placed covers only the time since the message before it; before then it moves nothing.

        Returns
        -------
        bool
            Whether the message's twist was usable (it becomes the twist a scan is extrapolated with).
        """
        with self._lock:
            step = self._twists.step(_seconds(stamp_ns), vx, vy, omega)
            stamp = stamp_ns if isinstance(stamp_ns, (int, np.integer)) else None
            if step.warning is not None:
                self._warn(stamp, "odometry", step.warning)
            if self._filter is None:
                self._warn(stamp, "odometry", "no map yet: odometry is not applied until a map arrives")
            elif step.odometry is not None and self._initialized:
                self._predict(self._filter, stamp, step.odometry)
            return step.odometry is not None or step.warning is None

    def _predict(self, pf: ParticleFilter, stamp_ns: int | None, odometry: np.ndarray) -> None:
        scan_motion = self._scan_motion
        # While lost the whole cloud follows the odometry: carried, the search settled sooner, and on look-alikes.
        carried = odometry if scan_motion is None or pf.lost else scan_motion.carried(odometry)
        try:
            if carried is odometry:
                pf.predict(odometry)
            else:  # half the cloud goes on as the scans last saw the car go, half as the odometry says
                pf.predict(carried, every=2, others=odometry)
        except ValueError as exc:  # a twist so large that its displacement is not finite
            self._warn(stamp_ns, "odometry", f"ignored a motion update: {exc}")
            return
        if scan_motion is not None:
            scan_motion.add_odometry(odometry, 1.0 - pf.last_stopped / pf.num_particles, carried)

    def on_scan(self, stamp_ns: int, ranges: Any, angles: Any) -> PoseEstimate | None:
        """Carry the particles to the scan's stamp, weigh them by the scan and resample.

        Parameters
        ----------
        stamp_ns : int
            The scan's stamp, integer nanoseconds.
        ranges : array_like, shape (M,)
            Metres; NaN, infinite and negative values are handled per ``invalid_ranges`` (NaN and negative ones
            with a warning).
        angles : array_like, shape (M,)
            Beam angles in the laser frame, radians, increasing or decreasing (:func:`scan_angles`). Passing the
            same read-only array for every scan of one geometry (:class:`ScanAngleCache`) checks it once.

        Returns
        -------
        PoseEstimate or None
            None when the scan was not used: before a map or an initial pose, a repeated stamp, angles that do not
            fit the ranges. A warning says why.
        """
        with self._lock:
            if not isinstance(stamp_ns, (int, np.integer)):
                self._warn(None, "scan", f"ignored a scan stamped {stamp_ns!r}: expected integer nanoseconds")
                return None
            stamp_ns = int(stamp_ns)
            pf = self._filter
            if pf is None:
                self._warn(stamp_ns, "scan", "no map yet: scans are ignored until a map arrives")
                return None
            if not self._initialized:
                self._warn(
                    stamp_ns,
                    "scan",
                    "not initialised: scans are ignored until an initial pose (or global localisation)",
                )
                return None
            scan = self._checked_scan(stamp_ns, ranges, angles)
            if scan is None or not self._accept_scan_stamp(stamp_ns):
                return None
            ranges, angles = scan
            self._check_beam_geometry(pf, stamp_ns, angles)
            ahead = self._twists.advance(stamp_ns / 1e9)
            if ahead.odometry is not None:
                self._predict(pf, stamp_ns, ahead.odometry)
            if self._scan_motion is not None:
                correction = self._scan_motion.correction(stamp_ns / 1e9, ranges, angles)
                if correction is not None:  # half the cloud follows the scans, and this scan weighs both halves
                    pf.predict(correction, every=2)
            pf.weigh(ranges, angles, stamp_ns / 1e9)
            estimate = pf.pose_estimate(stamp_ns)
            if not estimate.is_finite():
                self._warn(stamp_ns, "scan", f"the filter's estimate is not finite ({estimate.mean}); not used")
                return None
            self._latest = estimate
            return estimate

    def _checked_scan(self, stamp_ns: int, ranges: Any, angles: Any) -> tuple[np.ndarray, np.ndarray] | None:
        """``(ranges, angles)`` as float64 with increasing angles, or None (with a warning) if they do not fit."""
        try:
            ranges = np.asarray(ranges, dtype=float)
            checked = angles is self._checked_angles
            angles = np.asarray(angles, dtype=float)
        except (TypeError, ValueError) as exc:
            self._warn(stamp_ns, "scan", f"ignored a scan whose ranges or angles are not numbers: {exc}")
            return None
        if ranges.ndim != 1 or ranges.shape != angles.shape or ranges.size < 2:
            self._warn(
                stamp_ns,
                "scan",
                f"ignored a scan with {ranges.shape} ranges and {angles.shape} angles: expected as many of each, "
                "at least 2",
            )
            return None
        if not checked:
            steps = np.diff(angles)
            if not (np.all(np.isfinite(angles)) and (np.all(steps > 0) or np.all(steps < 0))):
                self._warn(stamp_ns, "scan", "ignored a scan whose angles are not finite and strictly monotonic")
                return None
            self._checked_angles = angles
        if angles[0] > angles[-1]:  # a clockwise scan (negative angle_increment): the filter wants increasing
            ranges, angles = ranges[::-1], angles[::-1]
        suspicious = _count_suspicious(ranges)
        if suspicious:
            # A negative range is no reading, as NaN is: to every part of the filter, not to the sensor model alone
            # (the scan matching took them for returns nearer than its nearest range, a lidar against a wall).
            ranges = np.where(ranges < 0.0, np.nan, ranges)
            self._warn(
                stamp_ns,
                "scan",
                f"{suspicious} of {ranges.size} ranges are NaN or negative; handled as "
                f"invalid_ranges={self.config.sensor.invalid_ranges!r}",
            )
        return ranges, angles

    def _check_beam_geometry(self, pf: ParticleFilter, stamp_ns: int, angles: np.ndarray) -> None:
        """Warn when a scan's beams differ from the previous scan's (the scan is used as it says), and once per
        scan geometry when the field of view holds fewer beams than the filter scores."""
        geometry = (angles.size, float(angles[0]), float(angles[-1]))
        previous = self._beam_geometry
        if geometry == previous:
            return
        self._beam_geometry = geometry
        if previous is not None:
            self._warn(
                stamp_ns,
                "scan",
                f"the scan's beams changed from {previous[0]} over [{previous[1]:.4f}, {previous[2]:.4f}] rad to "
                f"{geometry[0]} over [{geometry[1]:.4f}, {geometry[2]:.4f}] rad (another lidar or driver setting "
                "on the topic?): using the scan's own angles",
            )
        scored, wanted = pf.beams_for(angles)[0].size, self.config.sensor.num_beams_per_particle
        if scored < wanted:
            self._warn(
                stamp_ns,
                "scan",
                f"num_beams_per_particle = {wanted}, but the scan has only {scored} beams in scan_field_of_view: "
                f"scoring each of those {scored} once",
            )

    def _accept_scan_stamp(self, stamp_ns: int) -> bool:
        """Whether a scan's stamp fits the scans before it and the odometry clock (:data:`SCAN_CLOCK_TOLERANCE_S`)."""
        previous, received = self._last_scan_ns, self._received_scan_ns
        self._received_scan_ns = stamp_ns
        if previous is None:
            self._last_scan_ns = stamp_ns
            return True
        dt = (stamp_ns - previous) * 1e-9
        if dt == 0.0:
            self._warn(stamp_ns, "scan", "ignored a scan with the same stamp as the previous one: a duplicate")
            return False
        tolerance = SCAN_CLOCK_TOLERANCE_S
        odometry = self.odometry_clock_s
        if self._twists.pending_backward_stamp is not None:  # the odometry may be restarting too
            odometry = self._twists.pending_backward_stamp
        since_odometry = math.nan if odometry is None else stamp_ns * 1e-9 - odometry
        after_dropped = math.nan if received is None or received == previous else (stamp_ns - received) * 1e-9
        continues_dropped = 0.0 < after_dropped <= tolerance
        if dt < 0.0:
            odometry_went_back = odometry is not None and odometry < previous * 1e-9
            odometry_went_back = odometry_went_back and abs(since_odometry) <= tolerance
            if not (-dt > tolerance and (odometry_went_back or continues_dropped)):
                self._warn(
                    stamp_ns,
                    "scan",
                    f"ignored a scan stamped {-dt:.3f} s before the previous one, while the odometry clock did not "
                    "go back (out of order?)",
                )
                return False
            self._warn(stamp_ns, "scan", f"scan clock went back {-dt:.3f} s (a bag loop or a reset): following it")
        elif since_odometry > tolerance and dt > tolerance and not continues_dropped:
            self._warn(
                stamp_ns,
                "scan",
                f"ignored a scan stamped {since_odometry:.3f} s after the newest odometry message and {dt:.3f} s "
                "after the previous scan: its clock disagrees with both",
            )
            return False
        elif dt > SCAN_GAP_WARNING_S:
            self._warn(stamp_ns, "scan", f"{dt:.3f} s since the previous scan (dropped messages or a paused source?)")
        self._last_scan_ns = stamp_ns
        return True
