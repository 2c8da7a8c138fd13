"""The node end to end on basement_loop: synthetic scans and odometry in, a converging pose out, frames and TF."""

from __future__ import annotations

import math

import numba
import numpy as np
import pytest

pytest.importorskip("rclpy", reason="rclpy is not installed (python3 tasks.py installs requirements/ros.txt)")

from localization.geometry import compose, wrap_angle
from localization.map import load_map
from localization.ros.bench.synthetic_car import SyntheticCar
from localization.ros.conversions import (
    covariance_from_ros,
    pose_from_msg,
    stamp_to_seconds,
)

from .harness import FAST, T0, all_finite, transform_to_pose

START = np.array([5.0, 0.0, 0.0])  # in basement_loop's long hallway, with doorways and an alcove in range
INITIAL_GUESS = START + np.array([0.5, 0.3, 0.1])  # 0.58 m and 0.1 rad off


@pytest.fixture(scope="module")
def grid():
    return load_map("basement_loop")


def car_on(grid, start=START):
    return SyntheticCar(grid, start, speed=1.0, lidar_offset_x=0.275, rng=np.random.default_rng(7))


def test_the_pose_converges_to_the_truth_with_finite_covariance_and_the_labs_frames(harness, grid):
    pf = harness.start_filter(**FAST)
    harness.initialize(pf, INITIAL_GUESS)
    truth, estimates = harness.drive(car_on(grid), duration=2.0)

    errors = np.hypot(*(estimates[:, :2] - truth[:, :2]).T)
    assert errors[-20:].max() < 0.15, f"position errors over the last half second: {errors[-20:]}"
    assert np.abs(wrap_angle(estimates[-20:, 2] - truth[-20:, 2])).max() < 0.05
    last = harness.poses[-1]
    assert (last.header.frame_id, last.child_frame_id) == ("map", "base_link_pf")
    assert all(all_finite(msg) for msg in harness.poses)
    covariance = covariance_from_ros(last.pose.covariance)
    assert np.allclose(covariance, covariance.T)
    assert np.all(np.linalg.eigvalsh(covariance) >= -1e-12)
    assert 0 < covariance[0, 0] < 0.15**2 and 0 < covariance[1, 1] < 0.15**2
    full = np.asarray(last.pose.covariance).reshape(6, 6)
    assert np.count_nonzero(full[[2, 3, 4], :]) == 0  # z, roll and pitch carry nothing
    assert last.twist.twist.linear.x == pytest.approx(1.0)  # the latest odometry twist
    assert harness.spin_until(lambda: len(harness.convergence) >= len(harness.poses))
    assert all(0.0 <= c.data <= 100.0 for c in harness.convergence)
    assert harness.convergence[-1].data > 50.0


def test_initialpose_reinitialises_the_particles_around_the_given_pose(harness, grid):
    pf = harness.start_filter(**FAST)
    elsewhere = np.array([-10.0, 0.0, math.pi - 0.01])  # near the +-pi seam
    harness.initialize(pf, elsewhere, covariance=np.diag([0.04, 0.09, 0.01]))
    particles = pf.particle_filter.particles
    assert np.allclose(particles[:, :2].mean(axis=0), elsewhere[:2], atol=0.05)
    assert np.std(particles[:, 0]) == pytest.approx(0.2, rel=0.2)
    assert np.std(particles[:, 1]) == pytest.approx(0.3, rel=0.2)
    heading_offsets = wrap_angle(particles[:, 2] - elsewhere[2])
    assert np.std(heading_offsets) == pytest.approx(0.1, rel=0.2)

    again = np.array([5.2, 0.1, 0.0])
    harness.initialize(pf, again)
    assert np.allclose(pf.particle_filter.particles[:, :2].mean(axis=0), again[:2], atol=0.1)


def test_particles_are_published_decimated_in_the_map_frame(harness, grid):
    pf = harness.start_filter(**FAST, particle_decimation=8)
    harness.initialize(pf, START)
    car = car_on(grid)
    assert harness.spin_until(lambda: harness.node.count_subscribers("/pf/particles") > 0)
    harness.publish_odometry(T0, car.twist)
    harness.scan_and_wait(car.scan(0.0), T0, car)
    assert harness.spin_until(lambda: len(harness.particles) > 0)
    cloud = harness.particles[-1]
    assert cloud.header.frame_id == "map"
    assert len(cloud.poses) == 200 // 8
    positions = np.array([[p.position.x, p.position.y] for p in cloud.poses])
    assert np.all(np.hypot(*(positions - START[:2]).T) < 1.0)


def test_tf_in_the_labs_mode_places_the_particle_filter_frame_at_the_estimate(harness, grid):
    pf = harness.start_filter(**FAST, publish_tf="particle_filter_frame")
    harness.initialize(pf, START)
    harness.drive(car_on(grid), duration=0.3)
    transform, pose = pf.latest_transform, harness.poses[-1]
    assert (transform.header.frame_id, transform.child_frame_id) == ("map", "base_link_pf")
    assert transform.header.stamp == pose.header.stamp
    placed = transform_to_pose(transform)
    assert np.allclose(placed, pose_from_msg(pose.pose.pose), atol=1e-9)


def test_tf_in_the_nav2_mode_is_map_to_odom_and_composes_with_the_odometry_to_the_estimate(harness, grid):
    pf = harness.start_filter(**FAST, publish_tf="odom", particle_filter_frame="base_link", transform_tolerance=0.2)
    # A tight start: this is about the transforms. From RViz's spread, 200 particles settle along the hallway
    # wrongly in a few seeds of 40 (the convergence test covers that start).
    harness.initialize(pf, START, covariance=np.diag([0.05**2, 0.05**2, 0.05**2]))
    car = car_on(grid)
    _, estimates = harness.drive(car, duration=1.0)
    transform, pose = pf.latest_transform, harness.poses[-1]
    assert (transform.header.frame_id, transform.child_frame_id) == ("map", "odom")
    assert stamp_to_seconds(transform.header.stamp) == pytest.approx(stamp_to_seconds(pose.header.stamp) + 0.2)
    map_to_odom = transform_to_pose(transform)
    # map -> odom (+) odom -> base_link is the estimate, with the dead-reckoned pose of the last odometry message
    # before the scan (one 20 ms odometry step, 2 cm, of slack in case DDS delivered that message after the scan).
    last_odometry_t = np.floor((stamp_to_seconds(pose.header.stamp) - T0) * 50 + 1e-9) / 50
    through_odom = compose(map_to_odom, car.odometry_pose(last_odometry_t))
    assert np.hypot(*(through_odom[:2] - estimates[-1][:2])) < 0.025
    assert abs(wrap_angle(through_odom[2] - estimates[-1][2])) < 1e-9
    # The odom frame sits at the start in the map, so map -> odom is the start up to the filter's error.
    assert np.hypot(*(map_to_odom[:2] - START[:2])) < 0.15


@pytest.mark.parametrize("threads", [1, numba.config.NUMBA_NUM_THREADS])
def test_num_threads_sets_the_filters_kernels_threads_in_the_callbacks_thread(harness, grid, threads):
    pf = harness.start_filter(**FAST, num_threads=threads)
    harness.initialize(pf, START)
    car = car_on(grid)
    numba.set_num_threads(numba.config.NUMBA_NUM_THREADS if threads == 1 else 1)
    harness.scan_and_wait(car.scan(0.0), T0, car)
    assert numba.get_num_threads() == threads  # this thread spun the executor that ran the scan callback
