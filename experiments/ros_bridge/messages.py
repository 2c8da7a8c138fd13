"""The simulator's values as the rclpy messages the car's drivers (and RViz) publish.

Stamps are simulated time. The simulator rounds sensor stamps to whole nanoseconds (:func:`racesim.messages.
ros_stamp`), and every stamp here goes through that rounding, so that a scan and the ground truth of the same
physics step carry the same ``builtin_interfaces/Time``, bit for bit.
"""

from __future__ import annotations

import numpy as np
from geometry_msgs.msg import PoseWithCovarianceStamped
from rosgraph_msgs.msg import Clock

from localization.ros.conversions import covariance_to_ros, odometry_msg, pose_to_msg, seconds_to_stamp
from localization.ros.scan_messages import scan_to_msg
from racesim.messages import ros_stamp


def sim_stamp(seconds):
    """Simulated seconds as a ``builtin_interfaces/Time``, rounded as the simulator rounds its sensor stamps."""
    return seconds_to_stamp(ros_stamp(seconds))


def clock_msg(seconds):
    """A ``rosgraph_msgs/Clock`` at ``seconds`` of simulated time."""
    return Clock(clock=sim_stamp(seconds))


def scan_msg(scan, frame_id, scan_time):
    """A racesim LaserScan as ``sensor_msgs/LaserScan``: float32 angles and ranges as the lidar gave them.

    Parameters
    ----------
    scan : racesim.messages.LaserScan
    frame_id : str
    scan_time : float
        Time between scans, s.
    """
    msg = scan_to_msg(
        scan.ranges,
        scan.angle_min,
        scan.angle_increment,
        sim_stamp(scan.stamp),
        frame_id=frame_id,
        range_min=scan.range_min,
        range_max=scan.range_max,
    )
    msg.time_increment = float(scan.time_increment)
    msg.scan_time = float(scan_time)
    return msg


def vesc_odometry_msg(odometry, odom_frame, base_frame):
    """A racesim VESC Odometry as ``nav_msgs/Odometry``: the dead-reckoned pose in ``odom_frame`` and the twist."""
    twist = (odometry.vx, odometry.vy, odometry.omega)
    return odometry_msg(sim_stamp(odometry.stamp), odom_frame, base_frame, odometry.pose, twist=twist)


def ground_truth_msg(truth, map_frame, base_frame):
    """A racesim GroundTruth as ``nav_msgs/Odometry``: the true pose in ``map_frame`` and body-frame velocity."""
    return odometry_msg(sim_stamp(truth.stamp), map_frame, base_frame, truth.pose, twist=truth.velocity)


def initial_pose_msg(seconds, frame_id, pose, std):
    """A ``geometry_msgs/PoseWithCovarianceStamped`` as RViz's "2D Pose Estimate" sends it.

    Parameters
    ----------
    seconds : float
        Simulated time of the stamp.
    frame_id : str
    pose : array_like, shape (3,)
        ``[x, y, yaw]``, m and rad.
    std : array_like, shape (3,)
        Standard deviations in x, y and yaw (m, m, rad), on the covariance's diagonal.
    """
    msg = PoseWithCovarianceStamped()
    msg.header.stamp = sim_stamp(seconds)
    msg.header.frame_id = frame_id
    msg.pose.pose = pose_to_msg(pose)
    msg.pose.covariance = covariance_to_ros(np.diag(np.asarray(std, dtype=float) ** 2))
    return msg
