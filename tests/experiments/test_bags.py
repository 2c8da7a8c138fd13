"""ROS 2 bags with rosbags: a recorded run replays to the same metrics; bags without the topics are explained."""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml

from experiments.bags import TOPICS, BagError, ReplayOptions, record_bag, replay_bag
from experiments.cli import EXIT_OK, EXIT_USAGE, main
from experiments.scenario import load_scenario
from experiments.tables import tomllib
from experiments.timeseries import TIMESERIES_COLUMNS
from localization.config import FilterConfig
from localization.map import OccupancyGrid, load_map


@pytest.fixture(scope="module")
def recorded(four_second_scenario, tmp_path_factory):
    scenario = load_scenario(four_second_scenario)
    bag = tmp_path_factory.mktemp("bags") / "run"
    return scenario, bag, record_bag(scenario, bag, seed=2)


def test_the_bag_holds_every_topic_with_its_type(recorded):
    from rosbags.highlevel import AnyReader

    _, bag, record = recorded
    with AnyReader([bag]) as reader:
        topics = {topic: info.msgtype for topic, info in reader.topics.items()}
        counts = {topic: info.msgcount for topic, info in reader.topics.items()}
        assert topics == dict(TOPICS.values())
        assert counts["/scan"] == len(record.timeseries["t"]) == 160
        assert counts["/odom"] == 200  # 50 Hz for 4 s
        assert counts["/initialpose"] == 1
        scan_connection = [c for c in reader.connections if c.topic == "/scan"]
        _, stamp, raw = next(reader.messages(connections=scan_connection))
        scan = reader.deserialize(raw, "sensor_msgs/msg/LaserScan")
        assert scan.header.frame_id == "laser" and len(scan.ranges) == 1081
        assert stamp == 25_000_000


QUATERNION_CARRIED = ("true_theta", "odom_x", "odom_y", "odom_theta", "error_theta_deg")
"""Columns made from headings that a bag carries as quaternions: yaw -> quaternion -> yaw may move a heading by
one unit in the last place, and the dead-reckoned pose is composed onto the first reference pose's heading."""


def test_replay_reproduces_the_recorded_run_bit_for_bit(recorded):
    scenario, bag, record = recorded
    replayed = replay_bag(bag, load_map(scenario.map_path), scenario.filter, seed=2)
    for name in TIMESERIES_COLUMNS:
        if name == "true_speed_mps":  # not in a bag
            continue
        if name in QUATERNION_CARRIED:
            np.testing.assert_allclose(replayed.timeseries[name], record.timeseries[name], rtol=0, atol=1e-12)
        else:
            np.testing.assert_array_equal(replayed.timeseries[name], record.timeseries[name], err_msg=name)
    original, again = record.metrics(), replayed.metrics()
    for key in ("rmse_xy_m", "p95_xy_m", "max_xy_m", "mean_convergence_pct"):
        assert again[key] == original[key], key
    assert again["rmse_theta_deg"] == pytest.approx(original["rmse_theta_deg"], rel=1e-12)


def test_without_a_reference_the_error_metrics_are_absent(recorded):
    scenario, bag, _ = recorded
    record = replay_bag(
        bag, load_map(scenario.map_path), scenario.filter, seed=2, options=ReplayOptions(reference_topic=None)
    )
    assert np.all(np.isnan(record.timeseries["error_xy_m"]))
    metrics = record.metrics()
    assert metrics["rmse_xy_m"] is None and metrics["lost"] is None
    assert metrics["mean_convergence_pct"] > 50.0


def test_a_bag_without_the_topics_names_what_it_has(recorded):
    scenario, bag, _ = recorded
    with pytest.raises(BagError) as error:
        replay_bag(bag, load_map(scenario.map_path), scenario.filter, options=ReplayOptions(scan_topic="/hokuyo/scan"))
    message = str(error.value)
    assert "no sensor_msgs/msg/LaserScan topic /hokuyo/scan" in message
    assert "/odom (nav_msgs/msg/Odometry)" in message and "/scan (sensor_msgs/msg/LaserScan)" in message


