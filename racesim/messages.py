"""What the simulator emits: sensor messages shaped like their ROS counterparts, and ground truth on the side.

Times are simulated seconds on the simulator's one clock; sensor stamps are whole nanoseconds (:func:`ros_stamp`),
as a ROS time carries them. Poses are float64 ``[x, y, theta]`` (metres, radians).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def ros_stamp(seconds):
    """``seconds`` rounded to whole nanoseconds, so that a stamp survives a ROS message or a bag unchanged."""
    return round(seconds * 1e9) / 1e9


@dataclass(frozen=True, eq=False)
class LaserScan:
    """One lidar sweep, as ``sensor_msgs/LaserScan`` (REP 117: +inf where no echo came back within range).

    Attributes
    ----------
    stamp : float
        Time of the first beam, s.
    angle_min, angle_increment : float
        Angle of the first beam and between beams, relative to the laser frame, rad.
    time_increment : float
        Time between beams, s (0 when the sweep is taken as instantaneous).
    range_min, range_max : float
        Valid range interval, m.
    ranges : ndarray of float32, shape (num_beams,)
        Measured ranges, m; ``inf`` for no return.
    """

    stamp: float
    angle_min: float
    angle_increment: float
    time_increment: float
    range_min: float
    range_max: float
    ranges: np.ndarray

    @property
    def angles(self):
        """Beam angles ``(num_beams,)`` relative to the laser frame, rad."""
        return self.angle_min + self.angle_increment * np.arange(self.ranges.size)


@dataclass(frozen=True, eq=False)
class Odometry:
    """A VESC odometry message, as ``nav_msgs/Odometry`` from ``vesc_to_odom``.

    Attributes
    ----------
    stamp : float
        s.
    vx, vy, omega : float
        Twist in base_link: m/s, m/s (always 0 for a car), rad/s.
    pose : ndarray, shape (3,)
        The VESC's dead-reckoned pose of base_link in the odom frame.
    """

    stamp: float
    vx: float
    vy: float
    omega: float
    pose: np.ndarray


@dataclass(frozen=True, eq=False)
class GroundTruth:
    """The true state of base_link, never inside a sensor message.

    Attributes
    ----------
    stamp : float
        s.
    pose : ndarray, shape (3,)
        In the map frame.
    velocity : ndarray, shape (3,)
        ``[vx, vy, omega]`` in base_link: m/s, m/s (lateral slip), rad/s.
    """

    stamp: float
    pose: np.ndarray
    velocity: np.ndarray


@dataclass(frozen=True)
class Collision:
    """The car touched a wall or an obstacle.

    Attributes
    ----------
    stamp : float
        s.
    position : tuple of float
        World point of first contact, m.
    other : str
        ``"wall"`` or the obstacle's name.
    speed : float
        Car speed at contact, m/s.
    """

    stamp: float
    position: tuple
    other: str
    speed: float
