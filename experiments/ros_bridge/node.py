"""The ``racesim_bridge`` node: a scenario's simulated car on ROS 2 topics, as the car's drivers publish them.

The node steps a :class:`~experiments.drive.ScenarioDrive` (simulator, driver and disturbances, no filter) from
a wall-clock timer, so that simulated time advances ``rate`` times as fast as wall time. With ``rate`` 0 the timer
is always ready and each of its calls advances one physics step: as fast as the executor allows, and never faster
than a subscriber on the same single-threaded executor can follow (an executor round takes one message per
subscription, and a physics step publishes at most one per topic). Simulated time is the ROS time of every stamp
and of ``/clock``; the nodes listening run with ``use_sim_time``. The bridge's own timers run on the steady clock.

Topics:

- ``/scan`` (sensor_msgs/LaserScan, sensor-data QoS, ``laser_frame``): each lidar scan, after the disturbances.
- ``/odom`` (nav_msgs/Odometry, ``odom_frame`` -> ``base_frame``): the VESC twist and dead-reckoned pose.
- ``/map`` (nav_msgs/OccupancyGrid, transient local): the scenario's map, once at start-up.
- ``/clock`` (rosgraph_msgs/Clock): at every physics step with a sensor message, and at the end of each tick.
- ``/ground_truth`` (nav_msgs/Odometry, ``map_frame`` -> ``base_frame``, with ``publish_truth``): the true pose
  and velocity at every physics step with a scan or odometry message, stamped like them.
- ``/initialpose`` (geometry_msgs/PoseWithCovarianceStamped): the scenario's initial estimate, and what a
  ``reinitialize`` disturbance says.
- ``/tf``: ``odom_frame`` -> ``base_frame`` at every odometry message; ``/tf_static``: ``base_frame`` ->
  ``laser_frame`` at the lidar's offset. Where neither tf2_ros nor tf2_msgs is importable (the PyPI wheels), the
  node says so once and only keeps them in :attr:`SimulatorBridge.odom_transform` and
  :attr:`SimulatorBridge.laser_transform`.
- ``/pf/pose/odom`` (in, nav_msgs/Odometry): the filter's estimate, which a driver with ``steer_on = "estimate"``
  steers on (the initial guess until the first one arrives).
- ``/racesim/teleport`` (in, geometry_msgs/PoseStamped in ``map_frame``, e.g. RViz's "2D Goal Pose" tool pointed
  at it): carries the car there at rest; odometry notices nothing (a kidnapping). A pose that is not finite, in
  another frame, or that puts the car in a wall or off the map is refused with a warning.

Start: if the scenario's initial estimate is a pose, /initialpose goes out with the start pose plus the
scenario's offset and its std (a global initial estimate sends nothing: run the filter with
``global_localization``). With ``wait_for_filter`` (the default) the simulation first holds at 0 s until some node
subscribes to /scan and /initialpose, then sends /initialpose, steps to the first scan and holds there until an
estimate arrives on /pf/pose/odom, sending /initialpose and that scan again every :data:`HANDSHAKE_REPEAT_S` of
wall time. So the scenario starts only once the filter localises: whatever it took to build (a lookup table, its
first numba compilation), and even if it got /initialpose before its map and ignored it. Without
``wait_for_filter``, /initialpose goes out once and the simulation runs at once.

End: when the scenario's duration is over the node stops stepping, logs a summary and completes
:attr:`SimulatorBridge.finished`; ``python -m experiments.ros_bridge`` then exits 0.
"""

from __future__ import annotations

import math
import time

import numpy as np
import rclpy
from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped
from nav_msgs.msg import OccupancyGrid as OccupancyGridMsg
from nav_msgs.msg import Odometry as OdometryMsg
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.qos import qos_profile_sensor_data
from rclpy.task import Future
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import LaserScan as LaserScanMsg

