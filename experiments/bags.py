"""ROS 2 bags without ROS: record a simulated run, and replay the filter offline on any bag (the rosbags library).

:func:`record_bag` runs a scenario and writes what the car's drivers and the filter would have published, in the
message types a ROS 2 graph uses (a rosbag2 folder of CDR messages with their definitions, stored as MCAP, the
ROS 2 default since Iron that Foxglove opens, or as sqlite3 on request):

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

import contextlib
import dataclasses
import math
import tempfile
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
    snapshot_array,
    warning_entry,
)
from experiments.scenario import Recording
from experiments.tables import is_number
from experiments.timeseries import TIMESERIES_COLUMNS, timeseries_row
from localization.geometry import (
    compose,
    planar_covariance_from_6x6,
    planar_covariance_to_6x6,
    quaternion_to_yaw,
    yaw_to_quaternion,
)
from localization.odometry import DEFAULT_MAX_DT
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


BAG_STORAGES = ("mcap", "sqlite3")
"""The rosbag2 storage formats :func:`record_bag` writes; the first is the default."""


def record_bag(scenario, bag_dir, seed=None, progress=None, storage=BAG_STORAGES[0]):
    """Run ``scenario`` and write it as a ROS 2 bag in ``bag_dir`` (which must not exist) with ``storage`` (one of
    :data:`BAG_STORAGES`); returns the record."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    bag_dir = Path(bag_dir)
    if bag_dir.exists():
        raise FileExistsError(f"{bag_dir}: already exists; rosbag2 writes a new folder")
    if storage not in BAG_STORAGES:
        raise ValueError(f"storage: expected one of {list(BAG_STORAGES)}, got {storage!r}")
    store = _typestore()
    with Writer(bag_dir, version=8, storage_plugin=StoragePlugin[storage.upper()]) as writer:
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

    @classmethod
    def of(cls, bag, map_path, config, seed, options):
        """The source of a replay of ``bag`` with these settings; its table is the run's resolved settings."""
        bag = Path(bag)
        table = {
            "bag": str(bag.resolve()),
            "map": str(map_path),
            "seed": seed,
            "topics": {
                "scan": options.scan_topic,
                "odom": options.odom_topic,
                "reference": options.reference_topic or "",
            },
            "initial": list(options.initial) if isinstance(options.initial, tuple) else options.initial,
            "initial_std": list(options.initial_std),
            "max_odometry_dt": options.max_odometry_dt,
            "filter": {k: list(v) if isinstance(v, tuple) else v for k, v in config.flat().items()},
        }
        return cls(name=f"replay_{bag.stem}", source=str(bag), map_path=Path(map_path), table=table)


def _topics(reader):
    return {topic: info.msgtype for topic, info in reader.topics.items()}


def _pose_of(msg):
    p, q = msg.position, msg.orientation
    return np.array([p.x, p.y, quaternion_to_yaw(q.x, q.y, q.z, q.w)])


