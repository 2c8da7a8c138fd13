"""Bad messages against the running node: each gives a warning, never a NaN, and the node keeps working."""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("rclpy", reason="rclpy is not installed (python3 tasks.py installs requirements/ros.txt)")

from geometry_msgs.msg import PoseWithCovarianceStamped

from localization.map import load_map
from localization.ros.bench.synthetic_car import SyntheticCar
from localization.ros.conversions import covariance_to_ros, pose_to_msg, seconds_to_stamp
from localization.ros.map_messages import grid_to_msg
from localization.ros.scan_messages import scan_to_msg

from .harness import T0, all_finite

START = np.array([5.0, 0.0, 0.0])
SMALL = {"range_method": "ray_marching", "num_particles": 100, "seed": 1, "lidar_offset_x": 0.275}


@pytest.fixture(scope="module")
def grid():
    return load_map("basement_loop")


@pytest.fixture
def car(grid):
    return SyntheticCar(grid, START, speed=0.0, rng=np.random.default_rng(2))


def bad_scan(harness, car, t, **fields):
    """A scan at ``t`` whose fields are then overwritten with ``fields``."""
    msg = scan_to_msg(car.scan(0.0), car.angle_min, car.angle_increment, seconds_to_stamp(t))
    for name, value in fields.items():
        setattr(msg, name, value)
    harness.scan_pub.publish(msg)


def invalid_ranges(harness, pf, car):
    ranges = car.scan(0.0)
    ranges[::7], ranges[1::7], ranges[2::7] = np.nan, np.inf, -1.0
    before = len(harness.poses)
    harness.publish_scan(ranges, T0 + 0.1, car)
    assert harness.spin_until(lambda: len(harness.poses) > before), "a scan with invalid ranges is still used"
    return "NaN or negative"


def ranges_disagree_with_angles(harness, pf, car):
    bad_scan(harness, car, T0 + 0.1, angle_max=float(car.angle_min + 540 * car.angle_increment))
    return "describe 541 beams"


def zero_angle_increment(harness, pf, car):
    bad_scan(harness, car, T0 + 0.1, angle_increment=0.0)
    return "angle_increment is 0"


def nan_angle_increment(harness, pf, car):
    bad_scan(harness, car, T0 + 0.1, angle_increment=math.nan)
    return "not finite"


def repeated_scan_stamp(harness, pf, car):
    harness.publish_scan(car.scan(0.0), T0, car)
    return "same stamp"


def scan_stamp_going_back(harness, pf, car):
    harness.publish_scan(car.scan(0.0), T0 - 5.0, car)  # while the odometry clock stays: dropped
    return "before the previous one, while the odometry clock did not go back"


def scan_stamp_jumping(harness, pf, car):
    harness.publish_scan(car.scan(0.0), T0 + 30.0, car)
    return "its clock disagrees with both"


def scan_and_odometry_pausing(harness, pf, car):
    before = len(harness.poses)
    harness.publish_odometry(T0 + 30.0, car.twist)
    assert harness.spin_until(lambda: pf.localizer.odometry_clock_s == T0 + 30.0)
    harness.publish_scan(car.scan(0.0), T0 + 30.0, car)
    assert harness.spin_until(lambda: len(harness.poses) > before), "a scan after a pause of both is still used"
    return "since the previous scan"


def odometry_stamp_going_back(harness, pf, car):
    harness.publish_odometry(T0 - 1.0, car.twist)
    return "is not after the previous stamp"


def odometry_stamp_jumping(harness, pf, car):
    harness.publish_odometry(T0 + 10.0, (0.0, 0.0, 0.0))
    return "gap of"


def nan_twist(harness, pf, car):
    harness.publish_odometry(T0 + 0.02, (math.nan, 0.0, 0.0))
    return "non-finite"


def nan_quaternion_on_initialpose(harness, pf, car):
    msg = _initial_pose(START)
    msg.pose.pose.orientation.w = math.nan
    harness.initialpose_pub.publish(msg)
    return "ignored /initialpose: quaternion has a non-finite component"


def initialpose_in_another_frame(harness, pf, car):
    harness.publish_initial_pose(START, frame_id="odom")
    return "ignored /initialpose in frame 'odom'"


def nan_covariance_on_initialpose(harness, pf, car):
    before = pf.particle_filter.particles
    msg = _initial_pose(START)
    msg.pose.covariance[0] = math.nan
    harness.initialpose_pub.publish(msg)
    assert harness.spin_until(lambda: not np.array_equal(pf.particle_filter.particles, before))
    spread = np.std(pf.particle_filter.particles, axis=0)
    assert spread == pytest.approx([0.1, 0.1, 0.1], rel=0.3)  # initial_position_std and initial_heading_std
    return "covariance is not finite"