from experiments.drive import ScenarioDrive, seed_streams
from experiments.ros_bridge.messages import (
    clock_msg,
    ground_truth_msg,
    initial_pose_msg,
    scan_msg,
    sim_stamp,
    vesc_odometry_msg,
)
from experiments.ros_bridge.parameters import declare_and_read, parameter_overrides
from localization.geometry import wrap_angle
from localization.ros.conversions import pose_from_msg, transform_stamped
from localization.ros.lifecycle import ParameterizedNode, run_node
from localization.ros.map_messages import grid_to_msg
from localization.ros.node import MAP_QOS
from localization.ros.parameters import ParameterError
from localization.ros.tf_broadcast import TransformSender
from racesim.messages import Collision, LaserScan, Odometry

NODE_NAME = "racesim_bridge"
TICK_PERIOD_S = 0.01
"""Wall period of the stepping timer when ``rate`` is positive."""
FAST_TICK_PERIOD_S = 0.0
"""Wall period of the stepping timer when ``rate`` is 0: always ready, one physics step per executor round."""
MAX_TICK_PERIODS = 4
"""A tick catches up at most this many ticks' worth of simulated time; beyond, the simulation falls behind."""
POLL_PERIOD_S = 0.05
"""Wall period of the check for a filter's subscriptions (with ``wait_for_filter``)."""
HANDSHAKE_REPEAT_S = 1.0
"""Wall period of /initialpose and the first scan while the simulation holds for the first estimate."""
WARNING_PERIOD_S = 5.0
DELIVERY_TIMEOUT_S = 2.0
ODOMETRY_QOS_DEPTH = 50
TRUTH_QOS_DEPTH = 100
POSE_QOS_DEPTH = 10