def test_the_lidar_offset_comes_from_the_bags_static_transform(recorded):
    scenario, bag, record = recorded
    config = scenario.filter.replace(lidar_offset_x=0.0)
    replayed = replay_bag(bag, load_map(scenario.map_path), config, seed=2)
    np.testing.assert_allclose(replayed.timeseries["est_x"], record.timeseries["est_x"], atol=1e-9)


def test_record_and_replay_commands(four_second_scenario, tmp_path, capsys):
    bag, out = tmp_path / "bag", tmp_path / "replay"
    assert main(["record", str(four_second_scenario), "--bag", str(bag), "--quiet"]) == EXIT_OK
    assert main(["record", str(four_second_scenario), "--bag", str(bag), "--quiet"]) == EXIT_USAGE
    assert "already exists" in capsys.readouterr().err
    assert main(["replay", str(bag), "--scenario", str(four_second_scenario), "--out", str(out), "--quiet"]) == 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["rmse_xy_m"] < 0.1
    assert main(["replay", str(bag), "--quiet"]) == EXIT_USAGE
    assert "replay needs the map" in capsys.readouterr().err
    assert main(["replay", str(tmp_path / "nothing"), "--map", "basement_loop", "--quiet"]) == EXIT_USAGE
    assert "cannot open as a ROS 2 bag" in capsys.readouterr().err
    off_map = ["replay", str(bag), "--scenario", str(four_second_scenario), "--initial", "500,500,0", "--quiet"]
    assert main([*off_map, "--out", str(tmp_path / "off_map")]) == EXIT_USAGE
    error = capsys.readouterr().err
    assert "racelab: error: initial: expected a pose in a free cell of the map " in error
    assert (
        "basement_loop.yaml, got x, y, yaw = 500, 500, 0, which is in a wall, in unknown space or off the map" in error
    )
    assert not (tmp_path / "off_map").exists()


@pytest.mark.parametrize(
    ("option", "storage", "suffix"), [([], "mcap", ".mcap"), (["--storage", "sqlite3"], "sqlite3", ".db3")]
)
def test_bags_are_written_as_mcap_unless_sqlite3_is_asked_for(four_second_scenario, tmp_path, option, storage, suffix):
    bag = tmp_path / "bag"
    assert main(["record", str(four_second_scenario), "--bag", str(bag), "--quiet", *option]) == EXIT_OK
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["storage_identifier"] == storage
    assert [name[-len(suffix) :] for name in info["relative_file_paths"]] == [suffix]
    out = tmp_path / "replay"
    assert main(["replay", str(bag), "--scenario", str(four_second_scenario), "--out", str(out), "--quiet"]) == 0
    assert json.loads((out / "metrics.json").read_text())["rmse_xy_m"] < 0.1


def test_a_bag_folder_named_dot_bag_is_read_as_ros_2(four_second_scenario, tmp_path):
    scenario = load_scenario(four_second_scenario)
    bag = tmp_path / "run.bag"
    record = record_bag(scenario, bag, seed=2)
    replayed = replay_bag(bag, load_map(scenario.map_path), scenario.filter, seed=2)
    np.testing.assert_array_equal(replayed.timeseries["est_x"], record.timeseries["est_x"])


def test_replay_without_a_reference_writes_its_files_and_exits_zero(recorded, tmp_path, capsys):
    _, bag, _ = recorded
    out = tmp_path / "replay"
    assert main(["replay", str(bag), "--map", "basement_loop", "--truth-topic", "", "--out", str(out)]) == EXIT_OK
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["rmse_xy_m"] is None and metrics["mean_convergence_pct"] > 50.0
    assert "position RMSE n/a m" in capsys.readouterr().err