@dataclass(frozen=True)
class ReplayOptions:
    """How a bag is replayed.

    Attributes
    ----------
    scan_topic, odom_topic : str
        sensor_msgs/LaserScan and nav_msgs/Odometry topics (only the odometry's twist drives the filter).
    reference_topic : str or None
        A nav_msgs/Odometry, geometry_msgs/PoseStamped or PoseWithCovarianceStamped reference pose topic for the
        error columns; None for none. Used when the bag has it; with ``reference_required`` a bag without it is
        an error.
    reference_required : bool
        Whether the reference topic was asked for by name (a bag without it is then an error, not a quiet
        replay without errors).
    initial : str or tuple of 3 float
        How the filter starts at the first scan: ``"reference"`` (the bag's /initialpose before its first scan,
        else a cloud of ``initial_std`` around the reference pose, else the whole map with a warning),
        ``"global"`` (uniform over the map's free space) or an ``(x, y, yaw)`` pose in metres and radians. With
        ``"global"`` or a pose, an /initialpose before the first scan is ignored; later ones apply, as on the
        car.
    initial_std : tuple of 3 float
        Standard deviations of the initial cloud in x, y (m) and yaw (rad).
    max_odometry_dt : float
        Longest interval one odometry message's twist is integrated over, s (logs with sparse odometry need
        more than the car's default).
    """

    scan_topic: str = "/scan"
    odom_topic: str = "/odom"
    reference_topic: str | None = "/ground_truth"
    reference_required: bool = False
    initial: str | tuple = "reference"
    initial_std: tuple = (0.1, 0.1, 0.1)
    max_odometry_dt: float = DEFAULT_MAX_DT

    def __post_init__(self):
        for name in ("scan_topic", "odom_topic"):
            topic = getattr(self, name)
            if not (isinstance(topic, str) and topic):
                raise ValueError(f"{name}: expected a topic name (a non-empty string), got {topic!r}")
        initial = self.initial
        if isinstance(initial, str):
            if initial not in INITIAL_MODES:
                raise ValueError(f"initial: expected one of {list(INITIAL_MODES)} or x,y,yaw, got {initial!r}")
        elif not (len(initial) == 3 and all(math.isfinite(float(v)) for v in initial)):
            raise ValueError(f"initial: expected a pose of 3 finite numbers x, y, yaw, got {initial!r}")
        if not (len(self.initial_std) == 3 and all(math.isfinite(v) and v >= 0 for v in self.initial_std)):
            raise ValueError(f"initial_std: expected 3 non-negative numbers (m, m, rad), got {self.initial_std!r}")
        if not (is_number(self.max_odometry_dt) and self.max_odometry_dt > 0):
            raise ValueError(f"max_odometry_dt: expected a positive number of seconds, got {self.max_odometry_dt!r}")


INITIAL_MODES = ("reference", "global")
"""The named ways a replay starts; an (x, y, yaw) pose is the third."""


@contextlib.contextmanager
def open_bag(bag_dir):
    """A rosbags reader of a ROS 2 bag folder (or ROS 1 bag file), closed on exit.

    rosbags takes any path ending in ``.bag`` for a ROS 1 file; a folder that holds a rosbag2 ``metadata.yaml`` is
    a ROS 2 bag whatever its name, so such a folder named ``*.bag`` is opened through a link without the suffix.

    Raises
    ------
    BagError
        If the path is missing or is not a readable bag.
    """
    from rosbags.highlevel import AnyReader

    bag_dir = Path(bag_dir)
    with contextlib.ExitStack() as stack:
        path = bag_dir
        if bag_dir.suffix == ".bag" and (bag_dir / "metadata.yaml").is_file():
            path = Path(stack.enter_context(tempfile.TemporaryDirectory())) / bag_dir.stem
            path.symlink_to(bag_dir.resolve(), target_is_directory=True)
        try:
            reader = AnyReader([path], default_typestore=_typestore())
            reader.open()
        except Exception as exc:  # rosbags raises its own error types for missing or damaged bags
            raise BagError(f"{bag_dir}: cannot open as a ROS 2 bag: {exc}") from None
        stack.callback(reader.close)
        yield reader


class InitialPoseError(ValueError):
    """An initial pose for a replay that is not in the map's free space."""


