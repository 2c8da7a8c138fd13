"""The simulator bridge end to end: racesim on ROS topics, the particle_filter node localising from them.

Real rclpy and real DDS on loopback. The Stata runs are the seed report's hallway loop without its disturbances
(20 s, the first 2 s left for convergence); they skip when ``stata_basement`` is not on the map search path
(``RACELAB_MAP_PATH``, as ``.ci/run`` sets it). Waiting is by condition with fail-safe deadlines, never timed.
"""

from __future__ import annotations

import math
import re
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import tomli_w
import yaml

pytest.importorskip("rclpy", reason="rclpy is not installed (python3 tasks.py installs requirements/ros.txt)")

from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped
from nav_msgs.msg import OccupancyGrid as OccupancyGridMsg
from nav_msgs.msg import Odometry as OdometryMsg
from rcl_interfaces.msg import Log
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import LaserScan as LaserScanMsg

from experiments.drive import ScenarioDrive, seed_streams
from experiments.metrics import LOST_ERROR_M
from experiments.ros_bridge import SimulatorBridge
from experiments.scenario import load_scenario
from experiments.tables import read_toml
from localization.geometry import wrap_angle
from localization.map_search import MapNotFoundError, find_map
from localization.ros.conversions import (
    covariance_from_ros,
    odometry_msg,
    pose_from_msg,
    pose_to_msg,
    stamp_to_nanoseconds,
    stamp_to_seconds,
)
from localization.ros.map_messages import grid_from_msg
from localization.ros.node import MAP_QOS
from localization.ros.parameters import ParameterError
from racesim.messages import LaserScan, Odometry

ROOT = Path(__file__).resolve().parents[2]
SIM_PARAMS = ROOT / "localization" / "ros" / "params" / "sim.yaml"
BRIDGE = "racesim_bridge"
BRIDGE_COMMAND = (sys.executable, "-m", "experiments.ros_bridge", "--ros-args")
CONVERGED_AFTER_S = 2.0
MAX_ERROR_M = 0.15
MIN_PROCESSED = 0.9
PROCESS_START_S = 120.0  # fail-safe only: a fresh process imports rclpy and pymunk and loads numba kernels
DEEP_SENSOR_QOS = QoSProfile(depth=5000, reliability=ReliabilityPolicy.BEST_EFFORT)  # sees every scan
STATA_DURATION_S = 20.0
STATA_END_NS = 20 * 10**9  # the last physics step has a scan and an odometry message
RUN_DEADLINE_S = 180.0  # fail-safe only: a 20 s scenario takes about 10 s at rate 0 and 25 s at rate 1


def write_scenario(tmp_path, base, duration_s, **sections):
    """``scenarios/<base>.toml`` without its disturbances, ``duration_s`` long, sections updated, in tmp_path."""
    table = read_toml(ROOT / "scenarios" / f"{base}.toml")
    table.pop("disturbances", None)
    table["duration_s"] = duration_s
    for name, values in sections.items():
        table[name] = {**table.get(name, {}), **values}
    path = tmp_path / f"{base}_{duration_s:g}s.toml"
    path.write_text(tomli_w.dumps(table))
    return path


@pytest.fixture
def stata_loop(tmp_path):
    """``stata_loop(**sections)`` writes the 20 s Stata loop scenario; skips without the map."""
    try:
        find_map("stata_basement")
    except MapNotFoundError:
        pytest.skip("the Stata basement map is not on the map search path (set RACELAB_MAP_PATH to ../shared/maps)")
    return lambda **sections: write_scenario(tmp_path, "stata_disturbances", STATA_DURATION_S, **sections)


def filter_parameters(**changes):
    """The particle_filter node's settings from params/sim.yaml (200 particles, lookup table, lidar at 0.275 m),
    with the filter settings of the scenario the bridge runs, as a run of it would localise."""
    values = yaml.safe_load(SIM_PARAMS.read_text())["particle_filter"]["ros__parameters"]
    scenario = read_toml(ROOT / "scenarios" / "stata_disturbances.toml")["filter"]
    return {**values, **scenario, "seed": 1, **changes}


