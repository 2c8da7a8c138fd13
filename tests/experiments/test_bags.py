"""ROS 2 bags with rosbags: a recorded run replays to the same metrics; bags without the topics are explained."""

from __future__ import annotations

import json

import numpy as np
import pytest

from experiments.bags import TOPICS, BagError, record_bag, replay_bag
from experiments.cli import EXIT_OK, EXIT_USAGE, main
from experiments.scenario import load_scenario
from experiments.timeseries import TIMESERIES_COLUMNS
from localization.map import load_map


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
    for name in TIMESERIES_COLUMNS[:-1]:  # the true speed is not in a bag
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
    record = replay_bag(bag, load_map(scenario.map_path), scenario.filter, seed=2, truth_topic=None)
    assert np.all(np.isnan(record.timeseries["error_xy_m"]))
    metrics = record.metrics()
    assert metrics["rmse_xy_m"] is None and metrics["lost"] is None
    assert metrics["mean_convergence_pct"] > 50.0


def test_a_bag_without_the_topics_names_what_it_has(recorded):
    scenario, bag, _ = recorded
    with pytest.raises(BagError) as error:
        replay_bag(bag, load_map(scenario.map_path), scenario.filter, scan_topic="/hokuyo/scan")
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
