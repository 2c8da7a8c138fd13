"""Import a CARMEN log as a replayable dataset: ``DIR/bag`` (a ROS 2 bag, MCAP storage) and ``DIR/map.yaml``.

:func:`import_carmen` reads the whole log first (:class:`~experiments.carmen.log.CarmenLog`; a malformed line stops
it before anything is written), rebuilds the raw odometry (:mod:`experiments.carmen.odometry`), maps the corrected
poses and ranges (:mod:`experiments.carmen.mapping`) and writes, with the frames of ``racelab record``:

=================  ===============================  ==============================================================
topic              type                             content
=================  ===============================  ==============================================================
``/scan``          sensor_msgs/msg/LaserScan        each front-laser scan (frame ``laser``), its own angle_min,
                                                    angle_increment and angle_max, range_max the laser's maximum
                                                    range, readings without a return as +inf (REP 117)
``/odom``          nav_msgs/msg/Odometry            the raw odometry pose (``odom`` -> ``base_link``) and the
                                                    body-frame twist whose arc since the previous message is the
                                                    odometry's displacement
``/tf``            tf2_msgs/msg/TFMessage           ``odom`` -> ``base_link`` at each odometry message
``/ground_truth``  nav_msgs/msg/Odometry            the corrected robot pose (``map`` -> ``base_link``) at each scan
``/tf_static``     tf2_msgs/msg/TFMessage           ``base_link`` -> ``laser``: the laser's mount (below)
=================  ===============================  ==============================================================

so that ``racelab replay DIR/bag --map DIR/map.yaml`` (:func:`experiments.bags.replay_bag`) runs the filter on it
with the corrected poses as the reference. The corrected poses are the SLAM's estimate, the customary reference
for these logs, not independent ground truth. Rear-laser lines (``RLASER``, ``ROBOTLASER2``) are not written.

**The reference.** The poses the map is built from and the replay is scored against (``/ground_truth``) are the
laser lines' in a SLAM-corrected log: one whose ODOM lines reset to every scan's pose
(:mod:`experiments.carmen.odometry`), or whose laser lines' robot poses stray from the raw odometry. A log with
fewer resets (a robot standing still makes an ODOM line repeat a scan's pose) whose laser lines' robot poses are
the odometry's, within one ODOM step of the raw odometry at every scan (CARMEN's robot module stamps each scan with
the odometry interpolated to it), is a raw log. With ``TRUEPOS`` lines (CARMEN's simulator writes them: the true
pose and the odometry's), each scan's true pose is the last ``TRUEPOS`` line's (the first one's, for scans before
it) carried on by the odometry from that line to the scan; without them the log is refused, as a map of the
odometry drifts with it and a filter scored against the odometry it follows scores well however far it is from the
robot (a simulated raw log of ``basement_loop``: 0.062 m RMSE against its odometry while 2.2 m from the truth; with
its TRUEPOS lines, 0.058 m against them and against the truth).

**The laser's mount.** Each laser line gives the laser's pose and the robot's; CARMEN's robot module puts the laser
``PARAM robot_frontlaser_offset`` ahead of the robot (``frontlaser_side_offset`` to its left and
``frontlaser_angular_offset`` turned, in later versions). The mount is the median over the scans of the laser pose
in the robot's frame, so that the bag puts the laser where the map's beams start from, whatever the PARAM lines
say (a log without them, or one whose lines put the laser on the robot whatever its PARAM, as the Radish corrected
logs do with 0). Its forward and sideways offsets go into ``/tf_static``; a turn is added to each scan's angles
instead, as the filter models the laser facing forward. A PARAM offset that differs from the lines' by more than
:data:`MOUNT_TOLERANCE_M`, and lines that disagree among themselves by more, are warnings.

**Maximum range.** A ``ROBOTLASER1`` line gives its laser's maximum range. An ``FLASER`` line does not: it is
``PARAM robot_front_laser_max`` when the log sets it; otherwise the log's largest reading when that is a saturation
value (it occurs at least 10 times, and at least 10 times as often as all readings in the metre below it: 81.83 m
in the Intel log, 4,172 of 163,800 readings, the next largest 25.38 m; 50.00 m in the ACES log, 620 readings,
11 in the metre below); otherwise 80 m, CARMEN's own assumption for these lines. A reading at or beyond the
maximum range is no return.

**No returns and the map.** A reading without a return says only that nothing reflected the beam within the
laser's range, which is also what glass, black surfaces and grazing incidence do. Measured by importing with each
clearing distance (0.05 m cells) and replaying the filter on the map each gave (``replay_bag`` with the default
``FilterConfig`` but ``motion_model = "odometry"``, seeds 0 to 4, against the corrected poses; the sensor model
clips ranges at its 10 m):

=================  ===========  ========  ======  =======  ================  ===============  =========
log, beams clear   map (cells)  occupied  free    unknown  returns near occ  replay RMSE (m)  runs lost
=================  ===========  ========  ======  =======  ================  ===============  =========
Intel, nothing     814 x 761    2.04 %    32.1 %  65.8 %   94.6 %            0.122 +- 0.009   2 of 5
Intel, up to 5 m   849 x 810    1.78 %    29.2 %  69.0 %   93.1 %            0.128 +- 0.010   4 of 5
Intel, up to 10 m  943 x 899    1.33 %    24.8 %  73.9 %   91.7 %            0.126 +- 0.007   4 of 5
Intel, up to 20 m  1272 x 1223  0.65 %    17.5 %  81.8 %   90.2 %            0.129 +- 0.009   3 of 5
ACES, nothing      1182 x 1177  0.82 %    19.2 %  79.9 %   88.6 %            0.087 +- 0.002   0 of 5
ACES, up to 10 m   1193 x 1193  0.78 %    19.1 %  80.1 %   88.0 %            0.088 +- 0.001   0 of 5
ACES, up to 20 m   1384 x 1405  0.56 %    14.2 %  85.3 %   87.7 %            0.087 +- 0.001   0 of 5
=================  ===========  ========  ======  =======  ================  ===============  =========

("returns near occ": the share of in-range endpoints within one cell of an occupied cell; "lost": the error above
0.5 m for over a second, which with the Intel log's scans about 2 s apart is one bad scan.) Clearing erases walls
that other scans saw (in the Intel lab's north-east rooms most of all), so that fewer returns land on the map's
walls and the filter does no better. By default no-return beams are left out of the map
(``clear_no_return_m = 0``); ``--clear-no-return M`` lets them clear free space up to ``M`` metres.
"""

