"""Pure conversions between the filter's numpy values and ROS 2 message fields.

Poses are ``[x, y, yaw]`` float64 arrays (metres, radians, REP 103); the ROS side is planar (z = 0, roll = pitch
= 0). A 6x6 ROS pose covariance is row-major over ``(x, y, z, roll, pitch, yaw)``, so the filter's 3x3 covariance
over ``(x, y, yaw)`` sits at rows and columns ``(0, 1, 5)`` (``localization.geometry.PLANAR_COVARIANCE_INDICES``).
Stamps are converted through integer nanoseconds so that no float rounding can push ``nanosec`` to 1e9.

Nothing here needs a running ROS graph: only the message classes.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import numpy.typing as npt
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Pose, Quaternion, TransformStamped
from nav_msgs.msg import Odometry

from localization import geometry

NANOSECONDS_PER_SECOND = 1_000_000_000


def yaw_to_quaternion(yaw: float) -> Quaternion:
    """The Quaternion message of a rotation by ``yaw`` radians about z (see ``localization.geometry``)."""
    x, y, z, w = geometry.yaw_to_quaternion(yaw)
    return Quaternion(x=x, y=y, z=z, w=w)


def quaternion_to_yaw(quaternion: Quaternion) -> float:
    """The heading, ``[-pi, pi)`` radians, of any object with ``x``, ``y``, ``z``, ``w`` (a Quaternion message).

    See :func:`localization.geometry.quaternion_to_yaw`; raises ValueError for a non-finite or zero quaternion.
    """
    return geometry.quaternion_to_yaw(quaternion.x, quaternion.y, quaternion.z, quaternion.w)


def pose_to_msg(pose: Sequence[float] | np.ndarray) -> Pose:
    """A planar pose ``[x, y, yaw]`` (metres, radians) as a ``geometry_msgs/Pose`` at z = 0."""
    msg = Pose()
    msg.position.x, msg.position.y, msg.position.z = float(pose[0]), float(pose[1]), 0.0
    msg.orientation = yaw_to_quaternion(pose[2])
    return msg


def pose_from_msg(msg: Pose) -> np.ndarray:
    """A ``geometry_msgs/Pose`` as ``[x, y, yaw]``, shape (3,), metres and radians (z, roll and pitch dropped).

    Raises
    ------
    ValueError
        If the position or the orientation is not finite, or the quaternion is zero.
    """
    x, y = float(msg.position.x), float(msg.position.y)
    if not (math.isfinite(x) and math.isfinite(y)):
        raise ValueError(f"position is not finite: ({x}, {y})")
    return np.array([x, y, quaternion_to_yaw(msg.orientation)])


covariance_to_ros = geometry.planar_covariance_to_6x6
covariance_from_ros = geometry.planar_covariance_from_6x6


def odometry_msg(
    stamp: Time,
    frame_id: str,
    child_frame_id: str,
    pose: Sequence[float] | np.ndarray,
    covariance: npt.ArrayLike | None = None,
    twist: Sequence[float] = (0.0, 0.0, 0.0),
) -> Odometry:
    """A planar ``nav_msgs/Odometry``.

    Parameters
    ----------
    stamp : builtin_interfaces.msg.Time
    frame_id, child_frame_id : str
        The pose's frame and the frame it places (the twist is in the child frame).
    pose : array_like, shape (3,)
        ``[x, y, yaw]`` of the child frame in ``frame_id``, metres and radians.
    covariance : array_like, shape (3, 3), optional
        Over ``(x, y, yaw)``; zero when omitted.
    twist : sequence of 3 floats, optional
        ``(vx, vy, omega)`` in the child frame: m/s, m/s, rad/s (its covariance is left zero).

    Returns
    -------
    nav_msgs.msg.Odometry
    """
    msg = Odometry()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.child_frame_id = child_frame_id
    msg.pose.pose = pose_to_msg(pose)
    if covariance is not None:
        msg.pose.covariance = covariance_to_ros(covariance)
    velocity = msg.twist.twist
    velocity.linear.x, velocity.linear.y, velocity.angular.z = (float(v) for v in twist)
    return msg


def transform_stamped(
    pose: Sequence[float] | np.ndarray, stamp: Time, parent_frame: str, child_frame: str
) -> TransformStamped:
    """The transform placing ``child_frame`` at ``pose`` in ``parent_frame``.

    Parameters
    ----------
    pose : array_like, shape (3,)
        ``[x, y, yaw]`` of the child frame's origin and heading in the parent frame, metres and radians.
    stamp : builtin_interfaces.msg.Time
    parent_frame, child_frame : str

    Returns
    -------
    geometry_msgs.msg.TransformStamped
    """
    msg = TransformStamped()
    msg.header.stamp = stamp
    msg.header.frame_id = parent_frame
    msg.child_frame_id = child_frame
    msg.transform.translation.x, msg.transform.translation.y = float(pose[0]), float(pose[1])
    msg.transform.rotation = yaw_to_quaternion(pose[2])
    return msg


def stamp_to_nanoseconds(stamp: Time) -> int:
    """A ``builtin_interfaces/Time`` as integer nanoseconds."""
    return int(stamp.sec) * NANOSECONDS_PER_SECOND + int(stamp.nanosec)


def stamp_to_seconds(stamp: Time) -> float:
    """A ``builtin_interfaces/Time`` as float seconds (sub-microsecond resolution at present-day epochs)."""
    return int(stamp.sec) + int(stamp.nanosec) * 1e-9


def nanoseconds_to_stamp(nanoseconds: int) -> Time:
    """Integer nanoseconds as a ``builtin_interfaces/Time`` (``0 <= nanosec < 1e9``)."""
    sec, nanosec = divmod(int(nanoseconds), NANOSECONDS_PER_SECOND)
    return Time(sec=sec, nanosec=nanosec)


def seconds_to_stamp(seconds: float) -> Time:
    """Float seconds as a ``builtin_interfaces/Time``, rounded to the nearest nanosecond."""
    return nanoseconds_to_stamp(round(float(seconds) * NANOSECONDS_PER_SECOND))


def offset_stamp(stamp: Time, seconds: float) -> Time:
    """``stamp`` moved by ``seconds`` (may be negative), exactly in integer nanoseconds."""
    return nanoseconds_to_stamp(stamp_to_nanoseconds(stamp) + round(float(seconds) * NANOSECONDS_PER_SECOND))