def replay_bag(bag_dir, grid, config, seed=0, options=None, source=None):
    """Run the particle filter offline on a bag's scans and odometry, through the pipeline the node runs.

    Parameters
    ----------
    bag_dir : path
        A rosbag2 folder (any ROS 2 distribution's, any name; read with rosbags).
    grid : OccupancyGrid
        The map to localise in.
    config : localization.config.FilterConfig
        The filter's settings; a ``lidar_offset_x`` of 0 is replaced by the x of the bag's static transform to the
        scan's frame, if it has one. A lidar that transform mounts upside down has its scans mirrored back; the
        rest of the mount that the filter does not model (a lateral offset, a yaw, a tilt) is a warning.
    seed : int
        The filter's generator is ``default_rng(seed_streams(seed)[1])``, as in a simulated run of that seed.
    options : ReplayOptions, optional
        Topics, the reference, the start and the odometry gap; the defaults when omitted.
    source : ReplaySource, optional
        Stored as the record's ``scenario`` (for the manifest and resolved settings).

    Returns
    -------
    EpisodeRecord
        Every message the pipeline dropped or warned about is in its ``warnings``.

    Raises
    ------
    BagError
        If the bag cannot be read, or lacks the scan or odometry topic or a required reference topic (the
        message lists the topics it has), or its static transform to the scan's frame has a rotation that is not
        finite or (when its offset is used) a translation that is not finite or farther from base_link than
        :data:`MAX_LIDAR_MOUNT_OFFSET_M`, before any message is replayed.
    InitialPoseError
        If the initial pose given is not in a free cell of ``grid``, before any message is read.
    """
    options = ReplayOptions() if options is None else options
    if isinstance(options.initial, tuple) and not grid.is_free(np.asarray(options.initial[:2], dtype=float)):
        x, y, yaw = options.initial
        raise InitialPoseError(
            f"initial: expected a pose in a free cell of the map {grid.name}, got x, y, yaw = {x:g}, {y:g}, {yaw:g}, "
            "which is in a wall, in unknown space or off the map"
        )
    bag_dir = Path(bag_dir)
    with open_bag(bag_dir) as reader:
        topics = _topics(reader)
        listing = ", ".join(f"{t} ({m})" for t, m in sorted(topics.items())) or "no topics"
        wanted = [(options.scan_topic, "sensor_msgs/msg/LaserScan"), (options.odom_topic, "nav_msgs/msg/Odometry")]
        for topic, kind in wanted:
            if topics.get(topic) != kind:
                raise BagError(f"{bag_dir}: no {kind} topic {topic}; the bag has {listing}")
        reference = options.reference_topic
        if reference is not None and reference not in topics:
            if options.reference_required:
                raise BagError(f"{bag_dir}: no reference pose topic {reference}; the bag has {listing}")
            reference = None
        use_offset = config.sensor.lidar_offset_x == 0.0
        offset, mirrored, notes = _lidar_mount(reader, bag_dir, options.scan_topic, use_offset)
        if offset is not None:
            config = config.replace(lidar_offset_x=offset)
        replay = _Replay(grid, config, seed, dataclasses.replace(options, reference_topic=reference), mirrored)
        for note in notes:
            replay.warn(None, "/tf_static", note)
        return replay.run(reader, source)


MAX_LIDAR_MOUNT_OFFSET_M = 2.0
"""The farthest from base_link a bag's static transform may put the lidar, m. The car is 0.5 m long: a transform
that puts its lidar farther away is a wrong transform (a unit mix-up, another robot's frames), not a mount."""
MOUNT_LATERAL_TOLERANCE_M = 0.01
"""A lidar mounted farther than this beside the car's axis is reported: the filter models a forward offset only."""
MOUNT_ANGLE_TOLERANCE = math.radians(1.0)
"""A lidar turned (yaw) or tilted (roll, pitch) by more than this, rad, is reported: the filter models neither."""


