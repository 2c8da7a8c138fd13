"""The ``particle_filter`` node: a thin ROS 2 adapter around :class:`~localization.pipeline.Localizer`.

Topics (the inputs' names are parameters; remap the outputs with ``--ros-args -r``):

- ``scan_topic`` (sensor_msgs/LaserScan, sensor-data QoS): each scan weights and resamples the particles.
- ``odom_topic`` (nav_msgs/Odometry): its twist, integrated between message stamps, moves them; its pose is
  odom -> base for ``publish_tf: odom``.
- ``/initialpose`` (geometry_msgs/PoseWithCovarianceStamped, RViz's "2D Pose Estimate"): reinitialises around
  the pose with the message's x, y, yaw covariance.
- ``map_topic`` (nav_msgs/OccupancyGrid, transient local): the map, unless ``map_yaml`` is set.
- ``/pf/pose/odom`` (nav_msgs/Odometry): the estimate in ``map_frame`` with child ``particle_filter_frame``, the
  filter's covariance in x, y and yaw, and the latest odometry twist (its covariance left 0). While the filter is
  lost the covariance is inflated to at least (10 m)^2 in x and y and (pi / sqrt(3) rad)^2 in yaw
  (:mod:`localization.lost_covariance`), so that nav2 or a fusing filter does not take the pose for a fix.
- ``/pf/particles`` (geometry_msgs/PoseArray): every ``particle_decimation``-th particle, built only while
  someone subscribes.
- ``/pf/convergence`` (std_msgs/Float32): percentage of particles within ``convergence_radius`` of their mean.
- ``/pf/health`` (std_msgs/Float32): the estimate's health, in [0, 1]: the share of scored beams that agree with
  the map seen from the estimate.
- ``/diagnostics`` (diagnostic_msgs/DiagnosticArray): one status named ``<node name>: localization``, every
  ``diagnostics_period`` and at once when its level changes: OK while tracking, WARN without a map, an initial
  pose or a scan for over 1 s, or with health below 0.6, ERROR while lost, with the figures as key/values
  (:mod:`localization.diagnostic_status`).
- ``/tf``: map -> particle_filter_frame, or map -> odom_frame (``publish_tf``; see
  :mod:`localization.ros.tf_broadcast`).

Before a map is in, scans, odometry and initial poses are ignored with a throttled warning. Once the map is in,
the filter starts at ``initial_pose`` if ``set_initial_pose`` is on, else over the whole free space if
``global_localization`` is on, else it waits: scans are ignored (with a throttled warning) until the first
/initialpose. Odometry is integrated from the start, so that the first motion update after initialisation covers
only the time since the previous message.

The node turns messages into the pipeline's plain values and its answers into messages; every check of a
message's content is the pipeline's (:mod:`localization.pipeline`), so the node, the bag replay and the simulator
runs treat one message alike. A scan whose ranges and angles disagree or whose ``angle_increment`` is 0 or not
finite, a repeated scan stamp, a scan stamp that strays from the odometry clock, a non-finite or implausible
twist, an odometry stamp going back, a non-finite pose on /initialpose and a map that cannot be used each give a
throttled warning and are dropped; a scan after a gap, a reset of both clocks, an odometry gap (integrated over
``max_odometry_dt`` only) and a non-finite /initialpose covariance (the default spread is used) give a warning
and are used (:class:`~localization.pipeline.Localizer` has the rules). The node keeps running and never
publishes a non-finite number.

Message stamps are used throughout, so ``use_sim_time`` needs nothing more than /clock, which only the node's own
clock follows; a message stamped 0 gets the node's clock time instead. Before each scan update the pipeline moves
the particles to the scan's stamp with the latest odometry twist, so an odometry message that arrives after the
scan it precedes costs nothing.
"""

from __future__ import annotations

import re
import time
from typing import TYPE_CHECKING, Any

import numba
import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseArray, PoseWithCovarianceStamped
from nav_msgs.msg import OccupancyGrid as OccupancyGridMsg
from nav_msgs.msg import Odometry
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import LaserScan
from std_msgs.msg import Float32

