"""CARMEN logs: the strict reader, the raw odometry of a corrected log, the clock, the map, the bag and the CLI."""

from __future__ import annotations

import gzip
import json
import math
from pathlib import Path

import numpy as np
import pytest

from experiments.bags import replay_bag
from experiments.carmen import CarmenFormatError, import_carmen
from experiments.carmen.clock import monotonic_clock
from experiments.carmen.log import CarmenLog, LaserMessage, Odometry
from experiments.carmen.mapping import Beams, build_map, robot_path
from experiments.carmen.odometry import rebuild_odometry
from experiments.cli import EXIT_OK, EXIT_USAGE, main
from experiments.metrics import path_length
from experiments.real_benchmark import find_logs, prepare_log, run_real_benchmark
from localization.config import FilterConfig
from localization.geometry import compose, integrate_twist, relative
from localization.map import OccupancyGrid

DATA = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "carmen"  # ../shared, as for the maps
NO_RETURN = 81.83
ROOM = np.array(
    [
        # The walls of a 6 m x 4 m room centred on the origin, and a 0.5 m x 0.7 m pillar, as segments x0 y0 x1 y1.
        [-3.0, -2.0, 3.0, -2.0],
        [3.0, -2.0, 3.0, 2.0],
        [3.0, 2.0, -3.0, 2.0],
        [-3.0, 2.0, -3.0, -2.0],
        [0.5, 0.5, 1.0, 0.5],
        [1.0, 0.5, 1.0, 1.2],
        [1.0, 1.2, 0.5, 1.2],
        [0.5, 1.2, 0.5, 0.5],
    ]
)
FLASER_ANGLES = -np.pi / 2 + np.radians(np.arange(180))
ZERO_STAMPS_WARNING = (
    "28 of 29 stamps (96.6 %) repeat the one before, so the log's time axis is not trustworthy: the clock put each "
    "repeat 0.001 s after the one before (they never increase); the bag spans 0.028 s"
)
"""The import's warning for ``corrected_log`` of 8 poses stamped 0: 1 + 4 x 7 odometry stamps (each scan shares its
last one's), 28 repeats spread 1 ms apart."""