class Recorder:
    """What the bridge publishes, recorded on the harness's node (deep queues, so that nothing is dropped here).

    With ``sensors=False`` only the ground truth is recorded: a real-time run then leaves the filter, which shares
    this process, the time that taking every scan and odometry message would cost.
    """

    def __init__(self, harness, sensors=True):
        node = harness.node
        self.scans, self.odometry, self.clock = [], [], []
        self.truth = {}
        node.create_subscription(OdometryMsg, "/ground_truth", self._on_truth, 5000)
        if sensors:
            node.create_subscription(LaserScanMsg, "/scan", self.scans.append, DEEP_SENSOR_QOS)
            node.create_subscription(OdometryMsg, "/odom", self.odometry.append, 5000)
            node.create_subscription(Clock, "/clock", self.clock.append, 5000)

    def _on_truth(self, msg):
        self.truth[stamp_to_nanoseconds(msg.header.stamp)] = msg


def start_bridge(harness, **parameters):
    bridge = SimulatorBridge(parameters=parameters, context=harness.context)
    harness.executor.add_node(bridge)
    return bridge


def localisation_errors(poses, truth, after_s=CONVERGED_AFTER_S):
    """Position errors (m) of the estimates stamped after ``after_s``, each against the true pose of its stamp."""
    errors = []
    for msg in poses:
        if stamp_to_seconds(msg.header.stamp) <= after_s:
            continue
        key = stamp_to_nanoseconds(msg.header.stamp)
        assert key in truth, f"no /ground_truth at the estimate's stamp {key} ns"
        estimate, true_pose = pose_from_msg(msg.pose.pose), pose_from_msg(truth[key].pose.pose)
        errors.append(math.hypot(*(estimate[:2] - true_pose[:2])))
    return np.array(errors)


def processed_scans(poses):
    return len({stamp_to_nanoseconds(msg.header.stamp) for msg in poses})


def caught_up(harness, recorder, scans):
    """Spin until the poses of ``scans`` scans and the last true pose are in; a scan the filter dropped has none."""
    harness.spin_until(lambda: processed_scans(harness.poses) >= scans and STATA_END_NS in recorder.truth, timeout_s=5)


def test_bridge_and_filter_on_one_executor_localise_the_car_on_the_stata_loop(harness, stata_loop):
    # The driver steers on the filter's estimate, so the loop is closed through ROS.
    scenario_path = stata_loop(driver={"steer_on": "estimate"})
    recorder = Recorder(harness)
    pf = harness.start_filter(**filter_parameters())  # the map comes from the bridge's /map
    bridge = start_bridge(harness, scenario=scenario_path, rate=0.0)
    assert harness.spin_until(bridge.finished.done, timeout_s=RUN_DEADLINE_S), "the bridge did not finish"
    caught_up(harness, recorder, bridge.scans_published)

    assert pf.particle_filter.grid.digest == bridge.drive.grid.digest
    assert bridge.scans_published == round(STATA_DURATION_S * bridge.settings.scenario.sim.lidar.rate_hz)
    processed = processed_scans(harness.poses)
    assert processed >= MIN_PROCESSED * bridge.scans_published, f"{processed} of {bridge.scans_published} scans"
    errors = localisation_errors(harness.poses, recorder.truth)
    print(f"one process: {processed}/{bridge.scans_published} scans, max error {errors.max():.3f} m")
    assert errors.max() < MAX_ERROR_M, f"max error {errors.max():.3f} m over {errors.size} estimates"
    assert bridge.estimate is not None  # the driver had the filter's estimate to steer on
    assert not harness.warnings(BRIDGE, level=Log.ERROR)