def _lidar_mount(reader, bag_dir, scan_topic, use_offset):
    """What a replay takes from the bag's static transform to the scan's frame (base_link -> laser).

    The filter models a lidar ``lidar_offset_x`` ahead of base_link, facing forward, level. The transform's x is
    that offset (when ``use_offset``: the settings give none); a lidar mounted upside down (its z axis pointing
    down, a roll of pi) sees the world mirrored, and its scans are turned back (as amcl does); the rest of the
    mount (a lateral offset, a yaw, a tilt) is reported and left out.

    Returns
    -------
    offset : float or None
        The lidar's offset ahead of base_link, m, when ``use_offset`` and the bag has the transform.
    mirrored : bool
        Whether the lidar is mounted upside down, so that beam ``i`` points at ``-(angle_min + i *
        angle_increment)`` in base_link's frame.
    notes : list of str
        Warnings for the replay's events: what of the mount the filter does not model, and a mirrored scan.

    Raises
    ------
    BagError
        If the transform's rotation, or its translation when used, is not finite, or the translation puts the
        lidar farther than :data:`MAX_LIDAR_MOUNT_OFFSET_M` from base_link (naming the bag, the frames, the value
        and ``--lidar-offset``).
    """
    statics = [c for c in reader.connections if c.topic == "/tf_static"]
    scans = [c for c in reader.connections if c.topic == scan_topic]
    if not statics:
        return None, False, []
    frame = None
    for connection, _, raw in read_messages(reader, scans):
        frame = reader.deserialize(raw, connection.msgtype).header.frame_id
        break
    mount = None
    for connection, _, raw in read_messages(reader, statics):
        transforms = reader.deserialize(raw, connection.msgtype).transforms
        mount = next((t for t in transforms if t.child_frame_id == frame), None)
        if mount is not None:
            break
    if mount is None:
        return None, False, []
    where = f"{bag_dir}: /tf_static: the transform {mount.header.frame_id} -> {frame}"
    t, q = mount.transform.translation, mount.transform.rotation
    try:
        yaw = quaternion_to_yaw(q.x, q.y, q.z, q.w)
    except ValueError as exc:
        raise BagError(f"{where}: expected a rotation (the lidar's orientation): {exc}") from None
    level = (q.w * q.w + q.z * q.z - q.x * q.x - q.y * q.y) / (q.w * q.w + q.x * q.x + q.y * q.y + q.z * q.z)
    mirrored, tilt = level < 0.0, math.acos(min(1.0, abs(level)))  # level: the cosine of the lidar's z to base's z
    unmodelled = []
    offset = None
    if use_offset:
        offset = float(t.x)
        if not all(math.isfinite(v) for v in (t.x, t.y, t.z)):
            raise BagError(
                f"{where}: expected a finite translation (the lidar's offset), got x, y, z = {t.x}, {t.y}, {t.z}; "
                "give --lidar-offset"
            )
        distance = math.sqrt(t.x * t.x + t.y * t.y + t.z * t.z)
        if distance > MAX_LIDAR_MOUNT_OFFSET_M:
            raise BagError(
                f"{where}: expected a lidar mounted within {MAX_LIDAR_MOUNT_OFFSET_M:g} m of {mount.header.frame_id} "
                f"(the car is 0.5 m long), got a translation of {distance:g} m (x, y, z = {t.x:g}, {t.y:g}, {t.z:g}); "
                "fix the transform or give --lidar-offset"
            )
        if abs(t.y) > MOUNT_LATERAL_TOLERANCE_M:
            unmodelled.append(f"a lateral offset y = {t.y:g} m")
    if abs(yaw) > MOUNT_ANGLE_TOLERANCE:
        unmodelled.append(f"a yaw of {math.degrees(yaw):.2f} deg")
    if tilt > MOUNT_ANGLE_TOLERANCE:
        unmodelled.append(f"a tilt of {math.degrees(tilt):.2f} deg out of the horizontal plane")
    notes = []
    if mirrored:
        notes.append(
            f"the transform {mount.header.frame_id} -> {frame} mounts the lidar upside down: its scans are mirrored "
            "into base_link's frame (each beam's angle negated)"
        )
    if unmodelled:
        forward = "" if offset is None else f" (x = {offset:g} m)"
        notes.append(
            f"the transform {mount.header.frame_id} -> {frame} has {' and '.join(unmodelled)}, ignored: the filter "
            f"models only the lidar's forward offset{forward}, facing forward and level"
        )
    return offset, mirrored, notes


def read_messages(reader, connections):
    """``reader.messages(connections=connections)``; a storage that fails to read (a damaged chunk, a database
    that does not read) is a :class:`BagError` naming the bag and how far it was read."""
    messages = reader.messages(connections=connections)
    count, timestamp = 0, None
    while True:
        try:
            connection, timestamp, raw = next(messages)
        except StopIteration:
            return
        except Exception as exc:  # rosbags and its storages raise their own error types, and Python's
            after = f" after {count} message(s), the last logged at {timestamp * 1e-9:.3f} s" if count else ""
            raise BagError(f"{reader.paths[0]}: cannot read the bag's messages{after}: {exc!r}") from None
        count += 1
        yield connection, timestamp, raw