from __future__ import annotations

import dataclasses
import math
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from experiments.carmen.clock import NANOSECONDS
from experiments.carmen.log import (
    FRONT_LASERS,
    CarmenFormatError,
    CarmenLog,
    LaserMessage,
    Odometry,
    Param,
    TruePose,
)
from experiments.carmen.mapping import build_map, endpoints_near_occupied, robot_path, save_map_server, scan_beams
from experiments.carmen.odometry import rebuild_odometry
from localization.geometry import compose, relative

DEFAULT_RESOLUTION_M = 0.05
DEFAULT_CLEAR_NO_RETURN_M = 0.0
OLD_LASER_MAX_RANGE_M = 80.0
"""CARMEN's maximum range for FLASER and RLASER lines, which carry none (readlog.c)."""
SATURATION_MIN_COUNT = 10
SATURATION_RATIO = 10.0
LASER_OFFSET_PARAM = "robot_frontlaser_offset"
MOUNT_TOLERANCE_M = 0.01
"""How far, m, a laser line's mount may be from the log's median mount, or the PARAM offset from it, without a
warning (the lines print poses to the millimetre or finer)."""
LASER_MAX_PARAM = "robot_front_laser_max"
WHERE_SHOWN = 5
"""How many line numbers a warning lists."""
REPEATED_STAMPS_WARN_FRACTION = 0.5
"""The share of the clock's stamps that repeat the one before above which an import warns that the log's time axis
is not trustworthy: more than half of its messages then get a time that the clock made up rather than one of the log
(:mod:`experiments.carmen.clock`, rule 2). The Intel lab log has 18 % (2,459 of 13,631: its six-digit stamps and its
bursts), the ACES log none, a log whose stamps are all 0 all but the first."""