from localization.diagnostic_status import FilterStatus, Level, filter_status
from localization.geometry import compose, inverse
from localization.lost_covariance import published_covariance
from localization.map import MapNotFoundError, load_map
from localization.particle_filter import ParticleFilter
from localization.pipeline import Localizer, PipelineWarning
from localization.pose_estimate import PoseEstimate
from localization.ros.conversions import (
    covariance_from_ros,
    odometry_msg,
    offset_stamp,
    pose_from_msg,
    pose_to_msg,
    stamp_to_nanoseconds,
    transform_stamped,
)
from localization.ros.diagnostic_messages import diagnostic_array
from localization.ros.lifecycle import ParameterizedNode, run_node
from localization.ros.map_messages import grid_from_msg
from localization.ros.parameters import ParameterError, declare_and_read, parameter_overrides
from localization.ros.tf_broadcast import TransformSender
from localization.scan_geometry import ScanAngleCache, ScanGeometryError

if TYPE_CHECKING:
    from builtin_interfaces.msg import Time
    from geometry_msgs.msg import TransformStamped

    from localization.map import OccupancyGrid

NODE_NAME = "particle_filter"
WARNING_PERIOD_S = 5.0
ODOMETRY_QOS_DEPTH = 50
MAP_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
_NUMBERS = re.compile(r"-?\d[\d.]*(e-?\d+)?")