def test_a_reference_topic_asked_for_by_name_must_be_in_the_bag(recorded, tmp_path, capsys):
    _, bag, _ = recorded
    arguments = ["replay", str(bag), "--map", "basement_loop", "--reference", "/vicon/pose", "--out", str(tmp_path)]
    assert main(arguments) == EXIT_USAGE
    error = capsys.readouterr().err
    assert "no reference pose topic /vicon/pose" in error and "/ground_truth (nav_msgs/msg/Odometry)" in error


@pytest.mark.parametrize("kind", ["scenario", "flat_toml", "params_yaml"])
def test_config_files_and_set_reach_the_filter(recorded, tmp_path, kind):
    _, bag, _ = recorded
    files = {
        "scenario": ("s.toml", "[filter]\nnum_particles = 150\nmotion_noise = [0.2, 0.2, 0.5]\n"),
        "flat_toml": ("f.toml", "num_particles = 150\nmotion_noise = [0.2, 0.2, 0.5]\n"),
        "params_yaml": (
            "p.yaml",
            "particle_filter:\n  ros__parameters:\n    num_particles: 150\n    motion_noise: [0.2, 0.2, 0.5]\n"
            "    scan_theta_discretization: 500.0\n    angle_step: 11\n    scan_topic: /scan\n",
        ),
    }
    name, text = files[kind]
    (tmp_path / name).write_text(text)
    out = tmp_path / "out"
    arguments = ["replay", str(bag), "--map", "basement_loop", "--config", str(tmp_path / name), "--out", str(out)]
    assert main([*arguments, "--set", "sigma_hit=2.5", "--set", "resampler=stratified", "--quiet"]) == EXIT_OK
    settings = tomllib.loads((out / "scenario.resolved.toml").read_text())["filter"]
    assert (settings["num_particles"], settings["motion_noise"]) == (150, [0.2, 0.2, 0.5])
    assert (settings["sigma_hit"], settings["resampler"]) == (2.5, "stratified")
    assert settings["scan_theta_discretization"] == 500


def test_a_bad_setting_in_a_config_file_names_the_file_and_the_setting(recorded, tmp_path, capsys):
    _, bag, _ = recorded
    (tmp_path / "bad.toml").write_text("num_partcles = 150\n")
    assert main(["replay", str(bag), "--map", "basement_loop", "--config", str(tmp_path / "bad.toml")]) == EXIT_USAGE
    assert "bad.toml: unknown filter setting(s) ['num_partcles']" in capsys.readouterr().err
    assert main(["replay", str(bag), "--map", "basement_loop", "--set", "num_particles=many"]) == EXIT_USAGE
    assert "--set: num_particles: expected an integer, got 'many'" in capsys.readouterr().err


def test_the_initial_option_places_the_first_cloud(recorded):
    scenario, bag, record = recorded
    grid = load_map(scenario.map_path)
    start = record.timeseries["true_x"][0], record.timeseries["true_y"][0]
    moved = replay_bag(bag, grid, scenario.filter, options=ReplayOptions(initial=(start[0] + 1.0, start[1], 0.0)))
    assert moved.timeseries["est_x"][0] == pytest.approx(start[0] + 1.0, abs=0.1)
    assert any("ignored /initialpose before the first scan" in w["message"] for w in moved.warnings)
    spread = replay_bag(bag, grid, scenario.filter, options=ReplayOptions(initial="global"))
    assert spread.timeseries["error_xy_m"][0] > 1.0  # 100 particles over the whole loop, none where the car is