@dataclass(frozen=True)
class ImportSummary:
    """What an import wrote and found (counts of the log's lines or of the bag's messages).

    ``odometry_lines`` are the ODOM lines that move the odometry, ``resets`` the others; ``duration_s`` spans the
    bag's messages; ``path_length_m`` is the reference trajectory's, scan to scan; ``map_fractions`` are of the
    map's cells (occupied, free, unknown); ``endpoints_near_occupied`` is the fraction of in-range beam endpoints
    within one cell of an occupied cell.
    """

    log: Path
    bag: Path
    map_yaml: Path
    scans: int
    odometry_lines: int
    odometry_messages: int
    resets: int
    duration_s: float
    path_length_m: float
    backward_stamps: int
    repeated_stamps: int
    max_stamp_shift_s: float
    max_range_m: float
    max_range_source: str
    no_return_fraction: float
    laser_mount: tuple[float, float, float]
    reference: str
    clear_no_return_m: float
    map_size: tuple[int, int]
    resolution: float
    map_fractions: tuple[float, float, float]
    endpoints_near_occupied: float
    skipped: dict[str, int] = field(default_factory=dict)
    warnings: tuple[str, ...] = ()

    def lines(self):
        """The summary as a few lines of text, for the terminal."""
        width, height = self.map_size
        occupied, free, unknown = (100 * f for f in self.map_fractions)
        skipped = ", ".join(f"{count} {name}" for name, count in sorted(self.skipped.items())) or "none"
        return [
            f"{self.log.name}: {self.scans} scans, {self.odometry_lines + self.resets} ODOM lines ({self.resets} of "
            f"them resets to the corrected pose) -> {self.odometry_messages} odometry messages over "
            f"{self.duration_s:.1f} s",
            f"reference: {self.reference}; trajectory {self.path_length_m:.1f} m; stamps: {self.backward_stamps} "
            f"backwards, {self.repeated_stamps} repeated, moved by {self.max_stamp_shift_s:.3f} s at most",
            f"laser: max range {self.max_range_m:g} m ({self.max_range_source}), {100 * self.no_return_fraction:.1f} % "
            f"of readings without a return, mounted {self.laser_mount[0]:g} m ahead of base_link, "
            f"{self.laser_mount[1]:g} m to its left, turned {math.degrees(self.laser_mount[2]):g} deg",
            f"map {width} x {height} cells at {self.resolution:g} m ({width * self.resolution:.1f} m x "
            f"{height * self.resolution:.1f} m): {occupied:.1f} % occupied, {free:.1f} % free, {unknown:.1f} % "
            f"unknown; {100 * self.endpoints_near_occupied:.1f} % of returns within one cell of an occupied cell; "
            f"no-return beams clear {self.clear_no_return_m:g} m",
            f"skipped message types: {skipped}",
        ]