def messages_in_time_order(reader, connections, priority):
    """``(connection, timestamp, raw)`` by bag timestamp (ns); messages with one timestamp by topic ``priority``.

    A simulator publishes the odometry and the scan of one physics step with one stamp; the filter must see them
    in that order (predict, then update), whatever order the storage returns them in.
    """
    batch, batch_time = [], None
    for connection, timestamp, raw in read_messages(reader, connections):
        if timestamp != batch_time and batch:
            yield from sorted(batch, key=lambda item: priority[item[0].topic])
            batch = []
        batch_time = timestamp
        batch.append((connection, timestamp, raw))
    yield from sorted(batch, key=lambda item: priority[item[0].topic])


def _stamp_ns(header):
    """A message header's stamp as integer nanoseconds."""
    return header.stamp.sec * 1_000_000_000 + header.stamp.nanosec


class _Replay:
    """One replay: the bag's messages in time order into a Localizer, and the time series of its answers."""

    def __init__(self, grid, config, seed, options, mirrored=False):
        self.options = options
        self.mirrored = mirrored
        self.localizer = Localizer(
            grid, config, np.random.default_rng(seed_streams(seed)[1]), max_odometry_dt=options.max_odometry_dt
        )
        self.seed = seed
        self.angle_cache = ScanAngleCache()
        self.reference, self.reference_stamp, self.odometry_origin = None, -math.inf, None
        self.odometry_pose = np.full(3, np.nan)
        self.rows, self.snapshot_times, self.snapshots = [], [], []
        self.scans = 0  # scan messages decoded

    def warn(self, stamp_ns, source, message):
        self.localizer.warnings.append(PipelineWarning(stamp_ns, source, message))

    def run(self, reader, source):
        options = self.options
        topics = {options.scan_topic, options.odom_topic, "/initialpose", options.reference_topic} - {None}
        connections = [c for c in reader.connections if c.topic in topics]
        priority = {"/initialpose": 0, options.reference_topic: 1, options.odom_topic: 2, options.scan_topic: 3}
        handlers = {
            "/initialpose": self.initial_pose,
            options.reference_topic: self.reference_pose,
            options.odom_topic: self.odometry,
            options.scan_topic: self.scan,
        }
        started = time.perf_counter()
        unstamped = set()
        for connection, timestamp, raw in messages_in_time_order(reader, connections, priority):
            try:
                msg = reader.deserialize(raw, connection.msgtype)
            except Exception as exc:  # a damaged message: rosbags raises its own error types
                self.warn(None, connection.topic, f"ignored a message that cannot be decoded: {exc}")
                continue
            stamp_ns = _stamp_ns(msg.header)
            if stamp_ns == 0 and timestamp != 0:  # as the node stamps such a message with its clock: the recorder's
                if connection.topic not in unstamped:
                    unstamped.add(connection.topic)
                    self.warn(timestamp, connection.topic, "header stamp 0: using the times the bag logged")
                stamp_ns = timestamp
            handlers[connection.topic](msg, stamp_ns)
        wall = time.perf_counter() - started
        if not self.rows:
            raise BagError(f"{reader.paths[0]}: the bag has no usable messages on {options.scan_topic}{self.why()}")
        table = np.array(self.rows, dtype=float)
        return EpisodeRecord(
            scenario=source,
            seed=self.seed,
            timeseries={name: table[:, i] for i, name in enumerate(TIMESERIES_COLUMNS)},
            particle_times=np.array(self.snapshot_times),
            particles=snapshot_array(self.snapshots, Recording.particle_snapshot_count),
            disturbances=[],
            collisions=[],
            warnings=[warning_entry(w) for w in self.localizer.warnings],
            sim_s=float(table[-1, 0] - table[0, 0]),
            wall_s=wall,
        )

    def why(self):
        """Why no scan was used, for the error: how many came and the first warning about a scan."""
        if not self.scans:
            return ": it has none"
        first = next((w for w in self.localizer.warnings if w.source == "scan"), None)
        return f": {self.scans} scan(s), none used" + ("" if first is None else f"; the first warning: {first}")

    def initial_pose(self, msg, stamp_ns):
        if not self.localizer.initialized and self.options.initial != "reference":
            self.warn(
                stamp_ns,
                "initial_pose",
                f"ignored /initialpose before the first scan: initial is {self.options.initial!r}",
            )
            return
        try:
            pose = _pose_of(msg.pose.pose)
        except ValueError as exc:
            self.warn(stamp_ns, "initial_pose", f"ignored /initialpose: {exc}")
            return
        if self.localizer.on_initial_pose(pose, planar_covariance_from_6x6(msg.pose.covariance), stamp_ns):
            self.odometry_origin = pose if self.odometry_origin is None else self.odometry_origin

    def reference_pose(self, msg, stamp_ns):
        pose = msg.pose.pose if hasattr(msg.pose, "pose") else msg.pose
        try:
            self.reference = _pose_of(pose)
        except ValueError as exc:
            self.warn(stamp_ns, "reference", f"ignored a reference pose: {exc}")
            return
        self.reference_stamp = stamp_ns / 1e9
        self.odometry_origin = self.reference if self.odometry_origin is None else self.odometry_origin

    def odometry(self, msg, stamp_ns):
        twist = msg.twist.twist
        self.localizer.on_odometry(stamp_ns, twist.linear.x, twist.linear.y, twist.angular.z)
        if self.odometry_origin is not None:
            try:
                self.odometry_pose = compose(self.odometry_origin, _pose_of(msg.pose.pose))
            except ValueError:
                pass  # the dead-reckoned pose is only drawn; the twist is what the filter uses

    def start(self, stamp_ns):
        """Place the particles at the first scan, as ``options.initial`` says."""
        initial, std = self.options.initial, np.square(self.options.initial_std)
        if initial == "global":
            self.localizer.initialize_global()
        elif initial == "reference" and self.reference is not None:
            self.localizer.on_initial_pose(self.reference, np.diag(std), stamp_ns)
        elif initial == "reference":
            self.warn(
                stamp_ns,
                "initial_pose",
                "no /initialpose and no reference pose before the first scan: "
                "spreading the particles over the whole map",
            )
            self.localizer.initialize_global()
        else:
            self.localizer.on_initial_pose(np.asarray(initial, dtype=float), np.diag(std), stamp_ns)

    def scan(self, msg, stamp_ns):
        self.scans += 1
        if not self.localizer.initialized:
            self.start(stamp_ns)
        ranges = np.asarray(msg.ranges, dtype=np.float32)
        geometry = msg.angle_min, msg.angle_increment, ranges.size, msg.angle_max
        if self.mirrored:  # upside down: beam i points at -(angle_min + i * angle_increment) from base_link
            geometry = -msg.angle_min, -msg.angle_increment, ranges.size, -msg.angle_max
        try:
            angles = self.angle_cache.angles(*geometry)
        except ScanGeometryError as exc:
            self.warn(stamp_ns, "scan", f"ignored a scan: {exc}")
            return
        estimate = self.localizer.on_scan(stamp_ns, ranges, angles)
        if estimate is None:
            return
        stamp = stamp_ns / 1e9
        fresh = self.reference is not None and stamp - self.reference_stamp <= REFERENCE_MAX_AGE_S
        truth = self.reference if fresh else np.full(3, np.nan)
        self.rows.append(timeseries_row(stamp, truth, estimate, self.odometry_pose, math.nan))
        if not self.snapshot_times or stamp - self.snapshot_times[-1] >= 1.0 / Recording.particle_snapshot_hz - 1e-9:
            self.snapshot_times.append(stamp)
            particles = self.localizer.filter.particles
            self.snapshots.append(decimate_particles(particles, Recording.particle_snapshot_count))