def _write_bag(path, scans, odometry, initial_poses=()):
    """A small bag of ``(stamp_s, ranges, angle_increment)`` scans, ``(stamp_s, twist)`` odometry and
    ``(stamp_s, quaternion)`` initial poses, through the recorder's own message builder. A scan may have a fourth
    item: its header's stamp, when it differs from the time it was logged at."""
    from rosbags.rosbag2 import Writer

    from experiments.bags import _Messages, _typestore
    from racesim.messages import LaserScan

    store = _typestore()
    build = _Messages(store)
    with Writer(path, version=8) as writer:
        connections = {
            key: writer.add_connection(topic, kind, typestore=store) for key, (topic, kind) in TOPICS.items()
        }

        def write(key, stamp, message):
            writer.write(connections[key], round(stamp * 1e9), store.serialize_cdr(message, TOPICS[key][1]))

        for stamp, quaternion in initial_poses:
            pose = build.pose_with_covariance([0.0, 0.0, 0.0], np.diag([0.01, 0.01, 0.01]))
            pose.pose.orientation.z, pose.pose.orientation.w = quaternion
            write(
                "initialpose",
                stamp,
                store.types["geometry_msgs/msg/PoseWithCovarianceStamped"](
                    header=build.header(stamp, "map"), pose=pose
                ),
            )
        for stamp, twist in odometry:
            write("odom", stamp, build.odometry(stamp, "odom", "base_link", [0.0, 0.0, 0.0], twist=twist))
        for stamp, ranges, increment, *header_stamp in scans:
            message = LaserScan(
                (header_stamp or [stamp])[0], -1.0, increment, 0.0, 0.05, 10.0, np.asarray(ranges, dtype=np.float32)
            )
            write("scan", stamp, build.scan(message, message.ranges))


def test_bad_messages_in_a_bag_are_dropped_with_warnings(tmp_path):
    occupied = np.ones((80, 80), dtype=bool)
    occupied[1:-1, 1:-1] = False
    grid = OccupancyGrid(occupied, np.ones_like(occupied), 0.05, [-2.0, -2.0, 0.0], name="box")
    good = np.full(41, 2.0)
    scans = [(0.1, good, 0.05), (0.2, np.zeros(0), 0.05), (0.3, good, float("nan")), (0.4, good, 0.05)]
    odometry = [(0.0, (0.0, 0.0, 0.0)), (0.05, (0.0, 0.0, 0.0)), (1.5, (0.0, 0.0, 0.0))]
    _write_bag(tmp_path / "bad", scans, odometry, initial_poses=[(0.0, (float("nan"), 1.0)), (0.01, (0.0, 1.0))])
    record = replay_bag(tmp_path / "bad", grid, FilterConfig())
    assert len(record.timeseries["t"]) == 2  # the two good scans
    messages = [w["message"] for w in record.warnings]
    assert any("ignored /initialpose: quaternion has a non-finite component" in m for m in messages)
    assert any("0 range(s); at least 2 are needed" in m for m in messages)
    assert any("scan angles are not finite" in m for m in messages)
    assert any(m.startswith("gap of 1.100000 s in odometry") for m in messages)  # since the last scan's stamp
    patient = replay_bag(tmp_path / "bad", grid, FilterConfig(), options=ReplayOptions(max_odometry_dt=2.0))
    assert not any(w["message"].startswith("gap of") for w in patient.warnings)


def test_scans_stamped_backwards_in_a_bag_are_dropped_and_time_never_runs_back(tmp_path):
    # Issue #13 S5: the replay used them as they came, and time ran backwards in timeseries.csv.
    occupied = np.ones((80, 80), dtype=bool)
    occupied[1:-1, 1:-1] = False
    grid = OccupancyGrid(occupied, np.ones_like(occupied), 0.05, [-2.0, -2.0, 0.0], name="box")
    good = np.full(41, 2.0)
    header_stamps = [0.1, 0.2, 0.15, 0.3, 0.05, 0.4, 0.5]
    scans = [(0.1 * (k + 1), good, 0.05, stamp) for k, stamp in enumerate(header_stamps)]
    odometry = [(0.02 * k, (0.0, 0.0, 0.0)) for k in range(40)]
    _write_bag(tmp_path / "backwards", scans, odometry, initial_poses=[(0.0, (0.0, 1.0))])
    record = replay_bag(tmp_path / "backwards", grid, FilterConfig())
    np.testing.assert_allclose(record.timeseries["t"] - record.timeseries["t"][0], [0.0, 0.1, 0.2, 0.3, 0.4])
    dropped = [w for w in record.warnings if "before the previous one" in w["message"]]
    assert [round(w["t"], 3) for w in dropped] == [0.15, 0.05]