class ParticleFilterNode(ParameterizedNode):
    """Monte Carlo Localization as a ROS 2 node: a thin adapter around :class:`~localization.pipeline.Localizer`.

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
        For an unknown parameter, an ill-typed or out-of-range value, a ``map_yaml`` that cannot be loaded, or a
        params file in ``cli_args`` that cannot be read or is not valid YAML.

    Attributes
    ----------
    settings : NodeSettings
        The parameters as read at start-up.
    localizer : Localizer
        The message-to-filter pipeline.
    latest_transform : geometry_msgs.msg.TransformStamped or None
        The last transform sent to /tf (kept even when no TF backend is installed).
    scans_used : int
        Scans that gave an estimate so far.
    warning_count : int
        Warnings about the input so far, each one counted (also those the throttled log leaves out).
    """

    to_overrides = staticmethod(parameter_overrides)

    def __init__(self, node_name: str = NODE_NAME, **kwargs: Any) -> None:
        super().__init__(node_name, **kwargs)

    def _start(self) -> None:
        self._log = self.get_logger()
        self.settings = settings = declare_and_read(self)
        self.latest_transform: TransformStamped | None = None
        self._warned_at: dict[tuple[str, str], float] = {}
        self.warning_count = 0
        self.scans_used = 0
        self._last_scan_clock_ns: int | None = None  # the node's clock when the latest scan was used
        self._diagnostic_level: Level | None = None  # of the latest status published
        self._angles = ScanAngleCache()
        self._odom_pose: np.ndarray | None = None
        self._last_twist = (0.0, 0.0, 0.0)
        grid: OccupancyGrid | None = None
        if settings.map_yaml:
            try:  # a missing or unreadable file, or a map without free space
                grid = load_map(settings.map_yaml, unknown_is_occupied=settings.unknown_is_occupied)
                self.localizer = self._new_localizer(grid)
            except (MapNotFoundError, ValueError) as exc:
                raise ParameterError(f"parameter 'map_yaml': {exc}") from None
        else:
            self.localizer = self._new_localizer(None)

        self._pose_pub = self.create_publisher(Odometry, "/pf/pose/odom", 10)
        self._particles_pub = self.create_publisher(PoseArray, "/pf/particles", 1)
        self._convergence_pub = self.create_publisher(Float32, "/pf/convergence", 10)
        self._health_pub = self.create_publisher(Float32, "/pf/health", 10)
        self._diagnostics_pub = self.create_publisher(DiagnosticArray, "/diagnostics", 10)
        self.create_timer(settings.diagnostics_period, self._on_diagnostics_timer)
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
        if grid is not None:
            self._map_ready(grid)
        else:
            self.create_subscription(OccupancyGridMsg, settings.map_topic, self._on_map, MAP_QOS)
            self._log.info(f"waiting for the map on {settings.map_topic}")
            self._update_diagnostics()

    def _new_localizer(self, grid: OccupancyGrid | None) -> Localizer:
        settings = self.settings
        return Localizer(
            grid, settings.filter, max_odometry_dt=settings.max_odometry_dt, on_warning=self._log_pipeline_warning
        )

    @property
    def particle_filter(self) -> ParticleFilter | None:
        """The filter, built when the map is in."""
        return self.localizer.filter

    @property
    def initialized(self) -> bool:
        """Whether the particles have been placed (by an initial pose, /initialpose or global localisation)."""
        return self.localizer.initialized

    @property
    def latest_estimate(self) -> PoseEstimate | None:
        """The estimate of the latest scan used."""
        return self.localizer.latest

    def _log_pipeline_warning(self, warning: PipelineWarning) -> None:
        """Log a pipeline warning, at most once per WARNING_PERIOD_S for each kind (its text without numbers)."""
        self._throttled_warning(warning.source, warning.message)

    def _throttled_warning(self, source: str, message: str) -> None:
        self.warning_count += 1
        key = (source, _NUMBERS.sub("#", message))
        now = time.monotonic()
        if now - self._warned_at.get(key, -float("inf")) >= WARNING_PERIOD_S:
            self._warned_at[key] = now
            self._log.warning(message)

    # --- inputs -------------------------------------------------------------------------------------------------

    def _on_map(self, msg: OccupancyGridMsg) -> None:
        if msg.header.frame_id and msg.header.frame_id.lstrip("/") != self.settings.map_frame:
            self._throttled_warning(
                "map",
                f"the map on {self.settings.map_topic} is in frame {msg.header.frame_id!r}, not map_frame "
                f"{self.settings.map_frame!r}; using it as {self.settings.map_frame!r}",
            )
        try:
            grid = grid_from_msg(msg, unknown_is_occupied=self.settings.unknown_is_occupied)
        except ValueError as exc:
            self._throttled_warning("map", f"ignored a map message: {exc}")
            return
        if self.particle_filter is not None and self.particle_filter.grid.digest == grid.digest:
            return  # map_server republished the same map
        if self.localizer.on_map(grid):
            self._map_ready(grid)

    def _map_ready(self, grid: OccupancyGrid) -> None:
        """Log the new map and place the particles as the parameters say, unless they are placed already."""
        config = self.settings.filter
        self._log.info(
            f"map {grid.name}: {grid.width} x {grid.height} cells of {grid.resolution} m; filter of "
            f"{config.num_particles} particles, range method {config.sensor.range_method}"
        )
        if not self.initialized:
            if self.settings.initial_pose is not None:
                self.localizer.on_initial_pose(self.settings.initial_pose)
            elif self.settings.global_localization:
                self.localizer.initialize_global()
        waiting = "" if self.initialized else "; waiting for /initialpose"
        self._log.info(f"filter ready{waiting}")
        self._update_diagnostics()

    def _on_initial_pose(self, msg: PoseWithCovarianceStamped) -> None:
        frame = msg.header.frame_id.lstrip("/")
        if frame and frame != self.settings.map_frame:
            self._throttled_warning(
                "initial_pose", f"ignored /initialpose in frame {frame!r}: expected {self.settings.map_frame!r}"
            )
            return
        try:
            pose = pose_from_msg(msg.pose.pose)
        except ValueError as exc:
            self._throttled_warning("initial_pose", f"ignored /initialpose: {exc}")
            return
        stamp_ns = stamp_to_nanoseconds(msg.header.stamp)
        if self.localizer.on_initial_pose(pose, covariance_from_ros(msg.pose.covariance), stamp_ns):
            self._log.info(f"initialised at x={pose[0]:.3f} m, y={pose[1]:.3f} m, yaw={pose[2]:.3f} rad")
            self._update_diagnostics()

    def _limit_threads(self) -> None:
        """Apply ``num_threads`` to the calling thread (numba's setting is per thread: the executor's may vary)."""
        if self.settings.num_threads:
            numba.set_num_threads(self.settings.num_threads)

    def _on_odometry(self, msg: Odometry) -> None:
        self._limit_threads()
        stamp_ns = stamp_to_nanoseconds(self._stamp(msg.header.stamp))
        twist = msg.twist.twist
        if self.localizer.on_odometry(stamp_ns, twist.linear.x, twist.linear.y, twist.angular.z):
            self._last_twist = (twist.linear.x, twist.linear.y, twist.angular.z)
        if self.settings.publish_tf == "odom":
            try:
                self._odom_pose = pose_from_msg(msg.pose.pose)
            except ValueError as exc:
                self._throttled_warning(
                    "odometry", f"ignored the odometry pose for map -> {self.settings.odom_frame}: {exc}"
                )

    def _on_scan(self, msg: LaserScan) -> None:
        self._limit_threads()
        ranges = np.frombuffer(msg.ranges, dtype=np.float32) if len(msg.ranges) else np.zeros(0, np.float32)
        try:
            angles = self._angles.angles(msg.angle_min, msg.angle_increment, ranges.size, msg.angle_max)
        except ScanGeometryError as exc:
            self._throttled_warning("scan", f"ignored a scan: {exc}")
            return
        stamp = self._stamp(msg.header.stamp)
        estimate = self.localizer.on_scan(stamp_to_nanoseconds(stamp), ranges, angles)
        if estimate is not None:
            self.scans_used += 1
            self._last_scan_clock_ns = self.get_clock().now().nanoseconds
            self._publish(stamp, estimate)
            self._update_diagnostics()

    def _stamp(self, stamp: Time) -> Time:
        """The message's stamp, or the node's clock time (sim time with ``use_sim_time``) if it is 0."""
        if stamp.sec == 0 and stamp.nanosec == 0:
            self._log.warning("messages stamped 0: using the node's clock instead", once=True)
            return self.get_clock().now().to_msg()
        return stamp

    # --- outputs ------------------------------------------------------------------------------------------------

    def _publish(self, stamp: Time, estimate: PoseEstimate) -> None:
        settings = self.settings
        odometry = odometry_msg(
            stamp,
            settings.map_frame,
            settings.particle_filter_frame,
            estimate.mean,
            published_covariance(estimate.covariance, estimate.lost),
            self._last_twist,
        )
        self._pose_pub.publish(odometry)
        if self._tf is not None:
            self._send_transform(self._tf, stamp, estimate.mean)
        self._convergence_pub.publish(Float32(data=float(estimate.convergence_pct)))
        self._health_pub.publish(Float32(data=float(estimate.health)))
        pf = self.particle_filter
        if settings.particle_decimation and pf is not None and self._particles_pub.get_subscription_count():
            particles = PoseArray()
            particles.header = odometry.header
            particles.poses = [pose_to_msg(p) for p in pf.particles[:: settings.particle_decimation]]
            self._particles_pub.publish(particles)

    def diagnostic_status(self) -> FilterStatus:
        """The filter's status now, as /diagnostics carries it (see :mod:`localization.diagnostic_status`)."""
        since = None
        if self._last_scan_clock_ns is not None:
            since = max(self.get_clock().now().nanoseconds - self._last_scan_clock_ns, 0) / 1e9
        return filter_status(
            has_map=self.particle_filter is not None,
            initialized=self.initialized,
            estimate=self.latest_estimate,
            scans_used=self.scans_used,
            warnings=self.warning_count,
            seconds_since_scan=since,
        )

    def _update_diagnostics(self) -> None:
        """Publish the status if its level differs from the latest one published."""
        status = self.diagnostic_status()
        if status.level != self._diagnostic_level:
            self._publish_diagnostics(status)

    def _on_diagnostics_timer(self) -> None:
        self._publish_diagnostics(self.diagnostic_status())

    def _publish_diagnostics(self, status: FilterStatus) -> None:
        """Publish a status on /diagnostics; log entering and leaving ERROR."""
        previous, self._diagnostic_level = self._diagnostic_level, status.level
        if status.level == Level.ERROR and previous != Level.ERROR:
            self._log.error(f"localization: {status.message}")
        elif previous == Level.ERROR and status.level != Level.ERROR:
            self._log.info(f"localization recovered: {status.message}")
        name = self.get_name()
        stamp = self.get_clock().now().to_msg()
        self._diagnostics_pub.publish(diagnostic_array(status, stamp, f"{name}: localization", name))

    def _send_transform(self, tf: TransformSender, stamp: Time, estimate: np.ndarray) -> None:
        settings = self.settings
        if settings.publish_tf == "particle_filter_frame":
            transform = transform_stamped(estimate, stamp, settings.map_frame, settings.particle_filter_frame)
        elif self._odom_pose is None:
            self._throttled_warning(
                "odometry",
                f"publish_tf is odom but no odometry pose has arrived on {settings.odom_topic}: no map -> "
                f"{settings.odom_frame} yet",
            )
            return
        else:
            map_to_odom = compose(estimate, inverse(self._odom_pose))
            stamp = offset_stamp(stamp, settings.transform_tolerance)
            transform = transform_stamped(map_to_odom, stamp, settings.map_frame, settings.odom_frame)
        tf.send(transform)
        self.latest_transform = transform


def main(args: list[str] | None = None) -> int:
    """Run the node until Ctrl-C or an external shutdown: ``python -m localization.ros --ros-args ...``.

    Returns 0 on a normal shutdown, 1 when a parameter is unusable (the error is logged); see
    :func:`localization.ros.lifecycle.run_node`.
    """
    return run_node(ParticleFilterNode, NODE_NAME, args)
