"""Where the map comes from (map_yaml or the /map topic), and time (message stamps, use_sim_time and /clock)."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("rclpy", reason="rclpy is not installed (python3 tasks.py installs requirements/ros.txt)")

from rosgraph_msgs.msg import Clock

from localization.map import OccupancyGrid, load_map
from localization.ros.bench.synthetic_car import SyntheticCar
from localization.ros.conversions import seconds_to_stamp, stamp_to_seconds

from .harness import T0

START = np.array([5.0, 0.0, 0.0])
SMALL = {"range_method": "ray_marching", "num_particles": 100, "seed": 4, "lidar_offset_x": 0.275}


@pytest.fixture(scope="module")
def grid():
    return load_map("basement_loop")


def test_map_yaml_loads_the_map_at_start_up_by_name(harness, grid):
    pf = harness.start_filter(map_yaml="basement_loop", **SMALL)
    assert pf.particle_filter is not None
    assert pf.particle_filter.grid.digest == grid.digest
    assert harness.node.count_subscribers("/map") == 0  # with map_yaml the topic is not used


def test_the_map_topic_gives_the_same_map_and_a_republished_map_changes_nothing(harness, grid):
    pf = harness.start_filter(**SMALL)
    assert pf.particle_filter is None
    harness.publish_map(grid)
    assert harness.spin_until(lambda: pf.particle_filter is not None)
    assert pf.particle_filter.grid.digest == grid.digest
    assert pf.particle_filter.grid.resolution == 0.05
    first = pf.particle_filter
    harness.initialize(pf, START)
    particles = first.particles
    harness.publish_map(grid)
    harness.spin_for()
    assert pf.particle_filter is first
    assert np.array_equal(pf.particle_filter.particles, particles)


def test_a_new_map_rebuilds_the_filter_and_keeps_the_belief(harness, grid):
    pf = harness.start_filter(**SMALL)
    harness.publish_map(grid)
    assert harness.spin_until(lambda: pf.particle_filter is not None)
    harness.initialize(pf, START)
    particles = pf.particle_filter.particles
    occupied = grid.occupied.copy()
    occupied[:5, :5] = True  # a changed corner, far from the car
    changed = OccupancyGrid(occupied, grid.known, grid.resolution, grid.origin)
    harness.publish_map(changed)
    assert harness.spin_until(lambda: pf.particle_filter.grid.digest == changed.digest)
    assert pf.initialized
    assert np.array_equal(pf.particle_filter.particles, particles)


def test_use_sim_time_follows_clock_and_outputs_carry_the_scan_stamps(harness, grid):
    pf = harness.start_filter(map_yaml="basement_loop", use_sim_time=True, **SMALL)
    harness.clock_pub.publish(Clock(clock=seconds_to_stamp(5000.0)))
    assert harness.spin_until(lambda: pf.get_clock().now().nanoseconds == 5000 * 10**9)
    harness.initialize(pf, START)
    car = SyntheticCar(grid, START, speed=0.0, rng=np.random.default_rng(5))
    harness.publish_odometry(T0, car.twist)
    pose = harness.scan_and_wait(car.scan(0.0), T0, car)
    assert stamp_to_seconds(pose.header.stamp) == T0  # the message's stamp, not the clock's
    # Sources that stamp nothing (0) get the node's clock: sim time here.
    harness.publish_odometry(0.0, car.twist)
    assert harness.spin_until(lambda: pf.localizer.odometry_clock_s == 5000.0)
    pose = harness.scan_and_wait(car.scan(0.0), 0.0, car)
    assert stamp_to_seconds(pose.header.stamp) == 5000.0