def test_the_bridge_process_and_an_in_process_filter_with_sim_time_localise_the_car(harness, stata_loop, tmp_path):
    recorder = Recorder(harness, sensors=False)
    pf = harness.start_filter(**filter_parameters(map_yaml="stata_basement", use_sim_time=True))
    log_path = tmp_path / "bridge.log"
    with log_path.open("w") as log:
        process = subprocess.Popen(
            [*BRIDGE_COMMAND, "-p", f"scenario:={stata_loop()}", "-p", "rate:=0.5"],
            stdout=log,
            stderr=subprocess.STDOUT,
        )
        try:
            assert harness.spin_until(lambda: process.poll() is not None, timeout_s=RUN_DEADLINE_S)
        finally:
            if process.poll() is None:
                process.kill()
            process.wait()
    output = log_path.read_text()
    assert process.returncode == 0, output
    summary = re.search(r"over at 20\.000 s: (\d+) scans", output)
    assert summary, output
    published = int(summary.group(1))
    caught_up(harness, recorder, published)

    assert harness.spin_until(lambda: pf.get_clock().now().nanoseconds == STATA_END_NS), "the node's clock is not sim"
    assert published == 800
    processed = processed_scans(harness.poses)
    assert processed >= MIN_PROCESSED * published, f"{processed} of {published} scans"
    errors = localisation_errors(harness.poses, recorder.truth)
    median, p99 = np.percentile(errors, [50, 99])
    print(
        f"two processes: {processed}/{published} scans, median error {median:.3f} m, p99 {p99:.3f} m, max "
        f"{errors.max():.3f} m"
    )
    # Two processes on sim time, the bridge at half real time. At real time a starved core dropped runs of scans
    # and delayed the rest: next to three busy loops, 5 runs processed 580-720 of 800 scans with errors of 0.2-1.8 m,
    # and one fresh-clone CI run had a p99 of 0.533 m; at half real time the same load left 774-788 processed and
    # every error under 0.2 m. The bounds stay the median's, a stall's p99, and never lost.
    assert median < MAX_ERROR_M / 2, f"median error {median:.3f} m over {errors.size} estimates"
    assert p99 < 2 * MAX_ERROR_M, f"p99 error {p99:.3f} m over {errors.size} estimates"
    assert errors.max() < LOST_ERROR_M, f"max error {errors.max():.3f} m: lost"


def teleport(publisher, x, y, yaw, frame_id="map"):
    msg = PoseStamped()
    msg.header.frame_id = frame_id
    msg.pose = pose_to_msg((x, y, yaw))
    publisher.publish(msg)


def test_a_teleport_moves_the_car_and_a_bad_one_is_refused_with_a_warning(harness, tmp_path):
    recorder = Recorder(harness)
    teleports = harness.node.create_publisher(PoseStamped, "/racesim/teleport", 10)
    bridge = start_bridge(harness, scenario=write_scenario(tmp_path, "default", 30.0), wait_for_filter=False)
    assert harness.spin_until(lambda: teleports.get_subscription_count() > 0 and recorder.truth)

    target = np.array([-21.0, 8.0, -math.pi / 2])  # the west hallway of basement_loop, 22 m from the start
    teleport(teleports, *target)

    def near_target():
        poses = [pose_from_msg(m.pose.pose) for m in recorder.truth.values()]
        return any(math.hypot(*(p[:2] - target[:2])) < 0.1 and abs(wrap_angle(p[2] - target[2])) < 0.05 for p in poses)

    assert harness.spin_until(near_target), "the ground truth never showed the car at the teleport pose"

    grid = bridge.drive.grid
    in_wall = (0.0, 2.0)
    assert grid.contains_cell(grid.world_to_cell(in_wall)) and not grid.is_free(in_wall)
    teleport(teleports, *in_wall, 0.0)
    assert harness.wait_for_warning("inside a wall", node_name=BRIDGE)
    teleport(teleports, math.nan, 0.0, 0.0)
    assert harness.wait_for_warning("not finite", node_name=BRIDGE)
    teleport(teleports, 1.0, 0.0, 0.0, frame_id="odom")
    assert harness.wait_for_warning("ignored a teleport in frame 'odom'", node_name=BRIDGE)

    refused_at = bridge.drive.sim.time  # the bridge keeps running, and the car stayed out of the wall
    assert harness.spin_until(lambda: bridge.drive.sim.time > refused_at + 0.5)
    assert grid.is_free(bridge.drive.truth()[:2])
    assert not bridge.finished.done()