def import_carmen(
    log_path,
    out_dir,
    resolution=DEFAULT_RESOLUTION_M,
    clear_no_return_m=DEFAULT_CLEAR_NO_RETURN_M,
    progress=None,
):
    """Make a replayable dataset of a CARMEN log: ``out_dir/bag`` and ``out_dir/map.yaml`` with ``map.pgm``.

    Parameters
    ----------
    log_path : path
        The CARMEN log, gzip-compressed or plain.
    out_dir : path
        Folder to write into (created if missing); its ``bag``, ``map.yaml`` and ``map.pgm`` must not exist.
    resolution : float
        Map cell size, metres.
    clear_no_return_m : float
        How far a beam without a return clears free space, metres; 0 leaves such beams out of the map.
    progress : callable, optional
        ``progress(stage, done, total)`` with stage ``"read"`` (kilobytes of the file) or ``"write"``
        (messages).

    Returns
    -------
    ImportSummary

    Raises
    ------
    CarmenFormatError
        For a file that is not a CARMEN log, a malformed line, or a log without front-laser or ODOM lines; nothing
        is written then.
    FileExistsError
        If the bag or the map files already exist.
    ValueError
        For a resolution that is not positive, or a negative clearing distance.
    """
    log_path, out_dir = Path(log_path), Path(out_dir)
    if not (math.isfinite(resolution) and resolution > 0):
        raise ValueError(f"resolution must be a positive number of metres, got {resolution}")
    if not (math.isfinite(clear_no_return_m) and clear_no_return_m >= 0):
        raise ValueError(f"the no-return clearing distance must be 0 or more metres, got {clear_no_return_m}")
    bag_dir, map_yaml = out_dir / "bag", out_dir / "map.yaml"
    for path in (bag_dir, map_yaml, map_yaml.with_suffix(".pgm")):
        if path.exists():
            raise FileExistsError(f"{path}: already exists; import into a new folder")

    log = CarmenLog(log_path)
    kilobytes = math.ceil(log.size / 1000)
    report = None if progress is None else (lambda done: progress("read", math.ceil(done / 1000), kilobytes))
    records = [r for r in log.records(report) if isinstance(r, (Param, Odometry, TruePose, LaserMessage))]
    params = {r.name: r for r in records if isinstance(r, Param)}
    scans = _front_scans(log_path, records, log.skipped)
    try:
        odometry = rebuild_odometry(records)
    except ValueError as exc:
        raise CarmenFormatError(log_path, records[-1].line, f"expected ODOM lines ({exc})") from None
    scans, reference = _reference_poses(log_path, records, scans, odometry)
    max_range, max_range_source = _max_range(log_path, scans, params)
    max_ranges = np.array([max_range if s.max_range is None else s.max_range for s in scans])
    mount, mount_warnings = _laser_mount(log_path, scans, params)

    angles = [s.angle_min + s.angle_increment * np.arange(s.ranges.size) for s in scans]
    laser_poses = np.array([s.laser_pose for s in scans])
    ranges = [s.ranges for s in scans]
    returns = scan_beams(laser_poses, ranges, angles, max_ranges, 0.0)
    beams = (
        returns if clear_no_return_m == 0 else scan_beams(laser_poses, ranges, angles, max_ranges, clear_no_return_m)
    )
    robot = np.array([s.robot_pose for s in scans])
    grid = build_map(beams, resolution, robot_path(robot, laser_poses)).grid(name=str(map_yaml))

    out_dir.mkdir(parents=True, exist_ok=True)
    save_map_server(grid, map_yaml)
    _write_bag(bag_dir, odometry, scans, max_ranges, mount, progress)

    readings = np.concatenate(ranges)
    clock = odometry.clock
    duration_s = float(odometry.stamps_ns[-1] - odometry.stamps_ns[0]) / NANOSECONDS
    warnings = [
        *mount_warnings,
        *_clock_warnings(log_path, odometry, duration_s),
        *_rear_laser_notes(log_path, records),
    ]
    if log.cut_off_line is not None:
        warnings.append(f"{log_path}:{log.cut_off_line}: the file ends in the middle of this line, left out")
    cells = grid.occupied.size
    occupied = int(grid.occupied.sum())
    free = int(grid.known.sum()) - occupied
    return ImportSummary(
        log=log_path,
        bag=bag_dir,
        map_yaml=map_yaml,
        scans=len(scans),
        odometry_lines=odometry.odometry_lines,
        odometry_messages=len(odometry.stamps_ns),
        resets=odometry.resets,
        duration_s=duration_s,
        path_length_m=float(np.sum(np.hypot(*np.diff(robot[:, :2], axis=0).T))),
        backward_stamps=int(clock.backward.size),
        repeated_stamps=clock.repeated,
        max_stamp_shift_s=clock.max_shift_s,
        max_range_m=max_range,
        max_range_source=max_range_source,
        no_return_fraction=float(np.mean(readings >= np.repeat(max_ranges, [r.size for r in ranges]))),
        laser_mount=mount,
        reference=reference,
        clear_no_return_m=float(clear_no_return_m),
        map_size=(grid.width, grid.height),
        resolution=float(resolution),
        map_fractions=(occupied / cells, free / cells, (cells - occupied - free) / cells),
        endpoints_near_occupied=endpoints_near_occupied(grid, returns.ends),
        skipped=dict(log.skipped),
        warnings=tuple(warnings),
    )


def _front_scans(log_path, records, skipped):
    """The front laser's scans; the log must have some, and of one message type only. A refusal names the other
    laser lines the log has (``skipped``: the reader's count of the lines it does not read)."""
    scans = [r for r in records if isinstance(r, LaserMessage) and r.front]
    if not scans:
        last = records[-1].line if records else 1
        others = Counter(r.message for r in records if isinstance(r, LaserMessage))
        others.update({name: count for name, count in skipped.items() if name.startswith("RAWLASER")})
        found = ", ".join(f"{count} {name}" for name, count in sorted(others.items()))
        why = f" (only {found} lines: the rear laser's, or raw lines without a pose to map them from)" if found else ""
        raise CarmenFormatError(
            log_path, last, f"expected front-laser lines ({' or '.join(FRONT_LASERS)}), found none{why}"
        )
    mixed = next((s for s in scans if s.message != scans[0].message), None)
    if mixed is not None:
        raise CarmenFormatError(
            log_path,
            mixed.line,
            f"expected {scans[0].message} lines only for the front laser, as from line {scans[0].line}; a log with "
            f"both {scans[0].message} and {mixed.message} would put one laser twice on /scan",
        )
    return scans