def test_an_unknown_key_in_a_params_file_is_an_error_and_a_lab_key_is_a_note(recorded, tmp_path, capsys):
    _, bag, _ = recorded
    (tmp_path / "lab.yaml").write_text("/**:\n  ros__parameters:\n    angle_step: 11\n    map_frame: map\n")
    (tmp_path / "typo.yaml").write_text("particle_filter:\n  ros__parameters:\n    num_partcles: 150\n")
    out = tmp_path / "out"
    arguments = ["replay", str(bag), "--map", "basement_loop", "--out", str(out), "--config"]
    assert main([*arguments, str(tmp_path / "lab.yaml")]) == EXIT_OK
    assert "lab.yaml: not used by a replay: ['angle_step', 'map_frame']" in capsys.readouterr().err
    assert main([*arguments, str(tmp_path / "typo.yaml")]) == EXIT_USAGE
    assert "typo.yaml: unknown parameter(s) ['num_partcles']" in capsys.readouterr().err


def _copy_bag(source, target, change, storage="mcap"):
    """A copy of the bag ``source`` with each message passed through ``change(topic, message)`` (in place)."""
    from rosbags.rosbag2 import Reader, StoragePlugin, Writer

    from experiments.bags import _typestore

    store = _typestore()
    with Reader(source) as reader, Writer(target, version=8, storage_plugin=StoragePlugin[storage.upper()]) as writer:
        connections = {c.id: writer.add_connection(c.topic, c.msgtype, typestore=store) for c in reader.connections}
        for connection, timestamp, raw in reader.messages():
            message = store.deserialize_cdr(raw, connection.msgtype)
            change(connection.topic, message)
            writer.write(connections[connection.id], timestamp, store.serialize_cdr(message, connection.msgtype))


def test_a_bag_whose_scans_are_all_dropped_says_why(recorded, tmp_path):
    # Before, the error said only "no usable messages on /scan", and the reason was in no file.
    scenario, bag, _ = recorded

    def no_increment(topic, message):
        if topic == "/scan":
            message.angle_increment = 0.0

    _copy_bag(bag, tmp_path / "flat", no_increment)
    with pytest.raises(BagError) as error:
        replay_bag(tmp_path / "flat", load_map(scenario.map_path), scenario.filter)
    assert str(error.value) == (
        f"{tmp_path / 'flat'}: the bag has no usable messages on /scan: 160 scan(s), none used; the first warning: "
        "t=0.025: scan: ignored a scan: scan angle_increment is 0: the beams' angles are unknown"
    )
    from rosbags.rosbag2 import Reader, Writer

    from experiments.bags import _typestore

    with Reader(bag) as reader, Writer(tmp_path / "empty", version=8) as writer:  # the topics, but no message
        for connection in reader.connections:
            writer.add_connection(connection.topic, connection.msgtype, typestore=_typestore())
    with pytest.raises(BagError, match=r"empty: the bag has no usable messages on /scan: it has none$"):
        replay_bag(tmp_path / "empty", load_map(scenario.map_path), scenario.filter)


def test_header_stamps_of_zero_are_replaced_by_the_bags_log_times(recorded, tmp_path):
    # Before, every scan after the first was a duplicate of stamp 0: the replay "succeeded" on one scan.
    scenario, bag, record = recorded

    def unstamped(topic, message):
        if topic in ("/scan", "/odom"):
            message.header.stamp.sec, message.header.stamp.nanosec = 0, 0

    _copy_bag(bag, tmp_path / "zero", unstamped)
    replayed = replay_bag(tmp_path / "zero", load_map(scenario.map_path), scenario.filter, seed=2)
    np.testing.assert_array_equal(replayed.timeseries["t"], record.timeseries["t"])  # the recorder logs at the stamp
    np.testing.assert_array_equal(replayed.timeseries["est_x"], record.timeseries["est_x"])
    assert sorted((w["source"], w["message"]) for w in replayed.warnings) == [
        ("/odom", "header stamp 0: using the times the bag logged"),
        ("/scan", "header stamp 0: using the times the bag logged"),
    ]