def test_the_bridges_messages_are_well_formed_and_those_of_the_scenario(harness, tmp_path):
    path = write_scenario(tmp_path, "default", 1.0)
    recorder = Recorder(harness)
    bridge = start_bridge(harness, scenario=path, rate=0.0, wait_for_filter=False)
    assert harness.spin_until(bridge.finished.done)
    end_ns = 10**9  # the scenario's 1 s; its last physics step has a scan and an odometry message
    assert harness.spin_until(
        lambda: (
            len(recorder.scans) == bridge.scans_published
            and len(recorder.odometry) == bridge.odometry_published
            and end_ns in recorder.truth
            and recorder.clock
            and stamp_to_nanoseconds(recorder.clock[-1].clock) == end_ns
        )
    )
    scenario = load_scenario(path)
    lidar = scenario.sim.lidar

    # The same scenario and seed stepped here give the very messages the bridge sent.
    reference = ScenarioDrive(scenario, seed_streams(scenario.seed)[0])
    events = []
    truth_at = {}
    for _ in range(reference.steps):
        step = reference.step()
        events += step
        if any(isinstance(e, (LaserScan, Odometry)) for e in step):
            truth_at[round(reference.sim.time * 1e9)] = reference.truth()
    reference.close()
    scans = [e for e in events if isinstance(e, LaserScan)]
    odometry = [e for e in events if isinstance(e, Odometry)]
    assert len(recorder.scans) == len(scans) == 40
    assert len(recorder.odometry) == len(odometry) == 50

    for msg, scan in zip(recorder.scans, scans, strict=True):
        assert msg.header.frame_id == "laser"
        assert stamp_to_seconds(msg.header.stamp) == pytest.approx(scan.stamp, abs=1e-9)
        assert msg.ranges.typecode == "f" and len(msg.ranges) == lidar.num_beams
        assert np.array_equal(np.frombuffer(msg.ranges, dtype=np.float32), scan.ranges)
        assert msg.angle_min == np.float32(-lidar.field_of_view / 2)
        assert msg.angle_increment == np.float32(lidar.field_of_view / (lidar.num_beams - 1))
        assert msg.angle_max == pytest.approx(lidar.field_of_view / 2, abs=1e-5)
        assert (msg.range_min, msg.range_max) == (np.float32(lidar.range_min), np.float32(lidar.range_max))
        assert msg.scan_time == np.float32(1.0 / lidar.rate_hz)
    for msg, vesc in zip(recorder.odometry, odometry, strict=True):
        assert (msg.header.frame_id, msg.child_frame_id) == ("odom", "base_link")
        assert np.allclose(pose_from_msg(msg.pose.pose), vesc.pose, atol=1e-12)
        assert msg.twist.twist.linear.x == vesc.vx and msg.twist.twist.angular.z == vesc.omega

    assert sorted(recorder.truth) == sorted(truth_at)  # one true pose per physics step with a sensor message
    for key, msg in recorder.truth.items():
        assert (msg.header.frame_id, msg.child_frame_id) == ("map", "base_link")
        assert np.allclose(pose_from_msg(msg.pose.pose), truth_at[key], atol=1e-12)
    scan_stamps = {stamp_to_nanoseconds(m.header.stamp) for m in recorder.scans}
    assert scan_stamps <= set(recorder.truth)

    clock = [stamp_to_nanoseconds(m.clock) for m in recorder.clock]
    assert clock == sorted(set(clock)), "/clock went back or repeated"
    assert max(scan_stamps) <= clock[-1]

    # TF, kept on the node where no TF backend is installed (said once).
    laser, odom = bridge.laser_transform, bridge.odom_transform
    assert (laser.header.frame_id, laser.child_frame_id) == ("base_link", "laser")
    assert laser.transform.translation.x == lidar.offset_x
    assert (odom.header.frame_id, odom.child_frame_id) == ("odom", "base_link")
    assert odom.header.stamp == recorder.odometry[-1].header.stamp
    assert odom.transform.translation.x == recorder.odometry[-1].pose.pose.position.x
    assert len([w for w in harness.warnings(BRIDGE) if "no transform is broadcast" in w]) == 1
    assert harness.wait_for_warning(
        "over at 1.000 s: 40 scans and 50 odometry messages", node_name=BRIDGE, level=Log.INFO
    )

    # A subscriber that comes late still gets the map (transient local).
    maps = []
    harness.node.create_subscription(OccupancyGridMsg, "/map", maps.append, MAP_QOS)
    assert harness.spin_until(lambda: maps)
    assert maps[0].header.frame_id == "map"
    assert grid_from_msg(maps[0]).digest == bridge.drive.grid.digest