def zero_stamp(harness, pf, car):
    before = len(harness.poses)
    harness.publish_odometry(0.0, car.twist)
    assert harness.spin_until(lambda: pf.localizer.odometry_clock_s > T0 + 60.0)  # the node's clock: now
    harness.publish_scan(car.scan(0.0), 0.0, car)
    assert harness.spin_until(lambda: len(harness.poses) > before)
    assert harness.poses[-1].header.stamp.sec > 0  # the node's clock stood in for the missing stamp
    return "stamped 0"


def _initial_pose(pose):
    msg = PoseWithCovarianceStamped()
    msg.header.frame_id = "map"
    msg.pose.pose = pose_to_msg(pose)
    msg.pose.covariance = covariance_to_ros(np.diag([0.01, 0.01, 0.01]))
    return msg


CASES = [
    invalid_ranges,
    ranges_disagree_with_angles,
    zero_angle_increment,
    nan_angle_increment,
    repeated_scan_stamp,
    scan_stamp_going_back,
    scan_stamp_jumping,
    scan_and_odometry_pausing,
    odometry_stamp_going_back,
    odometry_stamp_jumping,
    nan_twist,
    nan_quaternion_on_initialpose,
    initialpose_in_another_frame,
    nan_covariance_on_initialpose,
    zero_stamp,
]


@pytest.mark.parametrize("case", CASES, ids=[case.__name__ for case in CASES])
def test_a_bad_message_is_warned_about_and_the_node_keeps_working(harness, car, case):
    pf = harness.start_filter(map_yaml="basement_loop", **SMALL)
    harness.initialize(pf, START)
    harness.publish_odometry(T0, car.twist)
    harness.scan_and_wait(car.scan(0.0), T0, car)

    expected = case(harness, pf, car)
    assert harness.wait_for_warning(expected), f"no warning containing {expected!r}: {harness.warnings()}"
    after = T0 + 60.0  # later than every stamp a case sends
    harness.publish_odometry(after - 0.02, car.twist)
    harness.publish_odometry(after, car.twist)
    assert harness.spin_until(lambda: pf.localizer.odometry_clock_s == after)
    pose = harness.scan_and_wait(car.scan(0.0), after, car)
    assert np.hypot(pose.pose.pose.position.x - START[0], pose.pose.pose.position.y - START[1]) < 0.5
    assert all(all_finite(msg) for msg in harness.poses)


def test_odometry_and_scans_before_the_map_are_ignored_until_it_arrives(harness, grid, car):
    pf = harness.start_filter(**SMALL)  # map from /map
    harness.publish_odometry(T0, car.twist)
    harness.publish_scan(car.scan(0.0), T0, car)
    assert harness.wait_for_warning("no map yet: odometry is not applied")
    assert harness.wait_for_warning("no map yet: scans are ignored")
    assert harness.poses == []
    harness.publish_map(grid)
    assert harness.spin_until(lambda: pf.particle_filter is not None)
    harness.initialize(pf, START)
    pose = harness.scan_and_wait(car.scan(0.0), T0 + 0.025, car)
    assert all_finite(pose)


def test_scans_before_initialisation_are_ignored_unless_global_localization_is_on(harness, car):
    pf = harness.start_filter(map_yaml="basement_loop", **SMALL)
    harness.publish_scan(car.scan(0.0), T0, car)
    assert harness.wait_for_warning("not initialised: scans are ignored")
    harness.spin_for()
    assert harness.poses == [] and not pf.initialized


def test_global_localization_spreads_the_particles_over_the_free_space(harness, grid):
    pf = harness.start_filter(map_yaml="basement_loop", global_localization=True, **SMALL)
    assert pf.initialized
    particles = pf.particle_filter.particles
    assert np.all(grid.is_free(particles[:, :2]))
    assert np.ptp(particles[:, 0]) > 30.0 and np.ptp(particles[:, 1]) > 20.0  # a 60 m x 40 m map


def test_a_map_message_that_cannot_be_used_is_warned_about_and_the_node_waits_for_a_good_one(harness, grid):
    pf = harness.start_filter(**SMALL)
    msg = grid_to_msg(grid, seconds_to_stamp(T0))
    msg.info.width += 1  # data no longer width x height
    harness.map_pub.publish(msg)
    assert harness.wait_for_warning("ignored a map message: map data has")
    assert pf.particle_filter is None
    harness.publish_map(grid)
    assert harness.spin_until(lambda: pf.particle_filter is not None)
    assert pf.particle_filter.grid.digest == grid.digest
