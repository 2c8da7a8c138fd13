"""The filter's ranges as a ``sensor_msgs/LaserScan``, for the test harness and the latency benchmark.

The other direction, a scan message's beam angles, is :func:`localization.scan_geometry.scan_angles`, shared with
the bag replay; its ranges go to the pipeline as they are.
"""

from __future__ import annotations

import array
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt
from sensor_msgs.msg import LaserScan

if TYPE_CHECKING:
    from builtin_interfaces.msg import Time


def scan_to_msg(
    ranges: npt.ArrayLike,
    angle_min: float,
    angle_increment: float,
    stamp: Time,
    frame_id: str = "laser",
    range_min: float = 0.02,
    range_max: float = 10.0,
) -> LaserScan:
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
