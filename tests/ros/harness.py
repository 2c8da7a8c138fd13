"""The test side of the ROS graph: a node that feeds the particle filter node and records what it says.

Everything goes through real DDS on loopback. Waiting is by condition with a generous wall-clock deadline (a
fail-safe against hanging, never a timing assertion).
"""

from __future__ import annotations

import math
import time

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import Pose, PoseArray, PoseWithCovarianceStamped
from nav_msgs.msg import OccupancyGrid as OccupancyGridMsg
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import Log
from rclpy.qos import qos_profile_sensor_data
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import LaserScan
from std_msgs.msg import Float32

from localization.ros.bench.synthetic_car import timeline
from localization.ros.conversions import (
    covariance_to_ros,
    odometry_msg,
    pose_from_msg,
    pose_to_msg,
    seconds_to_stamp,
    stamp_to_seconds,
)
from localization.ros.map_messages import grid_to_msg
from localization.ros.node import MAP_QOS, ParticleFilterNode
from localization.ros.scan_messages import scan_to_msg

T0 = 1000.0  # epoch of the synthetic runs' stamps, s
FAST = {
    "map_yaml": "basement_loop",
    "range_method": "ray_marching",
    "num_particles": 200,
    "seed": 3,
    "lidar_offset_x": 0.275,
}
"""Node parameters of a filter that starts fast on the project's own map (no lookup table to build)."""
RVIZ_COVARIANCE = np.diag([0.25, 0.25, 0.0685])  # what RViz's "2D Pose Estimate" sends
DEADLINE_S = 20.0


