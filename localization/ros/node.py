"""The ``particle_filter`` node: a thin ROS 2 adapter around :class:`~localization.particle_filter.ParticleFilter`.

Topics (the inputs' names are parameters; remap the outputs with ``--ros-args -r``):

- ``scan_topic`` (sensor_msgs/LaserScan, sensor-data QoS): each scan weights and resamples the particles.
- ``odom_topic`` (nav_msgs/Odometry): its twist, integrated between message stamps, moves them; its pose is
  odom -> base for ``publish_tf: odom``.
- ``/initialpose`` (geometry_msgs/PoseWithCovarianceStamped, RViz's "2D Pose Estimate"): reinitialises around
  the pose with the message's x, y, yaw covariance.
- ``map_topic`` (nav_msgs/OccupancyGrid, transient local): the map, unless ``map_yaml`` is set.
- ``/pf/pose/odom`` (nav_msgs/Odometry): the estimate in ``map_frame`` with child ``particle_filter_frame``, the
  filter's covariance in x, y and yaw, and the latest odometry twist (its covariance left 0).
- ``/pf/particles`` (geometry_msgs/PoseArray): every ``particle_decimation``-th particle, built only while
  someone subscribes.
- ``/pf/convergence`` (std_msgs/Float32): percentage of particles within ``convergence_radius`` of their mean.
- ``/tf``: map -> particle_filter_frame, or map -> odom_frame (``publish_tf``; see
  :mod:`localization.ros.tf_broadcast`).

Before a map is in, scans, odometry and initial poses are ignored with a throttled warning. Once the map is in,
the filter starts at ``initial_pose`` if ``set_initial_pose`` is on, else over the whole free space if
``global_localization`` is on, else it waits: scans are ignored (with a throttled warning) until the first
/initialpose. Odometry is integrated from the start, so that the first motion update after initialisation covers
only the time since the previous message.

Every input is checked. A scan whose ranges and angles disagree or whose ``angle_increment`` is 0 or not
finite, a repeated scan stamp, a non-finite twist or odometry stamp, a non-finite pose on /initialpose and a map
that cannot be used each give a throttled warning and are dropped; a scan stamped backwards or after a gap, an
odometry stamp going backwards (integration restarts) or jumping (integrated over ``max_odometry_dt`` only) and a
non-finite /initialpose covariance (the default spread is used) give a warning and are used. The node keeps
running and never publishes a non-finite number.

Message stamps are used throughout, so ``use_sim_time`` needs nothing more than /clock, which only the node's own
clock follows; a message stamped 0 gets the node's clock time instead. Before each scan update the particles are
moved to the scan's stamp with the latest odometry twist (:meth:`TwistIntegrator.advance`), so an odometry
message that arrives after the scan it precedes costs nothing.
"""

from __future__ import annotations

import numba
import numpy as np
from geometry_msgs.msg import PoseArray, PoseWithCovarianceStamped
from nav_msgs.msg import OccupancyGrid as OccupancyGridMsg
from nav_msgs.msg import Odometry
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import LaserScan
from std_msgs.msg import Float32

from localization.geometry import compose, inverse
from localization.map import MapNotFoundError, load_map
from localization.odometry import TwistIntegrator
from localization.particle_filter import ParticleFilter
from localization.ros.conversions import (
    covariance_from_ros,
    odometry_msg,
    offset_stamp,
    pose_from_msg,
    pose_to_msg,
    stamp_to_nanoseconds,
    stamp_to_seconds,
    transform_stamped,
)
from localization.ros.lifecycle import ParameterizedNode, run_node
from localization.ros.map_messages import grid_from_msg
from localization.ros.parameters import ParameterError, declare_and_read, parameter_overrides
from localization.ros.scan_messages import ScanError, scan_arrays
from localization.ros.tf_broadcast import TransformSender

NODE_NAME = "particle_filter"
WARNING_PERIOD_S = 5.0
SCAN_GAP_WARNING_S = 1.0
ODOMETRY_QOS_DEPTH = 50
MAP_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)