def _number_param(log_path, params, name, default):
    """A PARAM's value as a finite number, or ``default`` when the log does not set it."""
    param = params.get(name)
    if param is None:
        return default
    try:
        value = float(param.value)
    except ValueError:
        value = math.nan
    if not math.isfinite(value):
        raise CarmenFormatError(log_path, param.line, f"PARAM {name}: expected a number of metres, got {param.value!r}")
    return value


def _reference_poses(log_path, records, scans, odometry):
    """The scans with the poses to map and score against, and where those come from (the rule in the module
    docstring)."""
    samples = odometry.poses[np.isin(odometry.stamps_ns, odometry.clock.times_ns), :2]  # the log's, not the cuts'
    step = float(np.max(np.hypot(*np.diff(samples, axis=0).T), initial=0.0))
    at_scans = odometry.poses[np.searchsorted(odometry.stamps_ns, odometry.scan_stamps_ns), :2]
    apart = float(np.max(np.hypot(*(np.array([s.robot_pose[:2] for s in scans]) - at_scans).T)))
    if odometry.resets >= len(scans) or apart > step + MOUNT_TOLERANCE_M:
        return scans, "the laser lines' corrected poses"
    if any(isinstance(r, TruePose) for r in records):
        return _at_true_poses(records, scans), "TRUEPOS lines"
    raise CarmenFormatError(
        log_path,
        scans[0].line,
        f"expected corrected poses or TRUEPOS lines: every laser line's robot pose is the odometry's (within "
        f"{apart:.3f} m, an ODOM step being up to {step:.3f} m): a raw log has no reference to score a filter "
        "against, and a map of its odometry drifts with it; use the log's SLAM-corrected version",
    )


def _at_true_poses(records, scans):
    """``scans`` with the true robot and laser poses of the log's TRUEPOS lines (the rule in the module docstring)."""
    front = {id(s) for s in scans}
    truth = next(r for r in records if isinstance(r, TruePose))
    moved = []
    for record in records:
        if isinstance(record, TruePose):
            truth = record
        elif id(record) in front:
            robot = compose(truth.pose, relative(truth.odometry_pose, record.robot_pose))
            laser = compose(robot, relative(record.robot_pose, record.laser_pose))
            moved.append(dataclasses.replace(record, robot_pose=robot, laser_pose=laser))
    return moved


def _laser_mount(log_path, scans, params):
    """The front laser's mount on the robot, ``(x, y, yaw)`` (m, m, rad), from the laser lines (the rule in the
    module docstring), and the warnings of lines and PARAM that disagree with it."""
    mounts = relative(np.array([s.robot_pose for s in scans]), np.array([s.laser_pose for s in scans]))
    x, y = (float(v) for v in np.median(mounts[:, :2], axis=0))
    yaw = float(np.arctan2(np.median(np.sin(mounts[:, 2])), np.median(np.cos(mounts[:, 2]))))
    warnings = []
    apart = np.hypot(mounts[:, 0] - x, mounts[:, 1] - y)
    worst = int(np.argmax(apart))
    if apart[worst] > MOUNT_TOLERANCE_M:
        warnings.append(
            f"{log_path}:{scans[worst].line}: the laser lines do not show one mount: this one puts the laser "
            f"{apart[worst]:.3f} m from where the median of the {len(scans)} scans does ({x:g} m ahead, {y:g} m left)"
        )
    param = _number_param(log_path, params, LASER_OFFSET_PARAM, None)
    if param is not None and abs(param - x) > MOUNT_TOLERANCE_M:
        warnings.append(
            f"{log_path}:{params[LASER_OFFSET_PARAM].line}: PARAM {LASER_OFFSET_PARAM} puts the laser {param:g} m "
            f"ahead, the laser lines {x:g} m: the lines' mount is used, as the map is built from their laser poses"
        )
    return (x, y, yaw), warnings


def _max_range(log_path, scans, params):
    """The maximum range of the log's FLASER lines, and where it comes from (the rule in the module docstring)."""
    if scans[0].max_range is not None:
        ranges = sorted({s.max_range for s in scans})
        return float(ranges[-1]), "from the laser lines"
    if LASER_MAX_PARAM in params:
        value = _number_param(log_path, params, LASER_MAX_PARAM, OLD_LASER_MAX_RANGE_M)
        return value, f"PARAM {LASER_MAX_PARAM}"
    readings = np.concatenate([s.ranges for s in scans])
    largest = float(readings.max())
    at_largest = int(np.sum(readings == largest))
    below = int(np.sum((readings >= largest - 1.0) & (readings < largest)))
    if at_largest >= SATURATION_MIN_COUNT and at_largest >= SATURATION_RATIO * below:
        return largest, f"the log's saturation value: {at_largest} readings, {below} in the metre below"
    return OLD_LASER_MAX_RANGE_M, "CARMEN's assumption for FLASER lines"


