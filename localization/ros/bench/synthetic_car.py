"""A synthetic car for exercising the node: a known true path, its VESC twists and ray-cast Hokuyo scans.

The car drives from ``start`` at a constant body-frame twist (``speed`` m/s forward, ``yaw_rate`` rad/s), so its
true pose at time ``t`` after the start is ``start (+) integrate_twist(speed, 0, yaw_rate, t)`` exactly. Scans are
ray-cast with the ``exact`` range method from the lidar's pose ``lidar_offset_x`` ahead of base_link, over the
UST-10LX's 1081 beams and 270 degrees, with Gaussian range noise from an explicit generator; a beam with no
return within ``max_range`` reads +inf (REP 117). The odometry pose is the dead reckoning a VESC would report:
the true pose relative to the start (the odom frame sits at ``start`` in the map).

The car that ``python -m localization.ros.bench`` plays, and that the ROS tests drive; numpy only.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, cast

import numpy as np
import numpy.typing as npt

from localization.geometry import compose, integrate_twist, relative
from localization.raycast import range_method

if TYPE_CHECKING:
    from localization.map import OccupancyGrid

HOKUYO_BEAMS = 1081
HOKUYO_FIELD_OF_VIEW_RAD = math.radians(270.0)
HOKUYO_MAX_RANGE_M = 10.0


class SyntheticCar:
    """A car on a constant-twist path through a map, with its sensor readings.

    Parameters
    ----------
    grid : OccupancyGrid
        The world.
    start : array_like, shape (3,)
        True pose ``[x, y, yaw]`` at time 0, metres and radians.
    speed : float
        Forward speed, m/s.
    yaw_rate : float, optional
        rad/s.
    lidar_offset_x : float, optional
        Lidar ahead of base_link, m.
    range_noise_std : float, optional
        Standard deviation of the Gaussian noise added to each range, m.
    rng : numpy.random.Generator, optional
        Source of the range noise; required when ``range_noise_std > 0``.

    Attributes
    ----------
    angles : ndarray, shape (1081,)
        Beam angles in the laser frame, radians, increasing from ``angle_min``.
    angle_min, angle_increment : float
        radians.
    """

    def __init__(
        self,
        grid: OccupancyGrid,
        start: npt.ArrayLike,
        speed: float,
        yaw_rate: float = 0.0,
        lidar_offset_x: float = 0.275,
        range_noise_std: float = 0.01,
        rng: np.random.Generator | None = None,
    ) -> None:
        if range_noise_std > 0 and rng is None:
            raise ValueError("range noise needs an explicit numpy Generator (rng)")
        self.grid = grid
        self.start = np.asarray(start, dtype=float)
        self.speed, self.yaw_rate = float(speed), float(yaw_rate)
        self.lidar_offset_x = float(lidar_offset_x)
        self.range_noise_std = float(range_noise_std)
        self.rng = rng
        self.angle_min = -HOKUYO_FIELD_OF_VIEW_RAD / 2
        self.angle_increment = HOKUYO_FIELD_OF_VIEW_RAD / (HOKUYO_BEAMS - 1)
        self.angles = self.angle_min + self.angle_increment * np.arange(HOKUYO_BEAMS)
        self._caster = range_method(grid, "exact", max_range=HOKUYO_MAX_RANGE_M)

    @property
    def twist(self) -> tuple[float, float, float]:
        """The body-frame twist ``(vx, vy, omega)``: m/s, m/s, rad/s."""
        return (self.speed, 0.0, self.yaw_rate)

    def pose(self, t: float) -> np.ndarray:
        """True base_link pose ``[x, y, yaw]`` in the map at ``t`` seconds after the start."""
        return compose(self.start, integrate_twist(self.speed, 0.0, self.yaw_rate, float(t)))

    def odometry_pose(self, t: float) -> np.ndarray:
        """The VESC's dead-reckoned pose ``[x, y, yaw]`` in the odom frame (the start) at ``t``."""
        return relative(self.start, self.pose(t))

    def scan(self, t: float) -> np.ndarray:
        """The ranges ``(1081,)`` float32 of the scan at ``t``, metres; +inf where nothing is within range."""
        lidar = compose(self.pose(t), [self.lidar_offset_x, 0.0, 0.0])
        ranges = self._caster.ranges(lidar, self.angles)[0]
        no_return = ranges >= HOKUYO_MAX_RANGE_M
        if self.range_noise_std > 0:
            rng = cast(np.random.Generator, self.rng)  # required with noise, checked in __init__
            ranges = ranges + rng.normal(0.0, self.range_noise_std, ranges.size)
        return np.where(no_return, np.inf, np.maximum(ranges, 0.0)).astype(np.float32)

    def check_path(self, duration: float, step: float = 0.05) -> None:
        """Raise ValueError unless base_link stays on free cells for ``duration`` seconds (sampled every ``step``)."""
        times = np.arange(0.0, duration + step, step)
        poses = np.array([self.pose(t) for t in times])
        free = self.grid.is_free(poses[:, :2])
        if not np.all(free):
            t = times[np.argmin(free)]
            raise ValueError(f"the path leaves free space at t = {t:.2f} s, pose {poses[np.argmin(free)]}")


def timeline(duration: float, scan_hz: float = 40.0, odometry_hz: float = 50.0) -> list[tuple[float, str]]:
    """Sensor events of a run, in time order.

    Parameters
    ----------
    duration : float
        Seconds.
    scan_hz, odometry_hz : float
        Rates of the lidar and of the VESC odometry.

    Returns
    -------
    list of (float, str)
        ``(t, "odometry" or "scan")``, odometry first at equal times (as the filter wants motion before the
        scan that follows it).
    """
    odometry = [(k / odometry_hz, "odometry") for k in range(int(duration * odometry_hz) + 1)]
    scans = [(k / scan_hz, "scan") for k in range(1, int(duration * scan_hz) + 1)]
    return sorted(odometry + scans, key=lambda event: (event[0], event[1] != "odometry"))