class ParticleFilterNode(ParameterizedNode):
    """Monte Carlo Localization as a ROS 2 node.

    Parameters
    ----------
    node_name : str, optional
        ``particle_filter``, the key of the lab's params files.
    parameters : mapping, optional
        Parameter values by name, converted by :func:`~localization.ros.parameters.parameter_overrides` (for
        building the node in-process, e.g. ``ParticleFilterNode(parameters={"num_particles": 100})``).
    **node_kwargs
        Passed to ``rclpy.node.Node`` (``context``, ``namespace``, ``parameter_overrides``, ``cli_args``, ...).

    Raises
    ------
    ParameterError
        For an unknown parameter, an ill-typed or out-of-range value, or a ``map_yaml`` that cannot be loaded.

    Attributes
    ----------
    settings : NodeSettings
        The parameters as read at start-up.
    particle_filter : ParticleFilter or None
        The filter, built when the map is in.
    latest_transform : geometry_msgs.msg.TransformStamped or None
        The last transform sent to /tf (kept even when no TF backend is installed).
    """

    to_overrides = staticmethod(parameter_overrides)

    def __init__(self, node_name=NODE_NAME, **kwargs):
        super().__init__(node_name, **kwargs)

    def _start(self):
        self._log = self.get_logger()
        self.settings = settings = declare_and_read(self)
        self.particle_filter = None
        self.latest_transform = None
        self._initialized = False
        self._twists = TwistIntegrator(max_dt=settings.max_odometry_dt)
        self._odom_pose = None
        self._last_twist = (0.0, 0.0, 0.0)
        self._last_scan_ns = None

        self._pose_pub = self.create_publisher(Odometry, "/pf/pose/odom", 10)
        self._particles_pub = self.create_publisher(PoseArray, "/pf/particles", 1)
        self._convergence_pub = self.create_publisher(Float32, "/pf/convergence", 10)
        self._tf = TransformSender(self) if settings.publish_tf != "none" else None
        if self._tf is not None and self._tf.backend == "unavailable":
            self._log.warning(
                f"publish_tf is {settings.publish_tf!r} but neither tf2_ros nor tf2_msgs is importable: no "
                "transform is broadcast (install the ROS package tf2_ros)"
            )
        # Odometry first: when both are waiting, the executor serves subscriptions in creation order, and the
        # motion update belongs before the scan that follows it.
        self.create_subscription(Odometry, settings.odom_topic, self._on_odometry, ODOMETRY_QOS_DEPTH)
        self.create_subscription(LaserScan, settings.scan_topic, self._on_scan, qos_profile_sensor_data)
        self.create_subscription(PoseWithCovarianceStamped, "/initialpose", self._on_initial_pose, 10)
        if settings.map_yaml:
            try:  # a missing or unreadable file, or a map without free space
                self._set_map(load_map(settings.map_yaml, unknown_is_occupied=settings.unknown_is_occupied))
            except (MapNotFoundError, ValueError) as exc:
                raise ParameterError(f"parameter 'map_yaml': {exc}") from None
        else:
            self.create_subscription(OccupancyGridMsg, settings.map_topic, self._on_map, MAP_QOS)
            self._log.info(f"waiting for the map on {settings.map_topic}")

    @property
    def initialized(self):
        """Whether the particles have been placed (by an initial pose, /initialpose or global localisation)."""
        return self._initialized

    # --- inputs -------------------------------------------------------------------------------------------------

    def _on_map(self, msg):
        if msg.header.frame_id and msg.header.frame_id.lstrip("/") != self.settings.map_frame:
            self._log.warning(
                f"the map on {self.settings.map_topic} is in frame {msg.header.frame_id!r}, not map_frame "
                f"{self.settings.map_frame!r}; using it as {self.settings.map_frame!r}",
                throttle_duration_sec=WARNING_PERIOD_S,
            )
        try:
            grid = grid_from_msg(msg, unknown_is_occupied=self.settings.unknown_is_occupied)
            self._set_map(grid)
        except ValueError as exc:
            self._log.warning(f"ignored a map message: {exc}", throttle_duration_sec=WARNING_PERIOD_S)

    def _set_map(self, grid):
        previous = self.particle_filter
        if previous is not None and previous.grid.digest == grid.digest:
            return  # map_server republished the same map
        config = self.settings.filter
        self._log.info(
            f"map {grid.name}: {grid.width} x {grid.height} cells of {grid.resolution} m; building the filter "
            f"({config.num_particles} particles, range method {config.range_method})"
        )
        pf = ParticleFilter(grid, config=config)
        if previous is not None and self._initialized:
            pf.set_particles(previous.particles, previous.weights)
        elif self.settings.initial_pose is not None:
            pf.initialize(self.settings.initial_pose)
            self._initialized = True
        elif self.settings.global_localization:
            pf.initialize_global()
            self._initialized = True
        self.particle_filter = pf
        waiting = "" if self._initialized else "; waiting for /initialpose"
        self._log.info(f"filter ready{waiting}")

    def _on_initial_pose(self, msg):
        pf = self.particle_filter
        if pf is None:
            self._log.warning("no map yet: ignored /initialpose", throttle_duration_sec=WARNING_PERIOD_S)
            return
        frame = msg.header.frame_id.lstrip("/")
        if frame and frame != self.settings.map_frame:
            self._log.warning(
                f"ignored /initialpose in frame {frame!r}: expected {self.settings.map_frame!r}",
                throttle_duration_sec=WARNING_PERIOD_S,
            )
            return
        try:
            pose = pose_from_msg(msg.pose.pose)
        except ValueError as exc:
            self._log.warning(f"ignored /initialpose: {exc}", throttle_duration_sec=WARNING_PERIOD_S)
            return
        covariance = covariance_from_ros(msg.pose.covariance)
        if np.all(np.isfinite(covariance)):
            pf.initialize(pose, covariance=covariance)
        else:
            self._log.warning(
                "/initialpose covariance is not finite; spreading the particles by initial_position_std and "
                "initial_heading_std instead",
                throttle_duration_sec=WARNING_PERIOD_S,
            )
            pf.initialize(pose)
        self._initialized = True
        self._log.info(f"initialised at x={pose[0]:.3f} m, y={pose[1]:.3f} m, yaw={pose[2]:.3f} rad")

    def _limit_threads(self):
        """Apply ``num_threads`` to the calling thread (numba's setting is per thread: the executor's may vary)."""
        if self.settings.num_threads:
            numba.set_num_threads(self.settings.num_threads)

    def _on_odometry(self, msg):
        self._limit_threads()
        stamp = stamp_to_seconds(self._stamp(msg.header.stamp))
        twist = msg.twist.twist
        step = self._twists.step(stamp, twist.linear.x, twist.linear.y, twist.angular.z)
        if step.warning is not None:
            self._log.warning(step.warning, throttle_duration_sec=WARNING_PERIOD_S)
        if step.odometry is not None or step.warning is None:
            self._last_twist = (twist.linear.x, twist.linear.y, twist.angular.z)
        if self.settings.publish_tf == "odom":
            try:
                self._odom_pose = pose_from_msg(msg.pose.pose)
            except ValueError as exc:
                self._log.warning(
                    f"ignored the odometry pose for map -> {self.settings.odom_frame}: {exc}",
                    throttle_duration_sec=WARNING_PERIOD_S,
                )
        if self.particle_filter is None:
            self._log.warning(
                f"no map yet: odometry is not applied until the map arrives on {self.settings.map_topic}",
                throttle_duration_sec=WARNING_PERIOD_S,
            )
            return
        if step.odometry is not None and self._initialized:
            self.particle_filter.predict(step.odometry)

    def _on_scan(self, msg):
        self._limit_threads()
        pf = self.particle_filter
        if pf is None:
            self._log.warning(
                f"no map yet: scans are ignored until the map arrives on {self.settings.map_topic}",
                throttle_duration_sec=WARNING_PERIOD_S,
            )
            return
        if not self._initialized:
            self._log.warning(
                "not initialised: scans are ignored until /initialpose (or set set_initial_pose or "
                "global_localization)",
                throttle_duration_sec=WARNING_PERIOD_S,
            )
            return
        try:
            scan = scan_arrays(msg)
        except ScanError as exc:
            self._log.warning(f"ignored a scan: {exc}", throttle_duration_sec=WARNING_PERIOD_S)
            return
        if scan.suspicious:
            self._log.warning(
                f"scan has {scan.suspicious} of {scan.ranges.size} ranges NaN or negative; they are handled as "
                f"invalid_ranges={pf.config.invalid_ranges!r}",
                throttle_duration_sec=WARNING_PERIOD_S,
            )
        stamp = self._stamp(msg.header.stamp)
        if not self._accept_scan_stamp(stamp_to_nanoseconds(stamp)):
            return
        # Bring the particles to the scan's time with the latest twist: the odometry message stamped just before
        # the scan may arrive after it (separate subscriptions, separate transports).
        ahead = self._twists.advance(stamp_to_seconds(stamp))
        if ahead.odometry is not None:
            pf.predict(ahead.odometry)
        estimate = pf.update(scan.ranges, scan.angles)
        covariance = pf.covariance()
        convergence = pf.convergence()
        if not (np.all(np.isfinite(estimate)) and np.all(np.isfinite(covariance)) and np.isfinite(convergence)):
            self._log.warning(
                f"the filter's estimate is not finite ({estimate}); nothing published for this scan",
                throttle_duration_sec=WARNING_PERIOD_S,
            )
            return
        self._publish(stamp, estimate, covariance, convergence, pf)

    def _accept_scan_stamp(self, stamp_ns):
        previous, self._last_scan_ns = self._last_scan_ns, stamp_ns
        if previous is None:
            return True
        dt = (stamp_ns - previous) * 1e-9
        if dt == 0.0:
            self._log.warning(
                f"ignored a scan with the same stamp as the previous one ({stamp_ns * 1e-9:.6f} s): a duplicate",
                throttle_duration_sec=WARNING_PERIOD_S,
            )
            return False
        if dt < 0.0:
            self._log.warning(
                f"scan stamp went back {-dt:.3f} s (a bag loop or a simulator reset?); carrying on from it",
                throttle_duration_sec=WARNING_PERIOD_S,
            )
        elif dt > SCAN_GAP_WARNING_S:
            self._log.warning(
                f"{dt:.3f} s since the previous scan (dropped messages or a paused source?)",
                throttle_duration_sec=WARNING_PERIOD_S,
            )
        return True

    def _stamp(self, stamp):
        """The message's stamp, or the node's clock time (sim time with ``use_sim_time``) if it is 0."""
        if stamp.sec == 0 and stamp.nanosec == 0:
            self._log.warning("messages stamped 0: using the node's clock instead", once=True)
            return self.get_clock().now().to_msg()
        return stamp

    # --- outputs ------------------------------------------------------------------------------------------------

    def _publish(self, stamp, estimate, covariance, convergence, pf):
        settings = self.settings
        odometry = odometry_msg(
            stamp, settings.map_frame, settings.particle_filter_frame, estimate, covariance, self._last_twist
        )
        self._pose_pub.publish(odometry)
        if self._tf is not None:
            self._send_transform(stamp, estimate)
        self._convergence_pub.publish(Float32(data=float(convergence)))
        if settings.particle_decimation and self._particles_pub.get_subscription_count():
            particles = PoseArray()
            particles.header = odometry.header
            particles.poses = [pose_to_msg(p) for p in pf.particles[:: settings.particle_decimation]]
            self._particles_pub.publish(particles)

    def _send_transform(self, stamp, estimate):
        settings = self.settings
        if settings.publish_tf == "particle_filter_frame":
            transform = transform_stamped(estimate, stamp, settings.map_frame, settings.particle_filter_frame)
        elif self._odom_pose is None:
            self._log.warning(
                f"publish_tf is odom but no odometry pose has arrived on {settings.odom_topic}: no map -> "
                f"{settings.odom_frame} yet",
                throttle_duration_sec=WARNING_PERIOD_S,
            )
            return
        else:
            map_to_odom = compose(estimate, inverse(self._odom_pose))
            stamp = offset_stamp(stamp, settings.transform_tolerance)
            transform = transform_stamped(map_to_odom, stamp, settings.map_frame, settings.odom_frame)
        self._tf.send(transform)
        self.latest_transform = transform


def main(args=None):
    """Run the node until Ctrl-C or an external shutdown: ``python -m localization.ros --ros-args ...``.

    Returns 0 on a normal shutdown, 1 when a parameter is unusable (the error is logged); see
    :func:`localization.ros.lifecycle.run_node`.
    """
    return run_node(ParticleFilterNode, NODE_NAME, args)