class SimulatorBridge(ParameterizedNode):
    """A scenario's simulated car as a ROS 2 node (see the module docstring for its topics).

    Parameters
    ----------
    node_name : str, optional
        ``racesim_bridge``.
    parameters : mapping, optional
        Parameter values by name (``{"scenario": "scenarios/default.toml", "rate": 0}``), converted by
        :func:`~experiments.ros_bridge.parameters.parameter_overrides`.
    **node_kwargs
        Passed to ``rclpy.node.Node`` (``context``, ``namespace``, ``parameter_overrides``, ``cli_args``, ...).

    Raises
    ------
    ParameterError
        For an unknown, ill-typed or out-of-range parameter, or a scenario that cannot be loaded or started.

    Attributes
    ----------
    settings : BridgeSettings
    drive : ScenarioDrive
        The simulator, driver and disturbances.
    finished : rclpy.task.Future
        Done when the scenario's duration is over.
    estimate : ndarray, shape (3,), or None
        The latest pose on /pf/pose/odom.
    odom_transform : geometry_msgs.msg.TransformStamped or None
        The latest odom -> base transform (kept even when no TF backend is installed).
    laser_transform : geometry_msgs.msg.TransformStamped
        The static base -> laser transform.
    scans_published, odometry_published : int
        Scans and odometry messages the simulation produced and sent so far (not counting the first scan's
        repeats while the bridge holds for the filter).
    """

    to_overrides = staticmethod(parameter_overrides)

    def __init__(self, node_name=NODE_NAME, **kwargs):
        self.drive = None
        super().__init__(node_name, **kwargs)

    def _start(self):
        self._log = self.get_logger()
        self.settings = settings = declare_and_read(self)
        scenario = settings.scenario
        self.finished = Future()
        self.estimate = None
        self.odom_transform = None
        self.scans_published = self.odometry_published = 0
        self._collisions = 0
        self._initial_guess = np.array(scenario.start_pose, dtype=float) + scenario.initial_estimate.offset
        self._initial_guess[2] = wrap_angle(self._initial_guess[2])
        try:
            self.drive = ScenarioDrive(
                scenario,
                seed_streams(settings.seed)[0],
                estimate=self._steering_pose,
                reinitialize=self._send_reinitialize,
                warn=lambda time_s, message: self._log.warning(f"t={time_s:.3f} s: {message}"),
            )
        except ValueError as exc:  # a start pose in a wall, say
            raise ParameterError(f"parameter 'scenario': {scenario.source}: {exc}") from None
        self._dt = self.drive.sim.dt
        self._steps = 0
        self._clock_step = None
        self._last_scan = None
        lidar = scenario.sim.lidar
        self._scan_period = 1.0 / lidar.rate_hz

        self._clock_pub = self.create_publisher(ClockMsg, "/clock", 10)
        self._map_pub = self.create_publisher(OccupancyGridMsg, "/map", MAP_QOS)
        self._odom_pub = self.create_publisher(OdometryMsg, "/odom", ODOMETRY_QOS_DEPTH)
        self._scan_pub = self.create_publisher(LaserScanMsg, "/scan", qos_profile_sensor_data)
        self._truth_pub = self.create_publisher(OdometryMsg, "/ground_truth", TRUTH_QOS_DEPTH)
        self._initial_pose_pub = self.create_publisher(PoseWithCovarianceStamped, "/initialpose", POSE_QOS_DEPTH)
        self._tf = TransformSender(self)
        self._static_tf = TransformSender(self, static=True)
        if self._tf.backend == "unavailable" or self._static_tf.backend == "unavailable":
            self._log.warning(
                "neither tf2_ros nor tf2_msgs is importable: no transform is broadcast (install the ROS package "
                "tf2_ros); the latest are kept in the node's odom_transform and laser_transform"
            )
        self.laser_transform = transform_stamped(
            (lidar.offset_x, 0.0, 0.0), sim_stamp(0.0), settings.base_frame, settings.laser_frame
        )
        self._static_tf.send([self.laser_transform])
        self.create_subscription(OdometryMsg, "/pf/pose/odom", self._on_estimate, POSE_QOS_DEPTH)
        self.create_subscription(PoseStamped, "/racesim/teleport", self._on_teleport, POSE_QOS_DEPTH)
        self._map_pub.publish(grid_to_msg(self.drive.grid, sim_stamp(0.0), settings.map_frame))

        rate = "as fast as possible" if settings.rate == 0.0 else f"at {settings.rate:g}x real time"
        self._log.info(
            f"scenario {scenario.name} ({scenario.duration:g} s, seed {settings.seed}) on map {self.drive.grid.name}, "
            f"{rate}"
        )
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._max_steps = max(1, math.ceil(MAX_TICK_PERIODS * TICK_PERIOD_S * settings.rate / self._dt))
        self._anchor = None  # (wall time, step count) that the real-time schedule counts from
        self._tick_timer = self._handshake_timer = None
        if settings.wait_for_filter:
            self._phase = "waiting"
            self._poll_timer = self.create_timer(POLL_PERIOD_S, self._poll_filter, clock=self._steady)
        else:
            self._send_initial_pose()
            self._run()

    # --- start: waiting for the filter, then holding at the first scan until it answers --------------------------

    def _poll_filter(self):
        if not (self._scan_pub.get_subscription_count() and self._initial_pose_pub.get_subscription_count()):
            # Repeated while waiting: a line logged once may reach /rosout before a new subscriber is matched.
            self._log.info(
                "waiting for a node to subscribe to /scan and /initialpose", throttle_duration_sec=WARNING_PERIOD_S
            )
            return
        self.destroy_timer(self._poll_timer)
        self._send_initial_pose()
        while self._last_scan is None and self._steps < self.drive.steps:
            self._step()
        if self._steps >= self.drive.steps:
            self._finish()
            return
        self._phase = "handshake"
        self._handshake_timer = self.create_timer(HANDSHAKE_REPEAT_S, self._repeat_handshake, clock=self._steady)
        self._log.info(
            f"holding the simulation at {self.drive.sim.time:.3f} s, its first scan, until an estimate arrives on "
            "/pf/pose/odom"
        )

    def _initial_pose_msg(self):
        """/initialpose with the scenario's initial estimate, or None when that is global."""
        initial = self.settings.scenario.initial_estimate
        if initial.mode != "pose":
            return None
        return initial_pose_msg(self.drive.sim.time, self.settings.map_frame, self._initial_guess, initial.std)

    def _send_initial_pose(self):
        msg = self._initial_pose_msg()
        if msg is None:
            self._log.info("the scenario's initial estimate is global: run the filter with global_localization")
            return
        self._initial_pose_pub.publish(msg)
        guess = self._initial_guess
        self._log.info(
            f"t={self.drive.sim.time:.3f} s: /initialpose at x={guess[0]:.3f} m, y={guess[1]:.3f} m, "
            f"yaw={guess[2]:.3f} rad"
        )

    def _repeat_handshake(self):
        """No estimate yet: the filter may have ignored /initialpose and the scan (before its map was in, say)."""
        self._log.info("no estimate yet: sending /initialpose and the first scan again", once=True)
        msg = self._initial_pose_msg()
        if msg is not None:
            self._initial_pose_pub.publish(msg)
        self._scan_pub.publish(self._last_scan)

    def _run(self):
        if self._handshake_timer is not None:
            self.destroy_timer(self._handshake_timer)
            self._handshake_timer = None
        self._phase = "running"
        self._anchor = (time.monotonic(), self._steps)
        period = FAST_TICK_PERIOD_S if self.settings.rate == 0.0 else TICK_PERIOD_S
        self._tick_timer = self.create_timer(period, self._tick, clock=self._steady)
        self._log.info(f"simulation running from {self.drive.sim.time:.3f} s")

    # --- stepping -----------------------------------------------------------------------------------------------

    def _tick(self):
        for _ in range(self._due_steps()):
            self._step()
        if self._clock_step != self._steps:
            self._publish_clock()
        if self._steps >= self.drive.steps:
            self._finish()

    def _due_steps(self):
        remaining = self.drive.steps - self._steps
        if self.settings.rate == 0.0:
            return min(1, remaining)
        wall, steps = self._anchor
        now = time.monotonic()
        due = steps + math.floor((now - wall) * self.settings.rate / self._dt) - self._steps
        if due > self._max_steps:
            self._log.warning(
                f"the simulation cannot keep up with rate {self.settings.rate:g}: {due * self._dt:.2f} s of simulated "
                "time behind; carrying on from here",
                throttle_duration_sec=WARNING_PERIOD_S,
            )
            due = self._max_steps
            self._anchor = (now, self._steps + due)
        return max(0, min(due, remaining))

    def _step(self):
        events = self.drive.step()
        self._steps += 1
        if not events:
            return
        self._publish_clock()
        settings = self.settings
        sensed = [e for e in events if isinstance(e, (Odometry, LaserScan))]
        if sensed and settings.publish_truth:
            self._truth_pub.publish(
                ground_truth_msg(self.drive.sim.ground_truth(), settings.map_frame, settings.base_frame)
            )
        for event in events:
            if isinstance(event, Odometry):
                msg = vesc_odometry_msg(event, settings.odom_frame, settings.base_frame)
                self._odom_pub.publish(msg)
                self.odometry_published += 1
                self.odom_transform = transform_stamped(
                    event.pose, msg.header.stamp, settings.odom_frame, settings.base_frame
                )
                self._tf.send(self.odom_transform)
            elif isinstance(event, LaserScan):
                self._last_scan = scan_msg(event, settings.laser_frame, self._scan_period)
                self._scan_pub.publish(self._last_scan)
                self.scans_published += 1
            elif isinstance(event, Collision):
                self._collisions += 1
                self._log.warning(
                    f"t={event.stamp:.3f} s: the car hit {event.other} at ({event.position[0]:.2f}, "
                    f"{event.position[1]:.2f}) m, {event.speed:.2f} m/s",
                    throttle_duration_sec=WARNING_PERIOD_S,
                )

    def _publish_clock(self):
        self._clock_pub.publish(clock_msg(self.drive.sim.time))
        self._clock_step = self._steps

    def _finish(self):
        if self._tick_timer is not None:
            self._tick_timer.cancel()
        self._phase = "over"
        self._log.info(
            f"scenario {self.settings.scenario.name} over at {self.drive.sim.time:.3f} s: {self.scans_published} "
            f"scans and {self.odometry_published} odometry messages published, {self._collisions} collisions"
        )
        self.finished.set_result(True)

    # --- the filter's side --------------------------------------------------------------------------------------

    def _steering_pose(self):
        """The pose a driver with ``steer_on = "estimate"`` steers on: the latest estimate, else the initial guess."""
        return self._initial_guess if self.estimate is None else self.estimate

    def _send_reinitialize(self, pose, std):
        sim_time = self.drive.sim.time
        self._initial_pose_pub.publish(initial_pose_msg(sim_time, self.settings.map_frame, pose, std))
        self._log.info(f"t={sim_time:.3f} s: reinitialize disturbance: /initialpose at {np.round(pose, 3).tolist()}")

    def _on_estimate(self, msg):
        frame = msg.header.frame_id.lstrip("/")
        if frame != self.settings.map_frame:
            self._log.warning(
                f"ignored an estimate on /pf/pose/odom in frame {frame!r}: expected {self.settings.map_frame!r}",
                throttle_duration_sec=WARNING_PERIOD_S,
            )
            return
        try:
            self.estimate = pose_from_msg(msg.pose.pose)
        except ValueError as exc:
            self._log.warning(f"ignored an estimate on /pf/pose/odom: {exc}", throttle_duration_sec=WARNING_PERIOD_S)
            return
        if self._phase == "handshake":
            self._run()

    def _on_teleport(self, msg):
        frame = msg.header.frame_id.lstrip("/")
        if frame and frame != self.settings.map_frame:
            self._log.warning(f"ignored a teleport in frame {frame!r}: expected {self.settings.map_frame!r}")
            return
        if self._phase == "over":
            self._log.warning("ignored a teleport: the scenario is over")
            return
        try:
            pose = pose_from_msg(msg.pose)
            self.drive.sim.teleport(pose)
        except ValueError as exc:
            self._log.warning(f"ignored a teleport: {exc}")
            return
        self._log.info(
            f"t={self.drive.sim.time:.3f} s: teleported the car to x={pose[0]:.3f} m, y={pose[1]:.3f} m, "
            f"yaw={pose[2]:.3f} rad"
        )

    # --- shutdown -----------------------------------------------------------------------------------------------

    def wait_for_delivery(self, timeout_s=DELIVERY_TIMEOUT_S):
        """Wait until the reliable topics' subscribers have acknowledged everything (before the process exits)."""
        for publisher in (self._odom_pub, self._truth_pub, self._clock_pub, self._initial_pose_pub):
            publisher.wait_for_all_acked(Duration(seconds=timeout_s))

    def destroy_node(self):
        """End the scenario's disturbances, take the car out of the world, and destroy the node."""
        if self.drive is not None:
            self.drive.close()
            self.drive = None
        return super().destroy_node()


def _spin_to_the_end(node, executor):
    rclpy.spin_until_future_complete(node, node.finished, executor)
    node.wait_for_delivery()


def main(args=None):
    """Run the bridge until the scenario is over, Ctrl-C or an external shutdown: ``python -m experiments.ros_bridge``.

    Returns 0 when the scenario ran to its end or was interrupted, 1 when a parameter is unusable (the error is
    logged); see :func:`localization.ros.lifecycle.run_node`.
    """
    return run_node(SimulatorBridge, NODE_NAME, args, spin=_spin_to_the_end)