class Harness:
    """Publishes /scan, /odom, /initialpose, /map and /clock; records /pf/*, /diagnostics and /rosout lines.

    Parameters
    ----------
    context : rclpy.context.Context
    executor : rclpy.executors.Executor
        Spun by :meth:`spin_until`; the filter node under test is added to it too.
    """

    def __init__(self, context, executor):
        self.context, self.executor = context, executor
        self.node = node = rclpy.create_node("pf_test_harness", context=context)
        executor.add_node(node)
        self.scan_pub = node.create_publisher(LaserScan, "/scan", qos_profile_sensor_data)
        self.odom_pub = node.create_publisher(Odometry, "/odom", 50)
        self.initialpose_pub = node.create_publisher(PoseWithCovarianceStamped, "/initialpose", 10)
        self.map_pub = node.create_publisher(OccupancyGridMsg, "/map", MAP_QOS)
        self.clock_pub = node.create_publisher(Clock, "/clock", 10)
        self.poses, self.convergence, self.health, self.particles, self.logs = [], [], [], [], []
        self.diagnostics = []
        node.create_subscription(Odometry, "/pf/pose/odom", self.poses.append, 1000)
        node.create_subscription(Float32, "/pf/convergence", self.convergence.append, 1000)
        node.create_subscription(Float32, "/pf/health", self.health.append, 1000)
        node.create_subscription(DiagnosticArray, "/diagnostics", self.diagnostics.append, 1000)
        node.create_subscription(PoseArray, "/pf/particles", self.particles.append, 10)
        node.create_subscription(Log, "/rosout", self.logs.append, 1000)

    # --- the node under test ----------------------------------------------------------------------------------

    def start_filter(self, **parameters):
        """Build a ParticleFilterNode with these parameters on the shared executor; wait until it is connected."""
        pf = ParticleFilterNode(parameters=parameters, context=self.context)
        self.executor.add_node(pf)
        publishers = (self.scan_pub, self.odom_pub, self.initialpose_pub)
        assert self.spin_until(lambda: all(p.get_subscription_count() > 0 for p in publishers)), "no discovery"
        assert self.spin_until(lambda: self.node.count_publishers("/pf/pose/odom") > 0)
        return pf

    # --- waiting ----------------------------------------------------------------------------------------------

    def spin_until(self, predicate, timeout_s=DEADLINE_S):
        """Spin the executor until ``predicate()`` holds; False if the deadline passes first."""
        deadline = time.monotonic() + timeout_s
        while not predicate():
            if time.monotonic() > deadline:
                return False
            self.executor.spin_once(timeout_sec=0.01)
        return True

    def spin_for(self, count=20):
        """Serve whatever is pending: ``count`` rounds of the executor (for checking that nothing happens)."""
        for _ in range(count):
            self.executor.spin_once(timeout_sec=0.005)

    def statuses(self, hardware_id="particle_filter"):
        """Every DiagnosticStatus received so far about ``hardware_id``, in order of arrival."""
        return [s for array in self.diagnostics for s in array.status if s.hardware_id == hardware_id]

    def warnings(self, node_name="particle_filter", level=Log.WARN):
        """Text of every line at ``level`` or above that the named node has logged so far."""
        return [log.msg for log in self.logs if log.name == node_name and log.level >= level]

    def wait_for_warning(self, text, node_name="particle_filter", level=Log.WARN, timeout_s=DEADLINE_S):
        """Spin until the node has logged a line at ``level`` or above containing ``text``; whether it did."""
        return self.spin_until(lambda: any(text in w for w in self.warnings(node_name, level)), timeout_s)

    # --- inputs -----------------------------------------------------------------------------------------------

    def publish_map(self, grid, frame_id="map"):
        self.map_pub.publish(grid_to_msg(grid, seconds_to_stamp(T0), frame_id))

    def publish_scan(self, ranges, t, car):
        """A scan of ``ranges`` stamped ``t`` (s) with ``car``'s beam geometry."""
        msg = scan_to_msg(ranges, car.angle_min, car.angle_increment, seconds_to_stamp(t))
        self.scan_pub.publish(msg)
        return msg

    def publish_odometry(self, t, twist, pose=(0.0, 0.0, 0.0)):
        msg = odometry_msg(seconds_to_stamp(t), "odom", "base_link", pose, twist=twist)
        self.odom_pub.publish(msg)
        return msg

    def publish_initial_pose(self, pose, covariance=RVIZ_COVARIANCE, frame_id="map"):
        msg = PoseWithCovarianceStamped()
        msg.header.frame_id = frame_id
        msg.pose.pose = pose_to_msg(pose)
        msg.pose.covariance = covariance_to_ros(covariance)
        self.initialpose_pub.publish(msg)
        return msg

    def initialize(self, pf, pose, covariance=RVIZ_COVARIANCE):
        """Send /initialpose to the filter node ``pf`` and wait until it has been applied."""
        particles_before = pf.particle_filter.particles
        self.publish_initial_pose(pose, covariance)
        assert self.spin_until(
            lambda: pf.initialized and not np.array_equal(pf.particle_filter.particles, particles_before)
        ), "/initialpose was not applied"

    def scan_and_wait(self, ranges, t, car):
        """Publish a scan and wait for the pose it produces; returns that pose message."""
        before = len(self.poses)
        self.publish_scan(ranges, t, car)
        assert self.spin_until(lambda: len(self.poses) > before), f"no pose for the scan at {t:.3f} s"
        return self.poses[-1]

    def drive(self, car, duration, t0=T0):
        """Run ``car`` for ``duration`` s: odometry at 50 Hz, scans at 40 Hz, waiting for the pose of each scan.

        Returns
        -------
        truth, estimates : ndarray, shape (K, 3)
            The true pose at each scan and the estimate published for it.
        """
        truth, estimates = [], []
        for t, kind in timeline(duration):
            if kind == "odometry":
                self.publish_odometry(t0 + t, car.twist, car.odometry_pose(t))
                continue
            msg = self.scan_and_wait(car.scan(t), t0 + t, car)
            assert math.isclose(stamp_to_seconds(msg.header.stamp), t0 + t, abs_tol=1e-6)
            truth.append(car.pose(t))
            estimates.append(pose_from_msg(msg.pose.pose))
        return np.array(truth), np.array(estimates)


def all_finite(msg):
    """Whether every number of a /pf/pose/odom message is finite."""
    p = msg.pose.pose
    numbers = [p.position.x, p.position.y, p.position.z, p.orientation.x, p.orientation.y, p.orientation.z]
    numbers += [p.orientation.w, *msg.pose.covariance, *msg.twist.covariance]
    t = msg.twist.twist
    numbers += [t.linear.x, t.linear.y, t.linear.z, t.angular.x, t.angular.y, t.angular.z]
    return all(math.isfinite(v) for v in numbers)


def transform_to_pose(transform):
    """A TransformStamped as the ``[x, y, yaw]`` pose of its child frame in its parent frame."""
    pose = Pose()
    pose.position.x, pose.position.y = transform.transform.translation.x, transform.transform.translation.y
    pose.orientation = transform.transform.rotation
    return pose_from_msg(pose)
