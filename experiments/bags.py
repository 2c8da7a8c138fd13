"""ROS 2 bags without ROS: record a simulated run, and replay the filter offline on any bag (the rosbags library).

:func:`record_bag` runs a scenario and writes what the car's drivers and the filter would have published, in the
message types a ROS 2 graph uses (a rosbag2 folder: sqlite3 storage, CDR messages, with their definitions):

=====================  ===============================  ==========================================================
topic                  type                             content
=====================  ===============================  ==========================================================
``/scan``              sensor_msgs/msg/LaserScan        each scan as the filter saw it (after the disturbances)
``/odom``              nav_msgs/msg/Odometry            the VESC twist and dead-reckoned pose, odom -> base_link
``/ground_truth``      nav_msgs/msg/Odometry            the true pose (map -> base_link) at each scan
``/pf/pose/odom``      nav_msgs/msg/Odometry            the filter's estimate and covariance (map -> base_link_pf)
``/initialpose``       geometry_msgs/PoseWithCovariance the filter's (re)initialisations
``/tf``                tf2_msgs/msg/TFMessage           odom -> base_link and map -> base_link_pf
``/tf_static``         tf2_msgs/msg/TFMessage           base_link -> laser
=====================  ===============================  ==========================================================

:func:`replay_bag` reads the scan and odometry topics of any ROS 2 bag (one recorded on the car, say), runs the
particle filter on them in time order (the odometry's twist integrated between stamps, as on the car) and returns
a record with the same time series as a simulated run. Where the bag has a reference pose topic (``/ground_truth``
by default), the error columns compare the estimate with the latest reference pose at each scan; elsewhere they
are NaN and the error metrics are absent.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from experiments.drive import seed_streams
from experiments.runner import (
    EpisodeListener,
    EpisodeRecord,
    decimate_particles,
    nanoseconds,
    run_episode,
    warning_entry,
)
from experiments.scenario import Recording
from experiments.timeseries import TIMESERIES_COLUMNS, timeseries_row
from localization.geometry import (
    compose,
    planar_covariance_from_6x6,
    planar_covariance_to_6x6,
    quaternion_to_yaw,
    yaw_to_quaternion,
)
from localization.pipeline import Localizer, PipelineWarning
from localization.scan_geometry import ScanAngleCache, ScanGeometryError

REFERENCE_MAX_AGE_S = 0.1
"""A reference pose older than this at a scan does not count as the truth for that scan."""
TOPICS = {
    "scan": ("/scan", "sensor_msgs/msg/LaserScan"),
    "odom": ("/odom", "nav_msgs/msg/Odometry"),
    "truth": ("/ground_truth", "nav_msgs/msg/Odometry"),
    "estimate": ("/pf/pose/odom", "nav_msgs/msg/Odometry"),
    "initialpose": ("/initialpose", "geometry_msgs/msg/PoseWithCovarianceStamped"),
    "tf": ("/tf", "tf2_msgs/msg/TFMessage"),
    "tf_static": ("/tf_static", "tf2_msgs/msg/TFMessage"),
}


class BagError(ValueError):
    """A bag that cannot be replayed; the message names the bag and what it has."""


def _typestore():
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_HUMBLE)


class _Messages:
    """Builds ROS 2 messages (rosbags classes) from the filter's numpy values."""

    def __init__(self, store):
        self.store = store
        self.t = store.types

    def header(self, stamp, frame_id):
        ns = nanoseconds(stamp)
        time_msg = self.t["builtin_interfaces/msg/Time"](sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
        return self.t["std_msgs/msg/Header"](stamp=time_msg, frame_id=frame_id)

    def pose(self, pose):
        qx, qy, qz, qw = yaw_to_quaternion(pose[2])
        return self.t["geometry_msgs/msg/Pose"](
            position=self.t["geometry_msgs/msg/Point"](x=float(pose[0]), y=float(pose[1]), z=0.0),
            orientation=self.t["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw),
        )

    def pose_with_covariance(self, pose, covariance):
        entries = np.array(planar_covariance_to_6x6(covariance), dtype=np.float64)
        return self.t["geometry_msgs/msg/PoseWithCovariance"](pose=self.pose(pose), covariance=entries)

    def odometry(self, stamp, frame_id, child, pose, covariance=None, twist=(0.0, 0.0, 0.0)):
        vector = self.t["geometry_msgs/msg/Vector3"]
        twist_msg = self.t["geometry_msgs/msg/Twist"](
            linear=vector(x=float(twist[0]), y=float(twist[1]), z=0.0), angular=vector(x=0.0, y=0.0, z=float(twist[2]))
        )
        return self.t["nav_msgs/msg/Odometry"](
            header=self.header(stamp, frame_id),
            child_frame_id=child,
            pose=self.pose_with_covariance(pose, np.zeros((3, 3)) if covariance is None else covariance),
            twist=self.t["geometry_msgs/msg/TwistWithCovariance"](twist=twist_msg, covariance=np.zeros(36)),
        )

    def transforms(self, stamp, items):
        """A TFMessage of ``(parent, child, pose)`` transforms."""
        stamped = []
        for parent, child, pose in items:
            qx, qy, qz, qw = yaw_to_quaternion(pose[2])
            transform = self.t["geometry_msgs/msg/Transform"](
                translation=self.t["geometry_msgs/msg/Vector3"](x=float(pose[0]), y=float(pose[1]), z=0.0),
                rotation=self.t["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw),
            )
            stamped.append(
                self.t["geometry_msgs/msg/TransformStamped"](
                    header=self.header(stamp, parent), child_frame_id=child, transform=transform
                )
            )
        return self.t["tf2_msgs/msg/TFMessage"](transforms=stamped)

    def scan(self, message, ranges):
        n = len(ranges)
        return self.t["sensor_msgs/msg/LaserScan"](
            header=self.header(message.stamp, "laser"),
            angle_min=float(message.angle_min),
            angle_max=float(message.angle_min + message.angle_increment * (n - 1)),
            angle_increment=float(message.angle_increment),
            time_increment=float(message.time_increment),
            scan_time=0.0,
            range_min=float(message.range_min),
            range_max=float(message.range_max),
            ranges=np.asarray(ranges, dtype=np.float32),
            intensities=np.zeros(0, dtype=np.float32),
        )


class _BagRecorder(EpisodeListener):
    """An EpisodeListener that writes each message to a rosbag2 writer."""

    def __init__(self, writer, store, lidar_offset):
        self.writer, self.store, self.build = writer, store, _Messages(store)
        self.connections = {
            key: writer.add_connection(topic, msgtype, typestore=store) for key, (topic, msgtype) in TOPICS.items()
        }
        self._write("tf_static", 0.0, self.build.transforms(0.0, [("base_link", "laser", (lidar_offset, 0.0, 0.0))]))

    def _write(self, key, stamp, message):
        _, msgtype = TOPICS[key]
        self.writer.write(self.connections[key], nanoseconds(stamp), self.store.serialize_cdr(message, msgtype))

    def initialized(self, stamp, pose, covariance):
        if pose is None:
            return  # a global initialisation has no pose to publish
        message = self.store.types["geometry_msgs/msg/PoseWithCovarianceStamped"](
            header=self.build.header(stamp, "map"), pose=self.build.pose_with_covariance(pose, covariance)
        )
        self._write("initialpose", stamp, message)

    def odometry(self, message):
        twist = (message.vx, message.vy, message.omega)
        self._write(
            "odom", message.stamp, self.build.odometry(message.stamp, "odom", "base_link", message.pose, twist=twist)
        )
        self._write("tf", message.stamp, self.build.transforms(message.stamp, [("odom", "base_link", message.pose)]))

    def scan(self, message, estimate, truth):
        stamp = message.stamp
        truth_msg = self.build.odometry(stamp, "map", "base_link", truth.pose, twist=truth.velocity)
        self._write("truth", stamp, truth_msg)
        self._write("scan", stamp, self.build.scan(message, message.ranges))
        pose = self.build.odometry(stamp, "map", "base_link_pf", estimate.mean, estimate.covariance)
        self._write("estimate", stamp, pose)
        self._write("tf", stamp, self.build.transforms(stamp, [("map", "base_link_pf", estimate.mean)]))


def record_bag(scenario, bag_dir, seed=None, progress=None):
    """Run ``scenario`` and write it as a ROS 2 bag in ``bag_dir`` (which must not exist); returns the record."""
    from rosbags.rosbag2 import Writer

    bag_dir = Path(bag_dir)
    if bag_dir.exists():
        raise FileExistsError(f"{bag_dir}: already exists; rosbag2 writes a new folder")
    store = _typestore()
    with Writer(bag_dir, version=8) as writer:
        recorder = _BagRecorder(writer, store, scenario.sim.lidar.offset_x)
        return run_episode(scenario, seed, progress=progress, listener=recorder)


@dataclass(frozen=True)
class ReplaySource:
    """Where a replay came from, standing in for the scenario of a simulated run (for the manifest)."""

    name: str
    source: str
    map_path: Path
    table: dict

    def resolved_toml(self):
        import tomli_w

        return tomli_w.dumps(self.table)


def _topics(reader):
    return {topic: info.msgtype for topic, info in reader.topics.items()}


def _pose_of(msg):
    p, q = msg.position, msg.orientation
    return np.array([p.x, p.y, quaternion_to_yaw(q.x, q.y, q.z, q.w)])


def replay_bag(
    bag_dir,
    grid,
    config,
    seed=0,
    scan_topic="/scan",
    odom_topic="/odom",
    truth_topic="/ground_truth",
    initial_std=(0.1, 0.1, 0.1),
    source=None,
):
    """Run the particle filter offline on a bag's scans and odometry.

    Parameters
    ----------
    bag_dir : path
        A rosbag2 folder (any ROS 2 distribution's; read with rosbags).
    grid : OccupancyGrid
        The map to localise in.
    config : localization.config.FilterConfig
        The filter's settings; a ``lidar_offset_x`` of 0 is replaced by the bag's static transform to the scan's
        frame, if it has one.
    seed : int
        The filter's generator is ``default_rng(seed_streams(seed)[1])``, as in a simulated run of that seed.
    scan_topic, odom_topic : str
        sensor_msgs/LaserScan and nav_msgs/Odometry topics (only the odometry's twist is used).
    truth_topic : str or None
        A nav_msgs/Odometry or geometry_msgs/PoseStamped reference pose topic, used for the error if present.
    initial_std : tuple of 3 float
        Cloud around the first reference pose when the bag has no /initialpose before its first scan.
    source : ReplaySource, optional
        Stored as the record's ``scenario`` (for the manifest and resolved settings).

    Returns
    -------
    EpisodeRecord

    Raises
    ------
    BagError
        If the bag lacks the scan or odometry topic (the message lists the topics it has).
    """
    from rosbags.highlevel import AnyReader

    bag_dir = Path(bag_dir)
    try:
        reader = AnyReader([bag_dir], default_typestore=_typestore())
        reader.open()
    except Exception as exc:  # rosbags raises its own error types for missing or damaged bags
        raise BagError(f"{bag_dir}: cannot open as a ROS 2 bag: {exc}") from None
    try:
        topics = _topics(reader)
        listing = ", ".join(f"{t} ({m})" for t, m in sorted(topics.items())) or "no topics"
        for topic, wanted in ((scan_topic, "sensor_msgs/msg/LaserScan"), (odom_topic, "nav_msgs/msg/Odometry")):
            if topics.get(topic) != wanted:
                raise BagError(f"{bag_dir}: no {wanted} topic {topic}; the bag has {listing}")
        if config.sensor.lidar_offset_x == 0.0:
            offset = _lidar_offset_from_tf(reader, scan_topic)
            if offset is not None:
                config = config.replace(lidar_offset_x=offset)
        use_truth = truth_topic is not None and truth_topic in topics
        wanted_topics = {scan_topic, odom_topic, "/initialpose"} | ({truth_topic} if use_truth else set())
        connections = [c for c in reader.connections if c.topic in wanted_topics]
        return _replay(
            reader,
            connections,
            grid,
            config,
            seed,
            scan_topic,
            odom_topic,
            truth_topic if use_truth else None,
            initial_std,
            source,
        )
    finally:
        reader.close()


def _lidar_offset_from_tf(reader, scan_topic):
    """The x of the static transform to the scan's frame (base_link -> laser), or None if the bag has none."""
    statics = [c for c in reader.connections if c.topic == "/tf_static"]
    scans = [c for c in reader.connections if c.topic == scan_topic]
    if not statics:
        return None
    frame = None
    for connection, _, raw in reader.messages(connections=scans):
        frame = reader.deserialize(raw, connection.msgtype).header.frame_id
        break
    for connection, _, raw in reader.messages(connections=statics):
        for transform in reader.deserialize(raw, connection.msgtype).transforms:
            if transform.child_frame_id == frame:
                return float(transform.transform.translation.x)
    return None


def messages_in_time_order(reader, connections, priority):
    """``(connection, raw)`` by bag timestamp; messages with one timestamp by topic ``priority``.

    A simulator publishes the odometry and the scan of one physics step with one stamp; the filter must see them
    in that order (predict, then update), whatever order the storage returns them in.
    """
    batch, batch_time = [], None
    for connection, timestamp, raw in reader.messages(connections=connections):
        if timestamp != batch_time and batch:
            yield from sorted(batch, key=lambda item: priority[item[0].topic])
            batch = []
        batch_time = timestamp
        batch.append((connection, raw))
    yield from sorted(batch, key=lambda item: priority[item[0].topic])


def _stamp_ns(header):
    """A message header's stamp as integer nanoseconds."""
    return header.stamp.sec * 1_000_000_000 + header.stamp.nanosec


def _replay(reader, connections, grid, config, seed, scan_topic, odom_topic, truth_topic, initial_std, source):
    localizer = Localizer(grid, config, np.random.default_rng(seed_streams(seed)[1]))
    angle_cache = ScanAngleCache()
    reference, reference_stamp, odometry_origin = None, -math.inf, None
    odometry_pose = np.full(3, np.nan)
    rows, snapshot_times, snapshots = [], [], []
    started = time.perf_counter()
    priority = {"/initialpose": 0, truth_topic: 1, odom_topic: 2, scan_topic: 3}
    for connection, raw in messages_in_time_order(reader, connections, priority):
        msg = reader.deserialize(raw, connection.msgtype)
        topic = connection.topic
        stamp_ns = _stamp_ns(msg.header)
        if topic == "/initialpose":
            try:
                pose = _pose_of(msg.pose.pose)
            except ValueError as exc:
                localizer.warnings.append(PipelineWarning(stamp_ns, "initial_pose", f"ignored /initialpose: {exc}"))
                continue
            if localizer.on_initial_pose(pose, planar_covariance_from_6x6(msg.pose.covariance), stamp_ns):
                odometry_origin = pose if odometry_origin is None else odometry_origin
        elif topic == truth_topic:
            try:
                reference = _pose_of(msg.pose.pose if hasattr(msg.pose, "pose") else msg.pose)
            except ValueError:
                continue  # a reference pose without a heading is no reference
            reference_stamp = stamp_ns / 1e9
            odometry_origin = reference if odometry_origin is None else odometry_origin
        elif topic == odom_topic:
            twist = msg.twist.twist
            localizer.on_odometry(stamp_ns, twist.linear.x, twist.linear.y, twist.angular.z)
            if odometry_origin is not None:
                try:
                    odometry_pose = compose(odometry_origin, _pose_of(msg.pose.pose))
                except ValueError:
                    pass  # the dead-reckoned pose is only drawn; the twist is what the filter uses
        elif topic == scan_topic:
            stamp = stamp_ns / 1e9
            if not localizer.initialized:
                if reference is None:
                    localizer.initialize_global()
                else:
                    localizer.on_initial_pose(reference, np.diag(np.square(initial_std)), stamp_ns)
            ranges = np.asarray(msg.ranges, dtype=np.float32)
            try:
                angles = angle_cache.angles(msg.angle_min, msg.angle_increment, ranges.size, msg.angle_max)
            except ScanGeometryError as exc:
                localizer.warnings.append(PipelineWarning(stamp_ns, "scan", f"ignored a scan: {exc}"))
                continue
            estimate = localizer.on_scan(stamp_ns, ranges, angles)
            if estimate is None:
                continue
            fresh = reference is not None and stamp - reference_stamp <= REFERENCE_MAX_AGE_S
            truth = reference if fresh else np.full(3, np.nan)
            rows.append(timeseries_row(stamp, truth, estimate, odometry_pose, math.nan))
            if not snapshot_times or stamp - snapshot_times[-1] >= 1.0 / Recording.particle_snapshot_hz - 1e-9:
                snapshot_times.append(stamp)
                snapshots.append(decimate_particles(localizer.filter.particles, Recording.particle_snapshot_count))
    wall = time.perf_counter() - started
    if not rows:
        raise BagError(f"{reader.paths[0]}: the bag has no usable messages on {scan_topic}")
    table = np.array(rows, dtype=float)
    timeseries = {name: table[:, i] for i, name in enumerate(TIMESERIES_COLUMNS)}
    return EpisodeRecord(
        scenario=source,
        seed=seed,
        timeseries=timeseries,
        particle_times=np.array(snapshot_times),
        particles=np.array(snapshots, dtype=np.float32).reshape(len(snapshots), -1, 3),
        disturbances=[],
        collisions=[],
        warnings=[warning_entry(w) for w in localizer.warnings],
        sim_s=float(table[-1, 0] - table[0, 0]),
        wall_s=wall,
    )