def test_the_bridge_holds_at_its_first_scan_resending_it_and_initialpose_until_an_estimate_comes_back(
    harness, tmp_path
):
    offset = {"x": 0.3, "y": -0.2, "theta_deg": 10.0}
    path = write_scenario(tmp_path, "default", 30.0, initial_estimate={"offset": offset})
    recorder = Recorder(harness)
    initial_poses = []
    harness.node.create_subscription(PoseWithCovarianceStamped, "/initialpose", initial_poses.append, 10)
    estimate_pub = harness.node.create_publisher(OdometryMsg, "/pf/pose/odom", 10)
    bridge = start_bridge(harness, scenario=path, rate=0.0)  # this test plays the filter

    assert harness.spin_until(lambda: len(initial_poses) >= 2), "/initialpose was not sent again"
    assert bridge.drive.sim.time == pytest.approx(0.025)  # held at the first scan
    assert {stamp_to_nanoseconds(m.header.stamp) for m in recorder.scans} == {25_000_000}
    first = initial_poses[0]
    assert first.header.frame_id == "map"
    assert np.allclose(pose_from_msg(first.pose.pose), (0.3, -0.2, math.radians(10.0)), atol=1e-12)
    std = bridge.settings.scenario.initial_estimate.std
    assert np.allclose(covariance_from_ros(first.pose.covariance), np.diag(np.square(std)), atol=1e-15)

    answer = odometry_msg(recorder.scans[0].header.stamp, "map", "base_link_pf", (0.01, 0.0, 0.0))
    estimate_pub.publish(answer)
    assert harness.spin_until(lambda: bridge.drive.sim.time > 0.5), "the simulation did not start"
    assert np.allclose(bridge.estimate, (0.01, 0.0, 0.0))
    assert all(m.pose == first.pose for m in initial_poses)  # the same initial estimate each time


def test_the_bridge_refuses_missing_ill_typed_and_out_of_range_parameters(ros_context, tmp_path):
    default = ROOT / "scenarios" / "default.toml"
    with pytest.raises(ParameterError, match="'scenario': required"):
        SimulatorBridge(context=ros_context)
    with pytest.raises(ParameterError, match=r"'scenario': .*no such file"):
        SimulatorBridge(parameters={"scenario": tmp_path / "missing.toml"}, context=ros_context)
    with pytest.raises(ParameterError, match=r"'rate': expected a number, got '2'"):
        SimulatorBridge(
            parameters={"scenario": default}, parameter_overrides=[Parameter("rate", value="2")], context=ros_context
        )
    with pytest.raises(ParameterError, match=r"'rate': expected 0\.0"):
        SimulatorBridge(parameters={"scenario": default, "rate": -1}, context=ros_context)
    with pytest.raises(ParameterError, match="unknown parameter 'speed'"):
        SimulatorBridge(parameters={"scenario": default, "speed": 1.0}, context=ros_context)


def test_the_bridge_process_exits_1_on_a_bad_parameter_naming_it():
    process = subprocess.run(
        [*BRIDGE_COMMAND, "-p", "rate:=-1.0", "-p", f"scenario:={ROOT / 'scenarios' / 'default.toml'}"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert process.returncode == 1
    assert "parameter 'rate': expected 0.0 (as fast as possible) or a positive number, got -1.0" in process.stderr


def test_the_bridge_process_waits_for_a_filter_and_stops_on_ctrl_c(harness):
    process = subprocess.Popen(
        [*BRIDGE_COMMAND, "-p", f"scenario:={ROOT / 'scenarios' / 'default.toml'}"],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        # A fresh process may compile numba kernels whose cache is cold (a fresh clone): allow for it.
        started = harness.wait_for_warning(
            "waiting for a node to subscribe", node_name=BRIDGE, level=Log.INFO, timeout_s=PROCESS_START_S
        )
        assert started
    finally:
        process.send_signal(signal.SIGINT)
        output, _ = process.communicate(timeout=30)
    assert process.returncode == 0, output
