"""``sensor_msgs/LaserScan`` to the filter's ``(ranges, angles)`` arrays, checked, and back.

Beam ``i`` of a scan points at ``angle_min + i * angle_increment`` in the laser frame; a well-formed scan has
``round((angle_max - angle_min) / angle_increment) + 1`` ranges. Drivers disagree by one on whether
``angle_max`` is the last beam or one past it, so a count off by one is accepted; anything else means the ranges
and the angles disagree and the scan is refused. A negative ``angle_increment`` (a lidar mounted upside down)
is turned into increasing angles by reversing the scan.

Ranges stay as they are: NaN, infinite and negative values are the sensor model's business (its
``invalid_ranges`` setting), and :func:`scan_arrays` only counts the suspicious ones (NaN, and finite negative
values: REP 117 uses +inf for "no return" and -inf for "too close", which are not faults).
"""

from __future__ import annotations

import array
import math
from dataclasses import dataclass

import numpy as np
from sensor_msgs.msg import LaserScan


class ScanError(ValueError):
    """A scan whose geometry cannot be used; the message says what is wrong with it."""


@dataclass(frozen=True, eq=False)
class Scan:
    """A checked scan.

    Attributes
    ----------
    ranges : ndarray of float64, shape (M,)
        Metres, in increasing angle order, as the sensor sent them (NaN and inf included).
    angles : ndarray of float64, shape (M,)
        Increasing beam angles in the laser frame, radians.
    suspicious : int
        How many ranges are NaN or finite and negative.
    """

    ranges: np.ndarray
    angles: np.ndarray
    suspicious: int


def scan_arrays(msg):
    """Check a scan message and return its ranges and beam angles.

    Parameters
    ----------
    msg : sensor_msgs.msg.LaserScan

    Returns
    -------
    Scan

    Raises
    ------
    ScanError
        If the angles are not finite, ``angle_increment`` is zero, fewer than two ranges came, or the number of
        ranges does not match the angles.
    """
    angle_min, angle_max, increment = float(msg.angle_min), float(msg.angle_max), float(msg.angle_increment)
    if not all(math.isfinite(v) for v in (angle_min, angle_max, increment)):
        raise ScanError(
            f"scan angles are not finite (angle_min={angle_min}, angle_max={angle_max}, angle_increment={increment})"
        )
    if increment == 0.0:
        raise ScanError("scan angle_increment is 0: the beams' angles are unknown")
    count = len(msg.ranges)
    if count < 2:
        raise ScanError(f"scan has {count} range(s); at least 2 are needed")
    expected = round((angle_max - angle_min) / increment) + 1
    if abs(count - expected) > 1:
        raise ScanError(
            f"scan has {count} ranges but its angles (angle_min={angle_min:.6f}, angle_max={angle_max:.6f}, "
            f"angle_increment={increment:.6g}) describe {expected} beams"
        )
    ranges = np.asarray(msg.ranges, dtype=np.float64)
    angles = angle_min + increment * np.arange(count)
    if increment < 0.0:
        ranges, angles = ranges[::-1].copy(), angles[::-1].copy()
    suspicious = int(np.count_nonzero(np.isnan(ranges) | (np.isfinite(ranges) & (ranges < 0.0))))
    return Scan(ranges, angles, suspicious)


def scan_to_msg(ranges, angle_min, angle_increment, stamp, frame_id="laser", range_min=0.02, range_max=10.0):
    """Ranges as a scan message.

    Parameters
    ----------
    ranges : array_like, shape (M,)
        Metres.
    angle_min, angle_increment : float
        First beam's angle and the step between beams, radians.
    stamp : builtin_interfaces.msg.Time
    frame_id : str
    range_min, range_max : float
        The sensor's valid range interval, metres.

    Returns
    -------
    sensor_msgs.msg.LaserScan
        With ``angle_max = angle_min + (M - 1) * angle_increment``.
    """
    ranges = np.asarray(ranges, dtype=np.float32)
    msg = LaserScan()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.angle_min = float(angle_min)
    msg.angle_increment = float(angle_increment)
    msg.angle_max = float(angle_min + (ranges.size - 1) * angle_increment)
    msg.range_min, msg.range_max = float(range_min), float(range_max)
    msg.ranges = array.array("f", ranges.tobytes())
    return msg