def _clock_warnings(log_path, odometry, duration_s):
    """Warnings of stamps that go backwards, and of a share of repeated stamps above
    :data:`REPEATED_STAMPS_WARN_FRACTION` (the bag spanning ``duration_s``)."""
    clock = odometry.clock
    warnings = []
    if clock.backward.size:
        lines = odometry.clock_lines[clock.backward]
        shown = ", ".join(str(line) for line in lines[:WHERE_SHOWN]) + (", ..." if lines.size > WHERE_SHOWN else "")
        warnings.append(
            f"{log_path}: {lines.size} stamps go backwards (lines {shown}) and {clock.repeated} repeat the previous "
            f"one; the messages keep their file order on the closest monotonic clock, which moves a stamp by "
            f"{clock.max_shift_s:.3f} s at most (line {odometry.clock_lines[clock.max_shift_index]})"
        )
    stamps = clock.times_ns.size
    if clock.repeated > REPEATED_STAMPS_WARN_FRACTION * stamps:
        rises = stamps - 1 - clock.repeated - clock.backward.size
        step = f"{clock.step_ns / NANOSECONDS:g} s after the one before"
        spacing = f"at most {step} (the stamps' median positive step)" if rises else f"{step} (they never increase)"
        warnings.append(
            f"{log_path}: {clock.repeated} of {stamps} stamps ({100 * clock.repeated / stamps:.1f} %) repeat the one "
            f"before, so the log's time axis is not trustworthy: the clock put each repeat {spacing}; the bag spans "
            f"{duration_s:.3f} s"
        )
    return warnings


def _rear_laser_notes(log_path, records):
    rear = sum(isinstance(r, LaserMessage) and not r.front for r in records)
    return [f"{log_path}: {rear} rear-laser lines are not written (the filter reads one laser)"] if rear else []


def _write_bag(bag_dir, odometry, scans, max_ranges, mount, progress):
    """Write the bag's messages in time order (odometry first where a scan shares its stamp); the laser ``mount``'s
    offsets in the static transform, its turn in the scans' angles."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    from experiments.bags import TOPICS, _Messages, _typestore

    store = _typestore()
    build = _Messages(store)
    topics = {key: TOPICS[key] for key in ("scan", "odom", "tf", "truth", "tf_static")}
    total = 2 * len(odometry.stamps_ns) + 2 * len(scans) + 1
    with Writer(bag_dir, version=8, storage_plugin=StoragePlugin.MCAP) as writer:
        connections = {key: writer.add_connection(t, m, typestore=store) for key, (t, m) in topics.items()}
        written = 0

        def write(key, stamp_ns, message):
            nonlocal written
            writer.write(connections[key], int(stamp_ns), store.serialize_cdr(message, topics[key][1]))
            written += 1
            if progress is not None and (written % 2000 == 0 or written == total):
                progress("write", written, total)

        first = odometry.stamps_ns[0] / NANOSECONDS
        write("tf_static", odometry.stamps_ns[0], build.transforms(first, [("base_link", "laser", (*mount[:2], 0.0))]))
        scan_at = 0
        for stamp_ns, pose, twist in zip(odometry.stamps_ns, odometry.poses, odometry.twists, strict=True):
            stamp = stamp_ns / NANOSECONDS
            write("odom", stamp_ns, build.odometry(stamp, "odom", "base_link", pose, twist=twist))
            write("tf", stamp_ns, build.transforms(stamp, [("odom", "base_link", pose)]))
            while scan_at < len(scans) and odometry.scan_stamps_ns[scan_at] == stamp_ns:
                scan, max_range = scans[scan_at], max_ranges[scan_at]
                write("truth", stamp_ns, build.odometry(stamp, "map", "base_link", scan.robot_pose))
                geometry = SimpleNamespace(
                    stamp=stamp,
                    angle_min=scan.angle_min + mount[2],
                    angle_increment=scan.angle_increment,
                    time_increment=0.0,
                    range_min=0.0,
                    range_max=max_range,
                )
                write("scan", stamp_ns, build.scan(geometry, np.where(scan.ranges >= max_range, np.inf, scan.ranges)))
                scan_at += 1
