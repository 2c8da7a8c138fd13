"""The node as its own process, ``python -m localization.ros --ros-args --params-file ...``, fed over DDS."""

from __future__ import annotations

import signal
import subprocess
import sys

import numpy as np
import pytest
import yaml

pytest.importorskip("rclpy", reason="rclpy is not installed (python3 tasks.py installs requirements/ros.txt)")

from rcl_interfaces.msg import Log

from localization.map import load_map
from localization.ros.bench.synthetic_car import SyntheticCar

START = np.array([5.0, 0.0, 0.0])


def start_node(params_file, *ros_args):
    return subprocess.Popen(
        [sys.executable, "-m", "localization.ros", "--ros-args", "--params-file", str(params_file), *ros_args],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )


@pytest.fixture
def params_file(tmp_path):
    path = tmp_path / "particle_filter.yaml"
    values = {"num_particles": 200, "seed": 11, "range_method": "ray_marching", "lidar_offset_x": 0.275}
    path.write_text(yaml.safe_dump({"particle_filter": {"ros__parameters": values}}))
    return path


def test_the_node_process_localises_from_map_scan_and_odometry_topics_and_stops_on_ctrl_c(harness, params_file):
    grid = load_map("basement_loop")
    process = start_node(params_file)
    try:
        harness.publish_map(grid)
        assert harness.wait_for_warning("filter ready", level=Log.INFO), "the node process did not take the map"
        assert harness.spin_until(lambda: harness.initialpose_pub.get_subscription_count() > 0)
        harness.publish_initial_pose(START + np.array([0.3, -0.2, 0.05]))
        assert harness.wait_for_warning("initialised at", level=Log.INFO)
        car = SyntheticCar(grid, START, speed=1.0, lidar_offset_x=0.275, rng=np.random.default_rng(3))
        truth, estimates = harness.drive(car, duration=1.5)
        errors = np.hypot(*(estimates[:, :2] - truth[:, :2]).T)
        assert errors[-10:].max() < 0.15, errors
        assert harness.poses[-1].child_frame_id == "base_link_pf"
    finally:
        process.send_signal(signal.SIGINT)
        output, _ = process.communicate(timeout=20)
    assert process.returncode == 0, output


def test_a_bad_parameter_stops_the_process_with_an_error_naming_it(params_file):
    process = start_node(params_file, "-p", "num_particles:=0")
    output, _ = process.communicate(timeout=60)
    assert process.returncode == 1
    assert "num_particles: expected a value >= 1 particles, got 0" in output


@pytest.mark.parametrize(
    ("text", "message"),
    [
        (  # odom_topic indented one space less than angle_step
            "particle_filter:\n  ros__parameters:\n    angle_step: 11\n   odom_topic: /vesc/odom\n",
            "params file {path}: not valid YAML at line 4, column 4",
        ),
        (
            "particle_filter:\n  ros__parameters:\n    angle_step: 11\n    num_particels: 100\n",
            "unknown parameter(s) ['num_particels']",
        ),
    ],
    ids=["yaml-syntax", "unknown-name"],
)
def test_a_params_file_the_node_refuses_stops_the_process_with_an_error_naming_it(tmp_path, text, message):
    path = tmp_path / "lab_params.yaml"
    path.write_text(text)
    process = start_node(path)
    output, _ = process.communicate(timeout=60)
    assert process.returncode == 1, output
    assert message.format(path=path) in output and "Traceback" not in output, output


SHUT_DOWN_WHILE_PUBLISHING = """
import rclpy
from rclpy.node import Node
from std_msgs.msg import Float32
from localization.ros.lifecycle import run_node

def make_node(global_params_files):
    return Node("shutdown_race")

def spin(node, executor):
    publisher = node.create_publisher(Float32, "race", 1)
    rclpy.try_shutdown()  # what Ctrl-C does while a callback runs
    publisher.publish(Float32(data=1.0))

raise SystemExit(run_node(make_node, "shutdown_race", ["race"], spin=spin))
"""


def test_a_shutdown_that_catches_a_callback_publishing_is_a_normal_end():
    # Ctrl-C during a scan's callback left the node's process with RCLError's traceback and status 1.
    done = subprocess.run(
        [sys.executable, "-c", SHUT_DOWN_WHILE_PUBLISHING], capture_output=True, text=True, timeout=60
    )
    assert done.returncode == 0, done.stderr
    assert "Traceback" not in done.stderr