def test_a_static_transform_that_is_not_finite_is_an_error_naming_the_frames(recorded, tmp_path, capsys):
    scenario, bag, _ = recorded

    def broken_mount(topic, message):
        if topic == "/tf_static":
            message.transforms[0].transform.translation.x = float("nan")

    _copy_bag(bag, tmp_path / "mount", broken_mount)
    with pytest.raises(BagError, match=r"/tf_static: the transform base_link -> laser: expected a finite translation"):
        replay_bag(tmp_path / "mount", load_map(scenario.map_path), scenario.filter.replace(lidar_offset_x=0.0))
    arguments = ["replay", str(tmp_path / "mount"), "--map", "basement_loop", "--out", str(tmp_path / "out")]
    assert main(arguments) == EXIT_USAGE
    assert "give --lidar-offset" in capsys.readouterr().err
    assert main([*arguments, "--lidar-offset", "nan"]) == EXIT_USAGE  # was a traceback
    assert "--lidar-offset: lidar_offset_x: expected a finite number, got nan" in capsys.readouterr().err
    assert main([*arguments, "--lidar-offset", "0.25", "--quiet"]) == EXIT_OK


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_a_bag_whose_storage_is_damaged_is_an_error_naming_the_bag(recorded, tmp_path, capsys, storage):
    _, bag, _ = recorded
    _copy_bag(bag, tmp_path / "damaged", lambda topic, message: None, storage=storage)
    (data,) = [p for p in (tmp_path / "damaged").iterdir() if p.suffix in (".mcap", ".db3")]
    content = bytearray(data.read_bytes())
    content[len(content) // 3 : len(content) // 3 + 4000] = b"\xff" * 4000
    data.write_bytes(bytes(content))
    assert (
        main(["replay", str(tmp_path / "damaged"), "--map", "basement_loop", "--out", str(tmp_path / "o")])
        == EXIT_USAGE
    )
    assert f"racelab: error: {tmp_path / 'damaged'}: cannot " in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def _remount(translation=None, quaternion=None, mirror_scans=False):
    """A ``_copy_bag`` change that moves the lidar's mount in /tf_static (and mirrors each scan, as a lidar mounted
    upside down sees the world: the same beam angles, the ranges in reverse)."""

    def change(topic, message):
        if topic == "/tf_static":
            transform = message.transforms[0].transform
            if translation is not None:
                transform.translation.x, transform.translation.y, transform.translation.z = translation
            if quaternion is not None:
                q = transform.rotation
                q.x, q.y, q.z, q.w = quaternion
        elif topic == "/scan" and mirror_scans:
            message.ranges = message.ranges[::-1].copy()

    return change


def test_a_mount_beside_the_axis_or_turned_is_a_warning_in_the_events(recorded, tmp_path):
    # Before, the mount's y and yaw were dropped without a word: only its x reached the filter.
    scenario, bag, _ = recorded
    yaw = np.radians(3.0)
    turned = _remount(translation=(0.275, 0.05, 0.1), quaternion=(0.0, 0.0, np.sin(yaw / 2), np.cos(yaw / 2)))
    _copy_bag(bag, tmp_path / "turned", turned)
    out = tmp_path / "out"
    assert main(["replay", str(tmp_path / "turned"), "--map", "basement_loop", "--out", str(out), "--quiet"]) == 0
    warnings = json.loads((out / "events.json").read_text())["warnings"]
    assert {
        "t": None,
        "source": "/tf_static",
        "message": (
            "the transform base_link -> laser has a lateral offset y = 0.05 m and a yaw of 3.00 deg, ignored: the "
            "filter models only the lidar's forward offset (x = 0.275 m), facing forward and level"
        ),
    } in warnings
    record = replay_bag(bag, load_map(scenario.map_path), scenario.filter.replace(lidar_offset_x=0.0))
    assert not any(w["source"] == "/tf_static" for w in record.warnings)  # the recorder's mount: on the axis, level


def test_a_mount_farther_than_a_car_is_an_error_before_any_work(recorded, tmp_path, capsys):
    # Before, a 1e6 m offset from /tf_static ran, with a position RMSE of 178 km.
    _, bag, _ = recorded
    _copy_bag(bag, tmp_path / "far", _remount(translation=(1e6, 0.0, 0.0)))
    out = tmp_path / "out"
    assert main(["replay", str(tmp_path / "far"), "--map", "basement_loop", "--out", str(out)]) == EXIT_USAGE
    assert (
        f"racelab: error: {tmp_path / 'far'}: /tf_static: the transform base_link -> laser: expected a lidar mounted "
        "within 2 m of base_link (the car is 0.5 m long), got a translation of 1e+06 m (x, y, z = 1e+06, 0, 0); fix "
        "the transform or give --lidar-offset"
    ) in capsys.readouterr().err
    assert not out.exists()
    arguments = ["replay", str(tmp_path / "far"), "--map", "basement_loop", "--out", str(out), "--quiet"]
    assert main([*arguments, "--lidar-offset", "0.275"]) == EXIT_OK  # the settings' offset: the bag's is not used


def test_a_lidar_mounted_upside_down_has_its_scans_mirrored_back(recorded, tmp_path):
    # Before, a roll of pi was ignored: the mirrored scans were used as if upright and the car was lost.
    scenario, bag, record = recorded
    grid, config = load_map(scenario.map_path), scenario.filter.replace(lidar_offset_x=0.0)
    _copy_bag(bag, tmp_path / "mirrored", _remount(mirror_scans=True))
    upright = replay_bag(tmp_path / "mirrored", grid, config, seed=2)  # a mirrored lidar that tf calls upright
    assert upright.metrics()["rmse_xy_m"] > 4.0 * record.metrics()["rmse_xy_m"]  # 0.17 m against 0.04 m
    _copy_bag(bag, tmp_path / "upside_down", _remount(quaternion=(1.0, 0.0, 0.0, 0.0), mirror_scans=True))
    replayed = replay_bag(tmp_path / "upside_down", grid, config, seed=2)
    # The same run as the upright lidar's, up to the float32 rounding of the mirrored beams' angles.
    assert replayed.metrics()["rmse_xy_m"] == pytest.approx(record.metrics()["rmse_xy_m"], rel=1e-5)
    np.testing.assert_allclose(replayed.timeseries["est_x"], record.timeseries["est_x"], atol=1e-5)
    assert [w["message"] for w in replayed.warnings if w["source"] == "/tf_static"] == [
        "the transform base_link -> laser mounts the lidar upside down: its scans are mirrored into base_link's "
        "frame (each beam's angle negated)"
    ]
    given = replay_bag(tmp_path / "upside_down", grid, scenario.filter, seed=2)  # the offset from the settings
    np.testing.assert_array_equal(given.timeseries["est_x"], replayed.timeseries["est_x"])


def test_a_mount_whose_rotation_is_not_finite_is_an_error_naming_the_frames(recorded, tmp_path):
    scenario, bag, _ = recorded
    _copy_bag(bag, tmp_path / "nan", _remount(quaternion=(0.0, 0.0, float("nan"), 1.0)))
    with pytest.raises(BagError, match=r"nan: /tf_static: the transform base_link -> laser: expected a rotation"):
        replay_bag(tmp_path / "nan", load_map(scenario.map_path), scenario.filter)
