"""How well the filter is doing, from the scan alone: a health score per scan and a lost detector on it.

The seed report's convergence percentage measures how tight the particle cloud is, not whether it is in the right
place: a cloud that follows wrong odometry through a wall stays tight. :class:`ScanHealth` instead asks the scan.
It casts the scored beams from the estimate (the lidar ``lidar_offset_x`` ahead of it) and counts the beams with a
return whose measured range is within ``health_tolerance`` of the range the map predicts. Beams without a return
(max range, NaN, below ``range_min``) say nothing and are left out, so a lidar dropout or a black wall does not look
like being lost. While the pose is right, most returns agree (the rest hit people, boxes, the map's errors); once
it is wrong by more than the tolerance, few do.

:class:`LostDetector` smooths the score over ``health_time_constant`` seconds and flags the pose as lost when the
smoothed health falls below ``lost_below``, until it rises above ``found_above`` again (hysteresis, so that one
cluttered scan neither raises nor clears the flag).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from localization.map import OccupancyGrid
from localization.raycast import ExactRangeMethod
from localization.sensor_model import SensorConfig
from localization.settings import check_settings, setting


@dataclass(frozen=True)
class HealthConfig:
    """The health score's tolerance and the lost detector's thresholds."""

    health_tolerance: float = setting(
        0.3,
        "a beam agrees with the map when its range is within this of the range expected from the estimate",
        "m",
        above=0.0,
    )
    health_time_constant: float = setting(
        0.3, "time constant of the smoothing of the health score before the lost detector", "s", minimum=0.0
    )
    lost_below: float = setting(
        0.5, "the pose is flagged lost when the smoothed health falls below this", minimum=0.0, maximum=1.0
    )
    found_above: float = setting(
        0.6, "a lost pose is found again when the smoothed health rises above this", minimum=0.0, maximum=1.0
    )

    def __post_init__(self) -> None:
        check_settings(self)
        if not self.lost_below <= self.found_above:
            raise ValueError(
                f"lost_below, found_above: expected lost_below <= found_above, got {self.lost_below}, "
                f"{self.found_above}"
            )


@numba.njit(cache=True)
def _agreement(measured: np.ndarray, expected: np.ndarray, range_min: float, max_range: float, tol: float) -> tuple:
    """``(agreeing, returns)``: of the beams with a return (finite, in ``[range_min, max_range)``), how many are
    within ``tol`` of the expected range."""
    agreeing = 0
    returns = 0
    for b in range(measured.shape[0]):
        z = measured[b]
        if not (math.isfinite(z) and range_min <= z < max_range):
            continue
        returns += 1
        if abs(z - expected[b]) <= tol:
            agreeing += 1
    return agreeing, returns


class ScanHealth:
    """The share of a scan's returns that agree with the map seen from a pose.

    Parameters
    ----------
    grid : OccupancyGrid
        The filter's map.
    sensor : SensorConfig
        The lidar's range limits, mount and map scale.
    tolerance_m : float
        Largest difference, lidar metres, between a measured and an expected range that still agrees.
    """

    def __init__(self, grid: OccupancyGrid, sensor: SensorConfig, tolerance_m: float) -> None:
        self._scale = sensor.lidar_scale_to_map_scale
        self._rays = ExactRangeMethod(grid, max_range=sensor.max_range / self._scale)
        self._offset = sensor.lidar_offset_x
        self._range_min = sensor.range_min
        self._max_range = sensor.max_range
        self._tolerance = float(tolerance_m)

    def __call__(self, pose: np.ndarray, ranges: np.ndarray, angles: np.ndarray) -> float:
        """Health of a scan at ``pose``.

        Parameters
        ----------
        pose : ndarray, shape (3,)
            The estimate of base_link (the particle frame), map frame, m and rad.
        ranges : ndarray, shape (B,)
            Measured ranges of the scored beams, lidar metres.
        angles : ndarray, shape (B,)
            Their angles relative to the lidar, rad.

        Returns
        -------
        float
            In ``[0, 1]``; NaN when no beam has a return (the scan says nothing).
        """
        theta = float(pose[2])
        lidar = np.array([pose[0] + self._offset * math.cos(theta), pose[1] + self._offset * math.sin(theta), theta])
        expected = self._rays.ranges(lidar, angles)[0] * self._scale
        agreeing, returns = _agreement(
            np.asarray(ranges, dtype=float), expected, self._range_min, self._max_range, self._tolerance
        )
        return agreeing / returns if returns else math.nan


class LostDetector:
    """The health score smoothed in time, with hysteresis between ``lost_below`` and ``found_above``.

    Parameters
    ----------
    config : HealthConfig

    Attributes
    ----------
    smoothed : float
        The smoothed health, NaN before the first scan with returns.
    lost : bool
    """

    def __init__(self, config: HealthConfig) -> None:
        self.config = config
        self.reset()

    def reset(self) -> None:
        """Forget the history (a new initial pose): not lost, no health yet."""
        self.smoothed = math.nan
        self.lost = False
        self._last_stamp_s: float | None = None

    def update(self, stamp_s: float, health: float) -> bool:
        """Take one scan's health at ``stamp_s`` (s) and return whether the pose is lost.

        A NaN health (a scan without returns) leaves the smoothed value and the verdict as they were. The
        smoothing weight of a scan ``dt`` after the previous one is ``1 - exp(-dt / health_time_constant)``, so the
        detector's delay is in seconds whatever the scan rate.
        """
        if math.isnan(health):
            return self.lost
        previous, self._last_stamp_s = self._last_stamp_s, stamp_s
        tau = self.config.health_time_constant
        if math.isnan(self.smoothed) or previous is None or tau == 0.0:
            self.smoothed = health
        else:
            weight = 1.0 - math.exp(-max(stamp_s - previous, 0.0) / tau)
            self.smoothed += weight * (health - self.smoothed)
        if self.lost:
            self.lost = not self.smoothed > self.config.found_above
        else:
            self.lost = self.smoothed < self.config.lost_below
        return self.lost
