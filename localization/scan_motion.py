"""Motion from the scans where the wheel odometry contradicts them.

The VESC counts wheel turns: a car that skids on a wet floor, slides wide through a turn or spins its wheels against
a wall moves otherwise than its odometry says, and a particle filter that moves its particles by the odometry alone
carries the whole cloud off with it. :class:`ScanMotion` matches each scan against a keyframe, the scan of about
``scan_matching_period`` earlier (:func:`~localization.scan_matching.best_match`, started from the odometry's motion
between the two, from standing still, and from the turn the range profiles show), and compares the two motions over
that interval, in base_link:

- the wheel odometry's, with the spread of its own error over one interval, ``scan_matching_odometry_std``. On a
  good floor that is millimetres: far less than the motion model's noise, which spreads the particles to keep the
  cloud searching and is no measure of the odometry;
- the scans', with its information matrix over ``scan_matching_sigma ** 2``, which is near 0 in a direction the
  scans cannot see (along a bare hallway).

When the squared Mahalanobis distance between them, ``D = d^T (S_scan + S_odometry)^-1 d``, is above
``scan_matching_gate``, the odometry is contradicted: its spread is widened until the two motions are one standard
deviation apart (``S_odometry * D``), and the particles are moved on by the difference between the odometry's motion
and the two fused by their information, ``(H_scan + H'_odometry)^-1 (H_scan m_scan + H'_odometry m_odometry)``: to
the scans' motion in the directions the scans fix, and to the odometry's in the others. Otherwise nothing changes,
so that while the two agree the filter is exactly the odometry-driven one.

A contradiction is carried on until the next match (:meth:`ScanMotion.carried`): half the cloud goes on as the
scans last saw the car go, the other half as the odometry says. Wheels that spin against a wall would otherwise
carry the whole cloud on between two matches, and the scans in between weigh only the odometry's guesses.

A lidar pressed against a wall (a car pinned after a crash) has most of its returns nearer than the matching uses,
and no guess matches. Its wheels may spin all the same, so then half the cloud is moved back to standing still
and the next scan weighs the two halves, as for a contradicted odometry; with no returns at all (a dropout) the
odometry carries the cloud.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from localization.geometry import compose, inverse, wrap_angle
from localization.scan_matching import best_match, scan_points, turn_guess
from localization.sensor_model import SensorConfig
from localization.settings import check_settings, setting

MAX_KEYFRAME_AGE_S = 1.0
"""A keyframe older than this is replaced rather than matched: the odometry guess is too far off to start from."""


MAX_TURN_GUESS_RAD = 0.6
"""The largest turn between a keyframe and a scan searched for from the range profiles alone: a collision spun the
simulated car by up to 0.41 rad in 0.125 s, which its odometry did not see."""


@dataclass(frozen=True)
class ScanMotionConfig:
    """Scan-to-scan matching against the wheel odometry."""

    scan_matching: bool = setting(
        True,
        "where scan-to-scan matching contradicts the wheel odometry, the particles follow the scans' motion in the "
        "directions the scans fix",
    )
    scan_matching_period: float = setting(
        0.1, "each scan is matched against the keyframe of at least this long before", "s", minimum=0.0
    )
    scan_matching_beams: int = setting(
        270, "beams of each scan matched, spread evenly over the scan (all of them when it has fewer)", minimum=3
    )
    scan_matching_min_range: float = setting(
        0.5,
        "returns nearer than this are left out of the matching: the car itself, something on the sensor, which "
        "stand still in the lidar's frame whatever the car does",
        "m",
        minimum=0.0,
    )
    scan_matching_sigma: float = setting(
        0.015,
        "spread of one point's distance to the matched surface, for the match's information",
        "m",
        above=0.0,
    )
    scan_matching_odometry_std: tuple = setting(
        (0.001, 0.001, 0.001),
        "spread of the wheel odometry's own error over one keyframe interval in x, y, theta, that the scans' "
        "motion is tested against",
        "m, m, rad",
        above=0.0,
    )
    scan_matching_gate: float = setting(
        16.0,
        "the odometry is contradicted when the squared Mahalanobis distance between the two motions is above this",
        minimum=0.0,
    )

    def __post_init__(self) -> None:
        check_settings(self)


@dataclass
class _Keyframe:
    stamp_s: float
    ranges: np.ndarray  # the matched beams' ranges, map metres, NaN without a return
    angles: np.ndarray  # their bearings, radians


def lidar_against_obstacle(ranges: np.ndarray, nearest_m: float) -> bool:
    """Whether most of a scan's returns are nearer than ``nearest_m``: the lidar against a wall or an obstacle, which
    leaves too few returns beyond it to match. A dropout (no returns) is not.

    Parameters
    ----------
    ranges : ndarray, shape (M,)
        The scan's ranges, lidar metres; NaN and infinite ones are no returns.
    nearest_m : float
        The nearest range the matching uses, lidar metres.
    """
    returns = np.asarray(ranges, dtype=float)
    returns = returns[np.isfinite(returns)]
    near = np.count_nonzero(returns < nearest_m)
    return near > returns.size - near


def _lidar_to_base_jacobian_inverse(offset_m: float, turn_rad: float) -> np.ndarray:
    """``J^-1`` of the base_link motion ``T (+) L (+) T^-1`` with respect to the lidar motion ``L``, for the lidar
    ``offset_m`` ahead of base_link and a motion that turns by ``turn_rad``."""
    return np.array(
        [[1.0, 0.0, -offset_m * math.sin(turn_rad)], [0.0, 1.0, offset_m * math.cos(turn_rad)], [0.0, 0.0, 1.0]]
    )


def _compose_floats(a: tuple, dx: float, dy: float, dtheta: float) -> tuple:
    """``a (+) (dx, dy, dtheta)`` on plain floats, heading unwrapped: per odometry message, where arrays cost."""
    x, y, theta = a
    c, s = math.cos(theta), math.sin(theta)
    return (x + c * dx - s * dy, y + s * dx + c * dy, theta + dtheta)


def _as_pose(a: tuple) -> np.ndarray:
    return np.array([a[0], a[1], wrap_angle(float(a[2]))])


class ScanMotion:
    """Keeps the keyframe and the odometry since it, and says when and how the particles must be moved on.

    Parameters
    ----------
    config : ScanMotionConfig
    sensor : SensorConfig
        The lidar's range limits, mount (``lidar_offset_x``) and map scale.
    motion_sigma : callable, optional
        The motion model's noise spread for one step, ``sigma(odometry (3,)) -> (3,)`` (m, m, rad)
        (:meth:`MotionModel.sigma <localization.motion_model.MotionModel.sigma>`): a contradiction within it over
        the interval is one the cloud's spread already covers, and is not carried on. None carries every
        contradiction.
    """

    def __init__(
        self,
        config: ScanMotionConfig,
        sensor: SensorConfig,
        motion_sigma: Callable[[np.ndarray], np.ndarray] | None = None,
    ) -> None:
        self.config = config
        self._sensor = sensor
        self._motion_sigma = motion_sigma
        self._lidar = np.array([sensor.lidar_offset_x, 0.0, 0.0])
        self._lidar_inverse = inverse(self._lidar)
        self._odometry_information = np.diag(1.0 / np.square(config.scan_matching_odometry_std))
        self._keyframe: _Keyframe | None = None
        # Since the keyframe, in its frame (m, m, rad, headings unwrapped): the odometry, the motion the particles
        # made (walls permitting), and the motion they would have made of the odometry alone.
        self._odometry = self._applied = self._uncarried = (0.0, 0.0, 0.0)
        # Whether the last match contradicted the odometry, and the contradiction carried on to the odometry until
        # the next match: the interval's odometry motion, the scans' fused motion less it, and the odometry motion's
        # squared length.
        self._contradicted = False
        self._slip: tuple[np.ndarray, np.ndarray, float] | None = None

    def reset(self) -> None:
        """Forget the keyframe, the odometry since it and the last contradiction (the particles were placed
        anew)."""
        self._keyframe = None
        self._odometry = self._applied = self._uncarried = (0.0, 0.0, 0.0)
        self._contradicted = False
        self._slip = None

    def carried(self, step: np.ndarray) -> np.ndarray:
        """The step for half the particles to take for one odometry step: ``step`` itself (the same object), or,
        while the last match contradicted the odometry, the step with its share of that contradiction added.

        A car pinned against a wall or skidding goes on between two matches as the scans last saw it go. The
        share is the step's projection on the contradicted interval's odometry motion, between 0 and 1: wheels
        spinning as before carry the particles as far as the scans saw the car go, and a step the other way is
        taken as it is. The other half of the cloud follows the odometry, so that the scans weigh the two, as for
        the correction; the next match measures and corrects what was carried.

        Parameters
        ----------
        step : ndarray, shape (3,)
            ``[dx, dy, dtheta]`` of the odometry, in the body frame before the step, m and rad.

        Returns
        -------
        ndarray, shape (3,)
        """
        if self._slip is None:
            return step
        odometry, gap, length2 = self._slip
        share = min(max(float(step @ odometry) / length2, 0.0), 1.0)
        return step + share * gap

    def add_odometry(self, step: np.ndarray, moved_share: float = 1.0, taken: np.ndarray | None = None) -> None:
        """Count one motion update the particles were given.

        Parameters
        ----------
        step : ndarray, shape (3,)
            ``[dx, dy, dtheta]`` of the odometry, in the body frame before the step, m and rad.
        moved_share : float, optional
            The share of the particles that made their step (walls stop the others): the cloud moved by about
            ``moved_share * taken``, and the correction is counted from there, so that a car pinned against a wall,
            whose particles the wall already holds, is not moved back from it.
        taken : ndarray, shape (3,), optional
            The step the particles were given, :meth:`carried`; ``step`` when omitted.
        """
        if self._keyframe is None:
            return
        dx, dy, dtheta = float(step[0]), float(step[1]), float(step[2])
        self._odometry = _compose_floats(self._odometry, dx, dy, dtheta)
        self._uncarried = _compose_floats(self._uncarried, moved_share * dx, moved_share * dy, moved_share * dtheta)
        if taken is not None:
            dx, dy, dtheta = float(taken[0]), float(taken[1]), float(taken[2])
        self._applied = _compose_floats(self._applied, moved_share * dx, moved_share * dy, moved_share * dtheta)

    def correction(self, stamp_s: float, ranges: np.ndarray, angles: np.ndarray) -> np.ndarray | None:
        """The motion to add to every particle for a new scan, in its body frame, or None.

        Parameters
        ----------
        stamp_s : float
            The scan's stamp, s; the particles have been carried to it.
        ranges, angles : ndarray, shape (M,)
            The full scan, lidar metres and radians.

        Returns
        -------
        ndarray, shape (3,) or None
            ``[dx, dy, dtheta]`` (m, m, rad) when the scan was matched against the keyframe and contradicts the
            odometry since it; with no match while the lidar is against something
            (:func:`lidar_against_obstacle`) and the particles moved, the step back to standing still; after an
            interval that carried a contradiction, and agrees or does not match, the step to where the odometry
            alone would have taken the particles. None otherwise (no keyframe yet, too soon, no match, or
            agreement).
        """
        config = self.config
        keyframe = self._keyframe
        age_s = math.inf if keyframe is None else stamp_s - keyframe.stamp_s
        if 0.0 <= age_s < config.scan_matching_period:
            return None
        stride = max(1, len(ranges) // config.scan_matching_beams)
        sensor = self._sensor
        nearest_m = max(sensor.range_min, config.scan_matching_min_range)
        scan = _Keyframe(
            stamp_s,
            scan_points(ranges[::stride], nearest_m, sensor.max_range, sensor.lidar_scale_to_map_scale),
            np.asarray(angles[::stride], dtype=float),
        )
        carried = self._applied != self._uncarried
        odometry, applied, uncarried = _as_pose(self._odometry), _as_pose(self._applied), _as_pose(self._uncarried)
        # What the particles would have made of the odometry alone, from where they are: None if that is where.
        undo_carry = compose(inverse(applied), uncarried) if carried else None
        self._keyframe = scan
        self._odometry = self._applied = self._uncarried = (0.0, 0.0, 0.0)
        contradicted_before, self._contradicted, self._slip = self._contradicted, False, None
        if keyframe is None or not 0.0 <= age_s <= MAX_KEYFRAME_AGE_S:
            return undo_carry  # the first keyframe, or one from before a jump of the clock
        if not np.array_equal(keyframe.angles, scan.angles):
            return undo_carry  # a new scan geometry
        lidar_guess = compose(compose(self._lidar_inverse, odometry), self._lidar)
        guesses = [lidar_guess, np.zeros(3)]
        turn = turn_guess(keyframe.ranges, scan.ranges, scan.angles, MAX_TURN_GUESS_RAD)
        if turn != 0.0:
            guesses.append(np.array([0.0, 0.0, turn]))
        match = best_match(keyframe.ranges, scan.ranges, scan.angles, guesses)
        if not match.converged:
            if any(applied) and lidar_against_obstacle(ranges, nearest_m):
                # The scans cannot tell the motion, and wheels against a wall may spin: half the cloud stands still.
                return inverse(applied)
            return undo_carry
        fused = self._fused_motion(odometry, match.motion, match.information)
        if fused is None:
            return undo_carry
        self._contradicted = True
        gap = fused - odometry
        gap[2] = wrap_angle(float(gap[2]))
        length2 = float(odometry @ odometry)
        if contradicted_before and length2 > 0.0 and self._beyond_motion_noise(odometry, gap):
            self._slip = (odometry, gap, length2)  # a one-off (a bad match, a kidnap) is not carried on
        return compose(inverse(applied), fused)

    def _beyond_motion_noise(self, odometry: np.ndarray, gap: np.ndarray) -> bool:
        """Whether ``gap`` (3,) is more than one standard deviation of the motion model's noise over an interval
        of ``odometry`` (3,) away (Mahalanobis, per dimension independent); always, without a motion model."""
        if self._motion_sigma is None:
            return True
        spread = self._motion_sigma(odometry)
        with np.errstate(divide="ignore", invalid="ignore"):
            scaled = np.where(gap == 0.0, 0.0, gap / spread)
        return float(scaled @ scaled) > 1.0

    def _fused_motion(
        self, odometry: np.ndarray, lidar_motion: np.ndarray, lidar_information: np.ndarray
    ) -> np.ndarray | None:
        """The base_link motion since the keyframe, fused from the odometry's and the scans', when they disagree
        beyond the gate; None when they agree."""
        config = self.config
        scan_motion = compose(compose(self._lidar, lidar_motion), self._lidar_inverse)
        j_inv = _lidar_to_base_jacobian_inverse(self._lidar[0], lidar_motion[2])
        scan_information = j_inv.T @ lidar_information @ j_inv / config.scan_matching_sigma**2
        difference = scan_motion - odometry
        difference[2] = wrap_angle(float(difference[2]))
        odometry_information = self._odometry_information
        # (S_scan + S_odometry)^-1 = H_scan (H_scan + H_odometry)^-1 H_odometry: no inverse of H_scan, which is
        # singular along a bare hallway.
        total = scan_information + odometry_information
        distance = float(difference @ (scan_information @ np.linalg.solve(total, odometry_information @ difference)))
        if not distance > config.scan_matching_gate:
            return None
        widened = odometry_information / distance
        return odometry + np.linalg.solve(scan_information + widened, scan_information @ difference)