def room_ranges(pose, angles=FLASER_ANGLES):
    """Ranges (m) from ``pose`` to the room's walls along ``angles``: the nearest segment each ray crosses."""
    heading = pose[2] + angles
    d = np.column_stack([np.cos(heading), np.sin(heading)])[:, None, :]
    a, b = ROOM[None, :, :2], ROOM[None, :, 2:]
    e = b - a
    w = a - pose[:2]
    denominator = d[..., 0] * e[..., 1] - d[..., 1] * e[..., 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (w[..., 0] * e[..., 1] - w[..., 1] * e[..., 0]) / denominator
        u = (w[..., 0] * d[..., 1] - w[..., 1] * d[..., 0]) / denominator
    t = np.where((t > 0) & (u >= 0) & (u <= 1), t, np.inf)
    return t.min(axis=1)


def flaser(pose, stamp, ranges):
    readings = " ".join(f"{r:.3f}" for r in ranges)
    x, y, theta = pose
    return f"FLASER {len(ranges)} {readings} {x:.6f} {y:.6f} {theta:.6f} {x:.6f} {y:.6f} {theta:.6f} {stamp} h {stamp}"


def odom(pose, stamp):
    return f"ODOM {pose[0]:.6f} {pose[1]:.6f} {pose[2]:.6f} 0 0 0 {stamp} h {stamp}"


def corrected_log(truth, stamps, drift=(1.03, 0.0, 0.02), odometry_per_scan=4, dropout_every=23):
    """The lines of a corrected log of a robot at poses ``truth`` ``(S, 3)`` scanning ``ROOM`` at ``stamps``.

    Between scans the odometry measures each true step scaled by ``drift`` (x scale, y offset, extra heading per
    step), continuing from the corrected pose of the scan before, as in the Radish corrected logs; every
    ``dropout_every``-th beam has no return.
    """
    lines = ["# synthetic corrected log", "PARAM robot_frontlaser_offset 0.0 nohost 0", odom(truth[0], stamps[0])]
    for k, pose in enumerate(truth):
        if k > 0:
            step = relative(truth[k - 1], pose)
            measured = np.array([step[0] * drift[0], step[1] + drift[1], step[2] + drift[2]])
            odometry = truth[k - 1]
            for j in range(1, odometry_per_scan + 1):
                odometry = compose(truth[k - 1], measured * j / odometry_per_scan)
                t = stamps[k - 1] + (stamps[k] - stamps[k - 1]) * j / odometry_per_scan
                lines.append(odom(odometry, round(t, 6)))
        ranges = room_ranges(pose)
        ranges[::dropout_every] = NO_RETURN
        lines += [flaser(pose, stamps[k], ranges), odom(pose, 0), "NEFF 12.5"]
    return lines


def write_log(path, lines, compress=False):
    text = "\n".join(lines) + "\n"
    if compress:
        with gzip.open(path, "wt") as stream:
            stream.write(text)
    else:
        path.write_text(text)
    return path


def loop_poses(count):
    """A loop around the pillar, inside the room: ``(count, 3)`` poses, heading along the path."""
    s = np.linspace(0.0, 2 * np.pi, count, endpoint=False)
    x, y = 0.6 + 1.8 * np.cos(s), 0.2 + 1.2 * np.sin(s)
    return np.column_stack([x, y, s + np.pi / 2])


def test_the_reader_yields_typed_records_with_the_lasers_geometry(tmp_path):
    ranges_180 = " ".join(["2.5"] * 180)
    lines = [
        "# message formats defined: PARAM SYNC ODOM FLASER RLASER TRUEPOS",
        "PARAM robot_frontlaser_offset 0.25 nohost 0",
        "ODOM 1 2 3.5 0.1 0.2 0.3 10.5 host 10.6",
        "NEFF 15",
        f"FLASER 180 {ranges_180} 1 2 0.5 1.1 2.1 0.6 11.0 host 11.0",
        "ROBOTLASER1 0 -2.0 4.0 0.01 30.0 0.01 0 3 1.0 2.0 3.0 0 0.5 0.5 0.1 0.4 0.4 0.0 0 0 0 0 0 12.0 h 12.0",
        "TRUEPOS 1 1 0 1 1 0 12.5 h 12.5",
    ]
    log = CarmenLog(write_log(tmp_path / "small.log.gz", lines, compress=True))
    records = list(log.records())
    assert [type(r).__name__ for r in records] == ["Param", "Odometry", "LaserMessage", "LaserMessage", "TruePose"]
    param, odometry, old, new, _ = records
    assert (param.line, param.name, param.value) == (2, "robot_frontlaser_offset", "0.25")
    assert odometry.line == 3 and odometry.stamp == 10.5
    np.testing.assert_allclose(odometry.pose, [1.0, 2.0, 3.5 - 2 * np.pi])  # headings wrapped to [-pi, pi)
    # An FLASER of 180 readings: CARMEN's 1 degree from -90 degrees, no maximum range of its own.
    assert old.front and old.angle_min == -np.pi / 2 and old.angle_increment == pytest.approx(np.pi / 180)
    assert old.max_range is None and old.ranges.shape == (180,) and old.stamp == 11.0
    np.testing.assert_allclose(old.robot_pose, [1.1, 2.1, 0.6])
    assert (new.angle_min, new.angle_increment, new.max_range) == (-2.0, 0.01, 30.0)
    np.testing.assert_allclose(new.ranges, [1.0, 2.0, 3.0])
    np.testing.assert_allclose(new.laser_pose, [0.5, 0.5, 0.1])
    assert log.skipped == {"NEFF": 1}


@pytest.mark.parametrize(
    ("count", "first_deg", "last_deg"),
    [
        (181, -90, 90),
        (180, -90, 89),
        (361, -90, 90),
        (360, -90, 89.5),
        (401, -50, 50),
        (400, -50, 49.75),
        (101, -50, 50),
        (201, -50, 50),
        (7, -90, 90),
    ],
)
def test_an_old_laser_lines_beams_follow_the_sick_mode_its_count_of_readings_tells(
    tmp_path, count, first_deg, last_deg
):
    # A 100-degree SICK scan (401 readings at 0.25 degree) starts at -50 degrees, not at CARMEN's reader's -90.
    path = write_log(tmp_path / "old.log", [flaser((0.0, 0.0, 0.0), 1.0, [2.0] * count)])
    (scan,) = CarmenLog(path).records()
    assert scan.angle_min == pytest.approx(np.radians(first_deg), abs=1e-12)
    assert scan.angle_min + (count - 1) * scan.angle_increment == pytest.approx(np.radians(last_deg), abs=1e-12)


@pytest.mark.parametrize(
    ("content", "line", "expected"),
    [
        ("Some notes about the data set.\nNot a log.\n", 1, "expected a CARMEN message, an upper-case message name"),
        ("ODOM 0 0 0 0 0 0 1 h 1\nFLASER 180 1.0 2.0 3.0\n", 2, "FLASER: expected 190 fields (num_readings, 180"),
        ("ODOM 0 0 0 0 0 0 1 h 1\nODOM 0 abc 0 0 0 0 2 h 2\n", 2, "ODOM: field 2 (x y theta): expected a finite num"),
        ("ODOM 0 0 0 0 0 0 1 h 1\nODOM 0 0 0 0 0 0 nan h 2\n", 2, "field 7 (ipc_timestamp): expected a finite number"),
        ("# only comments\n", 1, "expected CARMEN messages (ODOM, FLASER, ...), found none"),
    ],
)
def test_a_bad_file_names_the_line_and_what_was_expected_before_writing(tmp_path, content, line, expected):
    path = tmp_path / "bad.log"
    path.write_text(content)
    with pytest.raises(CarmenFormatError) as error:
        import_carmen(path, tmp_path / "out")
    assert str(error.value).startswith(f"{path}:{line}: ") and expected in str(error.value)
    assert (error.value.path, error.value.line) == (path, line)
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize("compress", [False, True])
def test_a_byte_that_is_not_utf8_is_reported_on_its_line(tmp_path, compress):
    good = b"ODOM 0 0 0 0 0 0 1 host 1\n" * 600  # 15 kB: past the first block the file is read in
    data = good + b"ODOM 0 0 0 0 0 0 2 pipp\xf6 2\n" + good
    path = tmp_path / "latin1.log"
    path.write_bytes(gzip.compress(data) if compress else data)
    with pytest.raises(CarmenFormatError) as error:
        list(CarmenLog(path).records())
    assert str(error.value) == (
        f"{path}:601: expected text (a CARMEN log), found a byte that is not UTF-8 text: 0xf6 at column 24"
    )


def test_a_last_line_cut_off_by_the_end_of_the_file_is_left_out_with_a_warning(tmp_path):
    lines = corrected_log(loop_poses(8), 10.0 + np.arange(8))
    cut = lines[-3][:40]  # the last scan's FLASER line, cut in its readings, with no end of line
    path = tmp_path / "cut.log"
    path.write_text("\n".join([*lines[:-3], cut]))
    log = CarmenLog(path)
    records = list(log.records())
    assert log.cut_off_line == len(lines) - 2 and records[-1].line == len(lines) - 3
    summary = import_carmen(path, tmp_path / "out")
    assert summary.scans == 7
    assert summary.warnings[-1] == f"{path}:{len(lines) - 2}: the file ends in the middle of this line, left out"
    # A gzip stream that ends before its end marker: its complete lines are kept, the line it ends in is cut.
    whole = gzip.compress(("\n".join(lines) + "\n").encode())
    short = tmp_path / "short.log.gz"
    short.write_bytes(whole[: len(whole) * 2 // 3])
    log = CarmenLog(short)
    records = list(log.records())
    assert log.cut_off_line == records[-1].line + 1 and 10 < records[-1].line < len(lines)
    # A malformed line that is not the last one still stops the read.
    path.write_text("\n".join([*lines[:-3], cut, *lines[-2:]]) + "\n")
    with pytest.raises(CarmenFormatError, match=rf"cut.log:{len(lines) - 2}: FLASER: expected 190 fields"):
        list(CarmenLog(path).records())


def test_a_log_without_a_front_laser_or_with_two_kinds_is_refused(tmp_path):
    odometry = odom((0.0, 0.0, 0.0), 1.0)
    with pytest.raises(CarmenFormatError, match=r"no_laser.log:1: expected front-laser lines .*, found none$"):
        import_carmen(write_log(tmp_path / "no_laser.log", [odometry]), tmp_path / "a")
    rear = "RLASER 3 1.0 2.0 3.0 0 0 3.14 0 0 0 2.0 h 2.0"
    raw = "RAWLASER1 0 -1.0 2.0 1.0 30.0 0.01 0 3 1.0 2.0 3.0 0 2.5 h 2.5"
    with pytest.raises(CarmenFormatError) as error:
        import_carmen(write_log(tmp_path / "other.log", [odometry, rear, raw, raw]), tmp_path / "c")
    assert str(error.value).endswith(
        "other.log:2: expected front-laser lines (FLASER or ROBOTLASER1), found none (only 2 RAWLASER1, 1 RLASER "
        "lines: the rear laser's, or raw lines without a pose to map them from)"
    )
    robot_laser = "ROBOTLASER1 0 -1.0 2.0 1.0 30.0 0.01 0 3 1.0 2.0 3.0 0 0 0 0 0 0 0 0 0 0 0 0 3.0 h 3.0"
    lines = [odometry, flaser((0.0, 0.0, 0.0), 2.0, [1.0] * 180), robot_laser]
    with pytest.raises(CarmenFormatError, match=r"mixed.log:3: expected FLASER lines only"):
        import_carmen(write_log(tmp_path / "mixed.log", lines), tmp_path / "b")


def test_the_raw_odometry_continues_across_the_reset_to_the_corrected_pose(tmp_path):
    corrected = np.array([1.2, 0.1, np.pi / 2 + 0.1])
    lines = [
        odom((0.0, 0.0, 0.0), 1.0),
        odom((1.0, 0.0, np.pi / 2), 2.0),
        flaser(corrected, 2.0, [1.0] * 180),
        odom(corrected, 0),  # the reset: the corrected pose, stamp 0
        "NEFF 10",
        odom(compose(corrected, [0.25, 0.0, 0.0]), 1.9),  # stamped before the scan
        odom(compose(corrected, [0.5, 0.0, 0.0]), 3.0),
        flaser((1.0, 0.7, np.pi / 2), 3.0, [1.0] * 180),
    ]
    records = list(CarmenLog(write_log(tmp_path / "reset.log", lines)).records())
    raw = rebuild_odometry(r for r in records if isinstance(r, (Odometry, LaserMessage)))
    assert (raw.odometry_lines, raw.resets, len(raw.scans)) == (4, 1, 2)
    # By hand: after (1, 0) facing +y, the odometry moves 0.5 m straight ahead, never by the 0.22 m correction.
    at_scans = raw.poses[np.searchsorted(raw.stamps_ns, raw.scan_stamps_ns)]
    np.testing.assert_allclose(at_scans, [[1.0, 0.0, np.pi / 2], [1.0, 0.5, np.pi / 2]], atol=1e-5)
    # Stamps 1, 2, (scan 2), 1.9, 3: the late 2.0 and the early 1.9 pool at 1.95, the second spread toward 3.
    assert raw.clock.backward.tolist() == [2] and raw.clock_lines[2] == 6
    np.testing.assert_allclose(raw.scan_stamps_ns / 1e9, [1.95, 3.0])
    assert np.all(np.diff(raw.stamps_ns) > 0) and np.all(np.diff(raw.stamps_ns) <= 0.25e9 + 1)
    # Each message's twist, integrated from the previous message's stamp, lands on its pose.
    dt = np.diff(raw.stamps_ns) / 1e9
    moved = [compose(p, integrate_twist(*v, t)) for p, v, t in zip(raw.poses[:-1], raw.twists[1:], dt, strict=True)]
    np.testing.assert_allclose(moved, raw.poses[1:], atol=1e-9)


def test_the_clock_pools_a_late_stamp_and_spreads_ties_over_the_next_interval():
    clock = monotonic_clock([0.0, 1.0, 2.6, 2.0, 3.0, 4.0])
    # Isotonic fit 0, 1, 2.3, 2.3, 3, 4; the tie spread over the 0.7 s to the next time.
    np.testing.assert_allclose(clock.times_ns / 1e9, [0.0, 1.0, 2.3, 2.65, 3.0, 4.0])
    assert clock.backward.tolist() == [3] and clock.repeated == 0
    assert clock.max_shift_s == pytest.approx(0.65) and clock.max_shift_index == 3
    # Repeated stamps: spread toward the next time, over no more than their count of typical (1 s) intervals.
    ties = monotonic_clock([0.0, 1.0, 1.0, 1.0, 5.0, 6.0, 7.0])
    np.testing.assert_allclose(ties.times_ns / 1e9, [0.0, 1.0, 2.0, 3.0, 5.0, 6.0, 7.0])
    assert ties.repeated == 2 and ties.backward.size == 0


@pytest.mark.parametrize(
    ("stamps", "warning"),
    [
        ([0] * 8, ZERO_STAMPS_WARNING),
        # The odometry between two scans of equal stamps repeats 4 times: 20 of 33 repeat; the other steps 0.25 s.
        (
            [0, 0, 0, 1, 1, 2, 2, 3, 3],
            "20 of 33 stamps (60.6 %) repeat the one before, so the log's time axis is not trustworthy: the clock put "
            "each repeat at most 0.25 s after the one before (the stamps' median positive step); the bag spans "
            "4.000 s",
        ),
        ([0, 0, 1, 1, 2, 2, 3, 3, 4], None),  # 16 of 33 (48.5 %): under half, no warning
    ],
    ids=["all 0", "60 % repeated", "48 % repeated"],
)
def test_mostly_repeated_stamps_warn_that_the_time_axis_is_not_the_logs(tmp_path, stamps, warning):
    log = write_log(tmp_path / "flat.log", corrected_log(loop_poses(len(stamps)), np.array(stamps, dtype=float)))
    summary = import_carmen(log, tmp_path / "flat")
    assert summary.warnings == (() if warning is None else (f"{log}: {warning}",))


def test_the_map_of_a_room_has_its_walls_and_free_space(tmp_path):
    poses = loop_poses(24)
    log = write_log(tmp_path / "room.log", corrected_log(poses, 100.0 + np.arange(24)))
    summary = import_carmen(log, tmp_path / "room")
    grid = OccupancyGrid.from_yaml(tmp_path / "room" / "map.yaml")
    assert (grid.width, grid.height) == summary.map_size and grid.resolution == 0.05
    # On each wall and on the pillar's faces in view, a cell at the wall or beside it is occupied (the laser looks
    # ahead and the robot drives counter-clockwise around the pillar, so its west face is never seen); the open
    # floor is free.
    walls = np.array([[3.0, 0.0], [-3.0, -0.5], [0.0, 2.0], [1.0, -2.0], [1.0, 0.8], [0.75, 1.2], [0.75, 0.5]])
    for col, row in grid.world_to_cell(walls):
        assert grid.occupied[row - 1 : row + 2, col - 1 : col + 2].any(), (col, row)
    floor = np.array([[-2.0, 0.0], [0.0, -1.0], [2.0, 1.5], [2.5, -1.5], [-1.0, 1.0]])
    assert grid.is_free(floor).all()
    for point in ([3.6, 0.0], [0.55, 0.85]):  # behind a wall, and inside the pillar
        col, row = grid.world_to_cell(point)
        assert not grid.known[row, col], point
    assert summary.endpoints_near_occupied > 0.99
    assert summary.max_range_m == NO_RETURN and "saturation" in summary.max_range_source
    assert summary.no_return_fraction == pytest.approx(8 / 180)


def test_the_cells_the_robot_drove_through_are_free_whatever_the_beams_say():
    # Three scans along y = 0.125 (a row of cell centres), the laser 0.3 m ahead: 0.8 m from the first to the second
    # (joined), 2.1 m from the second to the third (not joined: it could cut a corner).
    robot = np.array([[0.125, 0.125, 0.0], [0.925, 0.125, 0.0], [3.025, 0.125, 0.0]])
    laser = compose(robot, np.array([0.3, 0.0, 0.0]))
    path = robot_path(robot, laser)
    np.testing.assert_allclose(path.starts[:, 0], [0.125, 0.925, 3.025, 0.125, 0.425])
    np.testing.assert_allclose(path.ends[:, 0], [0.425, 1.225, 3.325, 0.925, 1.225])
    assert not path.hits.any() and np.all(path.starts[:, 1] == 0.125) and np.all(path.ends[:, 1] == 0.125)
    # One return (a person crossing, a stray reading) in the lane the robot drove down, seen from 2 m beside it.
    stray = Beams(np.array([[0.675, 2.125]]), np.array([[0.675, 0.125]]), np.array([True]))
    beams_only = build_map(stray, 0.05).grid()
    col, row = beams_only.world_to_cell([0.675, 0.125])
    assert beams_only.occupied[row, col]  # one hit in an otherwise unseen cell: occupied, on the robot's path
    grid = build_map(stray, 0.05, path).grid()
    # Free: the lane from the first robot position to the second laser position, 3 cells (0.15 m) to either side.
    lane = np.array([[x, y] for x in np.arange(0.125, 1.23, 0.05) for y in 0.125 + np.array([-0.15, 0.0, 0.15])])
    assert grid.is_free(lane).all() and grid.is_free(np.array([[3.025, 0.125], [3.325, 0.275]])).all()
    for point in ([0.425, 0.325], [0.425, -0.075], [2.025, 0.125]):  # 4 cells beside it; between scans 2 and 3
        col, row = grid.world_to_cell(point)
        assert not grid.known[row, col], point


def test_the_bag_replays_with_the_filter_following_the_reference(tmp_path):
    from rosbags.highlevel import AnyReader

    poses = loop_poses(60)
    stamps = 50.0 + 0.5 * np.arange(60)
    stamps[30] = stamps[29] - 0.05  # a scan (and its odometry line) stamped backwards
    lines = corrected_log(poses, stamps)
    summary = import_carmen(write_log(tmp_path / "loop.log", lines), tmp_path / "loop")
    assert summary.scans == 60 and summary.backward_stamps >= 1
    bag = tmp_path / "loop" / "bag"
    assert (bag / "bag.mcap").is_file()
    with AnyReader([bag]) as reader:
        counts = {topic: info.msgcount for topic, info in reader.topics.items()}
        assert counts["/scan"] == counts["/ground_truth"] == 60 and counts["/tf_static"] == 1
        assert counts["/odom"] == summary.odometry_messages == counts["/tf"]
        scan_connection = [c for c in reader.connections if c.topic == "/scan"]
        _, _, raw = next(reader.messages(connections=scan_connection))
        scan = reader.deserialize(raw, "sensor_msgs/msg/LaserScan")
        assert scan.header.frame_id == "laser" and scan.range_max == pytest.approx(NO_RETURN)
        assert scan.angle_min == pytest.approx(-np.pi / 2) and scan.angle_max == pytest.approx(np.radians(89))
        assert np.isinf(scan.ranges[::23]).all() and np.isfinite(np.delete(scan.ranges, np.s_[::23])).all()
    grid = OccupancyGrid.from_yaml(tmp_path / "loop" / "map.yaml")
    config = FilterConfig().replace(motion_model="odometry", range_method="ray_marching")
    record = replay_bag(bag, grid, config, seed=0)
    errors = record.timeseries["error_xy_m"]
    assert errors.size == 60 and np.nanmax(errors) < 0.15 and np.sqrt(np.nanmean(errors**2)) < 0.06


def raw_log(truth, stamps, true_poses):
    """The lines of a raw log (no corrected poses, no resets) of a robot at poses ``truth`` ``(S, 3)``: its odometry
    measures each step 5 % long and turns 0.02 rad more, its laser lines carry the odometry pose; with
    ``true_poses``, a TRUEPOS line before each scan, as CARMEN's simulator writes them."""
    lines, odometry = ["PARAM robot_frontlaser_offset 0.0 nohost 0"], truth[0]
    for k, pose in enumerate(truth):
        if k > 0:
            step = relative(truth[k - 1], pose)
            odometry = compose(odometry, np.array([1.05 * step[0], step[1], step[2] + 0.02]))
        lines.append(odom(odometry, stamps[k]))
        if true_poses:
            (x, y, theta), (u, v, phi) = pose, odometry
            lines.append(f"TRUEPOS {x:.6f} {y:.6f} {theta:.6f} {u:.6f} {v:.6f} {phi:.6f} {stamps[k]} h {stamps[k]}")
        lines.append(flaser(odometry, stamps[k], room_ranges(pose)))
    return lines


def test_a_raw_log_is_scored_against_its_truepos_lines_or_refused_without_them(tmp_path):
    from rosbags.highlevel import AnyReader

    truth, stamps = loop_poses(16), 10.0 + 0.5 * np.arange(16)
    log = write_log(tmp_path / "simulated.log", raw_log(truth, stamps, true_poses=True))
    summary = import_carmen(log, tmp_path / "simulated")
    assert summary.reference == "TRUEPOS lines" and summary.scans == 16
    with AnyReader([tmp_path / "simulated" / "bag"]) as reader:
        connection = next(c for c in reader.connections if c.topic == "/ground_truth")
        reference = [
            reader.deserialize(raw, connection.msgtype).pose.pose for _, _, raw in reader.messages([connection])
        ]
    np.testing.assert_allclose([[p.position.x, p.position.y] for p in reference], truth[:, :2], atol=2e-6)
    grid = OccupancyGrid.from_yaml(tmp_path / "simulated" / "map.yaml")
    walls = np.array(
        [[3.0, 0.0], [-3.0, -0.5], [0.0, 2.0], [1.0, -2.0]]
    )  # where the room's walls are, not the odometry's
    for col, row in grid.world_to_cell(walls):
        assert grid.occupied[row - 1 : row + 2, col - 1 : col + 2].any(), (col, row)
    lines = raw_log(truth, stamps, true_poses=False)
    lines[3:3] = [lines[1].replace(" 10.0 h 10.0", " 10.1 h 10.1")]  # standing still: an ODOM line like a reset
    log = write_log(tmp_path / "raw.log", lines)
    with pytest.raises(CarmenFormatError) as error:
        import_carmen(log, tmp_path / "raw")
    assert str(error.value).startswith(
        f"{log}:3: expected corrected poses or TRUEPOS lines: every laser line's robot pose is the odometry's (within "
        "0.000 m, an ODOM step being up to 0.7"
    )
    assert not (tmp_path / "raw").exists()


def test_the_laser_mount_is_where_the_laser_lines_put_the_laser(tmp_path):
    from rosbags.highlevel import AnyReader

    # The laser 0.25 m ahead of the robot, 0.05 m to its left, turned 0.1 rad, in every FLASER line; the log's
    # PARAM robot_frontlaser_offset says 0.
    mount = np.array([0.25, 0.05, 0.1])
    lines = []
    for line in corrected_log(loop_poses(8), 10.0 + np.arange(8)):
        if line.startswith("FLASER"):
            tokens = line.split()
            tokens[-9:-6] = (f"{v:.6f}" for v in compose(np.array(tokens[-6:-3], dtype=float), mount))
            line = " ".join(tokens)
        lines.append(line)
    log = write_log(tmp_path / "mounted.log", lines)
    summary = import_carmen(log, tmp_path / "out")
    np.testing.assert_allclose(summary.laser_mount, mount, atol=2e-6)
    assert summary.warnings[0] == (
        f"{log}:2: PARAM robot_frontlaser_offset puts the laser 0 m ahead, the laser lines 0.25 m: the lines' mount "
        "is used, as the map is built from their laser poses"
    )
    with AnyReader([tmp_path / "out" / "bag"]) as reader:
        by_topic = {c.topic: c for c in reader.connections}
        _, _, raw = next(reader.messages(connections=[by_topic["/tf_static"]]))
        (transform,) = reader.deserialize(raw, by_topic["/tf_static"].msgtype).transforms
        offset = transform.transform.translation
        assert (transform.child_frame_id, offset.x, offset.y, transform.transform.rotation.w) == (
            "laser",
            pytest.approx(0.25, abs=2e-6),
            pytest.approx(0.05, abs=2e-6),
            1.0,
        )
        _, _, raw = next(reader.messages(connections=[by_topic["/scan"]]))
        scan = reader.deserialize(raw, by_topic["/scan"].msgtype)
        assert scan.angle_min == pytest.approx(-np.pi / 2 + 0.1, abs=2e-6)  # the turn, in the beams' angles


def test_the_command_imports_and_refuses_bad_input(tmp_path, capsys):
    log = write_log(tmp_path / "room.log", corrected_log(loop_poses(8), 10.0 + np.arange(8)))
    out = tmp_path / "dataset"
    assert main(["import-carmen", str(log), "--out", str(out), "--resolution", "0.1", "--quiet"]) == EXIT_OK
    assert capsys.readouterr().out.strip() == str(out)
    assert OccupancyGrid.from_yaml(out / "map.yaml").resolution == 0.1
    assert main(["import-carmen", str(log), "--out", str(out), "--quiet"]) == EXIT_USAGE
    assert "already exists" in capsys.readouterr().err
    text = write_log(tmp_path / "notes.txt", ["Not a log at all"])
    assert main(["import-carmen", str(text), "--out", str(tmp_path / "x"), "--quiet"]) == EXIT_USAGE
    error = capsys.readouterr().err
    assert error.startswith(f"racelab: error: {text}:1: expected a CARMEN message")
    assert main(["import-carmen", str(log), "--out", str(tmp_path / "y"), "--resolution", "0"]) == EXIT_USAGE
    assert "--resolution: expected a positive number" in capsys.readouterr().err


@pytest.mark.skipif(not (DATA / "intel-corrected.log.gz").is_file(), reason=f"no Intel lab log in {DATA}")
def test_the_intel_lab_log(tmp_path):
    summary = import_carmen(DATA / "intel-corrected.log.gz", tmp_path / "intel")
    assert (summary.scans, summary.odometry_lines, summary.resets) == (910, 13631, 910)
    assert summary.skipped == {"NEFF": 910} and summary.max_range_m == NO_RETURN
    assert summary.backward_stamps == 629 and summary.max_stamp_shift_s < 1.5
    assert summary.duration_s == pytest.approx(2691.3, abs=0.1) and 480 < summary.path_length_m < 520
    occupied, free, unknown = summary.map_fractions
    assert 0.01 < occupied < 0.04 and 0.25 < free < 0.40 and occupied + free + unknown == pytest.approx(1.0)
    assert summary.endpoints_near_occupied > 0.9
    assert any("629 stamps go backwards (lines 32, 138, 143" in w for w in summary.warnings)
    grid = OccupancyGrid.from_yaml(tmp_path / "intel" / "map.yaml")
    assert math.isclose(grid.resolution, 0.05) and (grid.width, grid.height) == summary.map_size


def test_the_real_data_benchmark_imports_once_and_tabulates_every_log(tmp_path, capsys):
    logs = tmp_path / "logs"
    logs.mkdir()
    poses = loop_poses(40)
    write_log(logs / "loop.log", corrected_log(poses, 10.0 + 0.5 * np.arange(40)))
    write_log(logs / "again.log.gz", corrected_log(poses, 10.0 + 0.5 * np.arange(40)), compress=True)
    (logs / "notes.txt").write_text("not a log")
    assert [p.name for p in find_logs(logs)] == ["again.log.gz", "loop.log"]
    out = tmp_path / "out"
    rows = run_real_benchmark(logs, out, say=lambda line: None)
    assert [row["log"] for row in rows] == ["again", "loop"]
    for row in rows:
        assert row["scans"] == 40 and row["lidar_max_range_m"] == pytest.approx(NO_RETURN)
        assert row["path_m"] == pytest.approx(path_length(poses[:, 0], poses[:, 1]), rel=1e-6)  # as the log prints them
        assert 0.0 <= row["lost_pct"] <= 100.0 and row["realtime_factor"] > 1.0
    assert json.loads((out / "benchmark.json").read_text()) == json.loads(json.dumps(rows))
    assert (out / "loop" / "replay" / "metrics.json").is_file()
    marker = out / "loop" / "dataset" / "imported_from.json"
    imported_at = marker.stat().st_mtime_ns
    assert main(["benchmark", "real", str(logs), "--out", str(out), "--quiet"]) == EXIT_OK
    assert marker.stat().st_mtime_ns == imported_at  # the same log is not imported again
    table = capsys.readouterr().out.splitlines()
    assert table[0].split()[:4] == ["log", "scans", "path", "m"] and len(table) == 3
    assert main(["benchmark", "real", str(tmp_path / "out"), "--quiet"]) == EXIT_USAGE
    assert "no robot logs" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("bad_lines", "line", "expected"),
    [
        (
            lambda lines: [*lines[:5], "foo bar baz", *lines[5:]],
            6,
            "expected a CARMEN message, an upper-case message name (ODOM, FLASER, ...) and its fields, got "
            "'foo bar baz'",
        ),
        (
            lambda lines: [line for line in lines if line.startswith("ODOM")],
            37,
            "expected front-laser lines (FLASER or ROBOTLASER1), found none",
        ),
    ],
    ids=["a garbage line", "ODOM lines only"],
)
def test_the_real_data_benchmark_imports_every_log_before_replaying_any(
    tmp_path, monkeypatch, bad_lines, line, expected
):
    def no_replay(*args, **kwargs):
        raise AssertionError("a log was replayed before every log was imported")

    monkeypatch.setattr("experiments.real_benchmark.replay_bag", no_replay)
    logs = tmp_path / "logs"
    logs.mkdir()
    lines = corrected_log(loop_poses(8), np.zeros(8))
    good = write_log(logs / "loop.log", lines)
    bad = write_log(logs / "zz_bad.log", bad_lines(lines))  # after loop.log: imported second
    said = []
    with pytest.raises(CarmenFormatError) as error:
        run_real_benchmark(logs, tmp_path / "out", say=said.append)
    assert str(error.value) == f"{bad}:{line}: {expected}"
    assert said == [
        f"loop: importing {good} (once)",
        f"warning: {good}: {ZERO_STAMPS_WARNING}",
        f"zz_bad: importing {bad} (once)",
    ]
    assert (tmp_path / "out" / "loop" / "dataset" / "imported_from.json").is_file()  # kept for the next run
    assert not (tmp_path / "out" / "zz_bad").exists()


def test_the_imports_warnings_are_kept_with_a_reused_dataset(tmp_path):
    log = write_log(tmp_path / "zeros.log", corrected_log(loop_poses(8), np.zeros(8)))
    first = prepare_log(log, tmp_path / "dataset")
    marker = tmp_path / "dataset" / "imported_from.json"
    imported_at = marker.stat().st_mtime_ns
    again = prepare_log(log, tmp_path / "dataset")
    assert marker.stat().st_mtime_ns == imported_at  # reused, not imported again
    assert first.import_warnings == again.import_warnings == (f"{log}: {ZERO_STAMPS_WARNING}",)


def test_racelab_benchmark_real_refuses_a_bad_log_with_its_file_and_line_and_no_traceback(tmp_path, capsys):
    logs = tmp_path / "logs"
    logs.mkdir()
    lines = corrected_log(loop_poses(8), np.zeros(8))
    bad = write_log(logs / "bad.log", [*lines[:5], "foo bar baz", *lines[5:]])
    assert main(["benchmark", "real", str(logs), "--out", str(tmp_path / "out"), "--quiet"]) == EXIT_USAGE
    error = capsys.readouterr().err
    assert f"racelab: error: {bad}:6: expected a CARMEN message" in error and "Traceback" not in error
