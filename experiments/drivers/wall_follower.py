"""The RSS lab 3 wall follower: a line fitted to one side of the scan, PD control on distance and angle.

The beams between ``window[0]`` and ``window[1]`` (laser frame; negative angles are the right side) that return
within ``max_fit_range`` become points; a least-squares line ``y = m x + c`` through them gives the wall's distance
``|c| / sqrt(1 + m^2)`` and its angle ``atan(m)`` relative to the car. The steering is

    delta = -side * (kp * (distance - desired) + kd * d(distance)/dt) + kp_angle * wall_angle

with ``side`` +1 for the right wall and -1 for the left, so that a car too far from its wall steers towards it
(negative steering is to the right) and a car at an angle to the wall turns parallel to it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

MIN_FIT_POINTS = 5


@dataclass(frozen=True)
class WallFollowerSettings:
    """Settings of the wall follower.

    Attributes
    ----------
    side : str
        ``"right"`` or ``"left"``.
    distance : float
        Desired distance from the wall, m.
    speed : float
        m/s.
    kp, kd : float
        Gains on the distance error (rad/m) and on its rate (rad s/m).
    kp_angle : float
        Gain on the wall's angle relative to the car (rad/rad).
    window : tuple of 2 float
        Beam angles (laser frame, rad) whose returns are fitted, on the chosen side.
    max_fit_range : float
        Returns farther than this are ignored, m.
    """

    side: str = "right"
    distance: float = 0.8
    speed: float = 2.0
    kp: float = 1.2
    kd: float = 0.15
    kp_angle: float = 1.0
    window: tuple = (math.radians(-110.0), math.radians(-20.0))
    max_fit_range: float = 4.0

    @classmethod
    def from_table(cls, reader, base_dir):
        side = reader.string("side", cls.side, choices=("right", "left"))
        default_window = cls.window if side == "right" else (-cls.window[1], -cls.window[0])
        window = reader.numbers("window_deg", 2, tuple(math.degrees(a) for a in default_window))
        if not window[0] < window[1]:
            reader.fail("window_deg", "two increasing angles [from, to] in degrees", list(window))
        return cls(
            side=side,
            distance=reader.number("distance_m", cls.distance, positive=True),
            speed=reader.number("speed_mps", cls.speed, positive=True),
            kp=reader.number("kp", cls.kp),
            kd=reader.number("kd", cls.kd),
            kp_angle=reader.number("kp_angle", cls.kp_angle),
            window=tuple(math.radians(a) for a in window),
            max_fit_range=reader.number("max_fit_range_m", cls.max_fit_range, positive=True),
        )


def fit_wall(ranges, angles, window, max_range):
    """Distance (m) and angle (rad) of the line through the returns in ``window``, or None if too few.

    Parameters
    ----------
    ranges, angles : ndarray, shape (B,)
        One scan, metres and radians (laser frame).
    window : tuple of 2 float
    max_range : float
    """
    keep = (angles >= window[0]) & (angles <= window[1]) & np.isfinite(ranges) & (ranges > 0) & (ranges < max_range)
    if np.count_nonzero(keep) < MIN_FIT_POINTS:
        return None
    x = ranges[keep] * np.cos(angles[keep])
    y = ranges[keep] * np.sin(angles[keep])
    design = np.column_stack([x, np.ones_like(x)])
    (slope, intercept), *_ = np.linalg.lstsq(design, y, rcond=None)
    return abs(intercept) / math.hypot(1.0, slope), math.atan(slope)


class WallFollower:
    """Wall following on the lidar scan (the pose is not used).

    Parameters
    ----------
    settings : WallFollowerSettings
    car : racesim.car.CarParams
    """

    uses_scan = True

    def __init__(self, settings, car):
        self.settings = settings
        self.max_steering = car.max_steering
        self._side = 1.0 if settings.side == "right" else -1.0
        self._last = None  # (time, distance)

    def command(self, time, pose, scan):
        """``(speed, steering)`` from the latest scan (a LaserScan, or None before the first: straight ahead)."""
        s = self.settings
        if scan is None:
            return s.speed, 0.0
        wall = fit_wall(np.asarray(scan.ranges, dtype=float), scan.angles, s.window, s.max_fit_range)
        if wall is None:
            return s.speed, 0.0
        distance, angle = wall
        rate = 0.0
        if self._last is not None and time > self._last[0]:
            rate = (distance - self._last[1]) / (time - self._last[0])
        self._last = (time, distance)
        steering = -self._side * (s.kp * (distance - s.distance) + s.kd * rate) + s.kp_angle * angle
        return s.speed, min(max(steering, -self.max_steering), self.max_steering)
