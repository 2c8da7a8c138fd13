"""The simulator: sensor rates on one clock, determinism, collisions, unmapped obstacles, teleport and reset."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import box_room

from localization.map import load_map
from localization.raycast import range_method
from racesim.car import GRAVITY, RSS
from racesim.lidar import LidarConfig
from racesim.messages import Collision, LaserScan, Odometry
from racesim.simulator import SimConfig, Simulator
from racesim.vesc import VescConfig
from racesim.world import FrictionPatch, Obstacle, Rectangle, World

NOISE_FREE = LidarConfig(sigma_hit_m=0.0, p_short=0.0, p_dropout=0.0, p_random=0.0)


@pytest.fixture(scope="module")
def room():
    return box_room(8.0)


@pytest.fixture
def sim(room):
    simulator = Simulator(room, seed=1, start_pose=(-2.0, 0.0, 0.0))
    yield simulator
    simulator.close()


def test_sensors_keep_their_rates_on_one_clock(sim):
    sim.command(1.0, 0.1)
    events = sim.advance(2.0)
    stamps = [e.stamp for e in events]
    scans = [e for e in events if isinstance(e, LaserScan)]
    odometry = [e for e in events if isinstance(e, Odometry)]
    assert np.all(np.diff([s.stamp for s in scans]) == pytest.approx(0.025))
    assert np.all(np.diff([o.stamp for o in odometry]) == pytest.approx(0.02))
    assert len(odometry) == 100 and len(scans) == 80
    assert stamps == sorted(stamps)
    assert sim.time == pytest.approx(2.0)


def test_a_sensor_faster_than_the_physics_is_refused_and_one_as_fast_measures_every_step(room):
    # At 500 Hz on 200 Hz physics the lidar scanned once a step, 200 times a second, not 500.
    with pytest.raises(ValueError, match=r"lidar.rate_hz: expected at most physics_hz \(200 Hz\).*got 500.0"):
        SimConfig(lidar=LidarConfig(rate_hz=500.0, sweep_time=0.002))
    with pytest.raises(ValueError, match=r"vesc.rate_hz: expected at most physics_hz \(400 Hz\).*got 401.0"):
        SimConfig(physics_hz=400.0, vesc=VescConfig(rate_hz=401.0))
    config = SimConfig(lidar=LidarConfig(rate_hz=200.0, sweep_time=0.005), vesc=VescConfig(rate_hz=200.0))
    simulator = Simulator(room, config, start_pose=(-2.0, 0.0, 0.0))
    events = simulator.advance(0.5)
    simulator.close()
    assert sum(isinstance(e, LaserScan) for e in events) == sum(isinstance(e, Odometry) for e in events) == 100


def test_same_seed_same_run_bit_for_bit(room):
    def run(seed):
        simulator = Simulator(room, seed=seed, start_pose=(-2.0, 0.0, 0.0))
        simulator.command(2.0, 0.2)
        events = simulator.advance(1.5)
        truth = simulator.ground_truth().pose
        simulator.close()
        scans = np.concatenate([e.ranges for e in events if isinstance(e, LaserScan)])
        odometry = np.array([(e.vx, e.omega, *e.pose) for e in events if isinstance(e, Odometry)])
        return scans, odometry, truth

    a, b, c = run(7), run(7), run(8)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    assert not np.array_equal(a[0], c[0]) and not np.array_equal(a[1], c[1])
    np.testing.assert_array_equal(a[2], c[2])  # the physics has no noise: the truth is the same


def test_a_wall_stops_the_car_and_is_reported(sim):
    sim.command(2.0, 0.0)
    events = sim.advance(4.0)
    collisions = [e for e in events if isinstance(e, Collision)]
    assert collisions and collisions[0].other == "wall"
    assert collisions[0].position[0] == pytest.approx(4.0, abs=0.05)  # the box room's wall at x = 4 m
    assert collisions[0].speed > 1.5
    pose = sim.ground_truth().pose
    # base_link stays inside the room: the nose (0.45 m ahead of the rear axle) against the wall.
    assert 3.3 < pose[0] < 3.6
    assert sim.collisions == collisions


def test_a_car_pinned_against_a_wall_spins_its_wheels_and_odometry_reports_them(sim):
    sim.command(2.0, 0.0)
    sim.advance(3.0)  # 5.5 m from the wall at 2 m/s: against it after about 2.9 s
    odometry, speeds = [], []
    for _ in range(200):
        odometry += [e for e in sim.step() if isinstance(e, Odometry)]
        speeds.append(np.hypot(*sim.ground_truth().velocity[:2]))
    assert max(speeds) < 0.01 and sim.car.wheel_speed == 2.0
    assert np.mean([o.vx for o in odometry]) == pytest.approx(2.0, rel=0.01)  # 1 % speed noise
    start = sim.ground_truth().pose[0]
    sim.command(-1.0, 0.0)
    sim.advance(1.0)
    assert start - sim.ground_truth().pose[0] > 0.6  # it backs out (after 0.23 s of reversing the motor)


@pytest.mark.parametrize(
    ("patch_x", "friction"),
    [
        # No patch, both axles on it, and only the rear axle on it (base_link at x = -2, the front 0.325 m ahead):
        # the launch's acceleration is g times the load-weighted mu, the rear axle carrying 0.165 / 0.325 of the
        # weight: 0.7, 0.2, and 0.2 x 0.508 + 0.7 x 0.492 = 0.446.
        (None, RSS.friction),
        (-2.0, 0.2),
        (-2.9, 0.2 * 0.165 / 0.325 + 0.7 * 0.16 / 0.325),
    ],
)
def test_each_axle_grips_with_the_friction_under_it(room, patch_x, friction):
    world = World(room)
    if patch_x is not None:  # 2 m long, its east edge at patch_x + 1 m: under the front axle at -1.675 or not
        world.friction_patches["ice"] = FrictionPatch(Rectangle(patch_x, 0.0, 2.0, 2.0), 0.2)
    simulator = Simulator(room, start_pose=(-2.0, 0.0, 0.0), world=world)
    simulator.command(8.0, 0.0)
    simulator.advance(0.1)
    speed = simulator.ground_truth().velocity[0]
    simulator.close()
    assert speed / 0.1 == pytest.approx(friction * GRAVITY, rel=0.03)


def test_a_slippery_patch_lengthens_the_braking_distance():
    floor = box_room(30.0)

    def braking_distance(friction):
        world = World(floor)
        world.friction_patches["wet"] = FrictionPatch(Rectangle(0.0, 0.0, 20.0, 4.0), friction)
        simulator = Simulator(floor, start_pose=(-12.0, 0.0, 0.0), world=world)
        simulator.command(4.0, 0.0)
        simulator.advance(3.0)  # at 4 m/s, on the patch
        start = simulator.ground_truth().pose[0]
        simulator.command(0.0, 0.0)
        simulator.advance(3.0)
        stop = simulator.ground_truth().pose[0]
        simulator.close()
        return stop - start

    # Locked wheels slide at mu g: v^2 / (2 mu g) = 1.17 m on the dry floor, 4.08 m at mu 0.2.
    assert braking_distance(0.7) == pytest.approx(4.0**2 / (2 * 0.7 * GRAVITY), rel=0.05)
    assert braking_distance(0.2) == pytest.approx(4.0**2 / (2 * 0.2 * GRAVITY), rel=0.05)


def test_unmapped_obstacles_are_seen_and_hit_but_not_in_the_map(sim, room):
    ahead = sim.scan().ranges[540]
    # The wall's face is at x = 4 m; the lidar sees it half a cell deeper, at its cell's centre.
    assert ahead == pytest.approx(4.0 + room.resolution / 2 - (-2.0 + 0.275), abs=0.05)
    sim.add_obstacle(Obstacle("crate", pose=(0.0, 0.0, 0.0), size=(0.4, 0.4)))
    assert sim.scan().ranges[540] == pytest.approx(0.0 - 0.2 - (-2.0 + 0.275), abs=0.05)
    assert room.is_free([0.0, 0.0])  # the filter's map knows nothing of it
    sim.command(1.5, 0.0)
    collisions = [e for e in sim.advance(2.0) if isinstance(e, Collision)]
    assert collisions and collisions[0].other == "crate"
    sim.remove_obstacle("crate")
    assert sim.scan().ranges[540] > 3.0


def test_obstacles_move_with_their_velocity(sim):
    sim.add_obstacle(Obstacle("walker", pose=(1.0, 2.0, 0.0), radius=0.2, velocity=(0.0, -1.0, 0.0)))
    sim.advance(1.0)
    x, y, _ = sim.world.obstacle_poses()["walker"]
    assert (x, y) == pytest.approx((1.0, 1.0), abs=1e-9)


def test_teleport_is_invisible_to_odometry(sim):
    sim.command(1.0, 0.0)
    before = [e for e in sim.advance(1.0) if isinstance(e, Odometry)][-1].pose
    sim.teleport((1.0, 2.0, 1.0))
    np.testing.assert_allclose(sim.ground_truth().pose, [1.0, 2.0, 1.0], atol=1e-12)
    after = next(e for e in sim.advance(0.05) if isinstance(e, Odometry)).pose
    assert np.hypot(*(after[:2] - before[:2])) < 0.05  # the dead-reckoned pose carries on where it was
    with pytest.raises(ValueError, match="teleport pose"):
        sim.teleport((4.5, 0.0, 0.0))


def test_a_seeded_reset_equals_a_fresh_simulator(room):
    fresh = Simulator(room, seed=3, start_pose=(-2.0, 0.0, 0.0))
    fresh.command(2.0, 0.3)
    expected = [e.ranges for e in fresh.advance(1.0) if isinstance(e, LaserScan)]
    fresh.close()
    used = Simulator(room, seed=99, start_pose=(0.0, 0.0, 1.0))
    used.command(3.0, -0.2)
    used.advance(2.0)
    used.reset((-2.0, 0.0, 0.0), seed=3)
    used.command(2.0, 0.3)
    again = [e.ranges for e in used.advance(1.0) if isinstance(e, LaserScan)]
    used.close()
    for a, b in zip(expected, again, strict=True):
        np.testing.assert_array_equal(a, b)


def test_one_world_hosts_one_car_at_a_time(room):
    world = World(room)
    first = Simulator(room, world=world, start_pose=(-2.0, 0.0, 0.0))
    bodies = len(world.space.bodies)
    first.close()
    second = Simulator(room, world=world, start_pose=(2.0, 0.0, 0.0))
    assert len(world.space.bodies) == bodies
    second.close()


def test_commands_are_clipped_or_refused(sim):
    report = sim.command(50.0, -1.0)
    assert report.speed == 10.0 and report.steering == -0.34
    assert report.speed_clipped and report.steering_clipped
    assert not sim.command(1.0, 0.1).speed_clipped
    with pytest.raises(ValueError, match="finite"):
        sim.command(float("nan"), 0.0)
    with pytest.raises(ValueError, match="inside a wall or off the map"):
        Simulator(box_room(8.0), start_pose=(3.9, 0.0, 0.0))


def test_disturbance_hooks(sim):
    sim.command(1.0, 0.0)
    sim.advance(1.0)
    sim.lidar_blocked = True
    assert np.all(np.isinf(sim.scan().ranges))
    sim.odometry_bias = (0.5, 0.0)
    odometry = [e for e in sim.advance(0.2) if isinstance(e, Odometry)]
    assert np.mean([o.vx for o in odometry]) == pytest.approx(1.5, rel=0.05)


@pytest.mark.parametrize("map_name", ["basement_loop", "stata_basement"])
def test_the_noise_free_lidar_returns_the_filters_exact_ranges(map_name, request):
    """The simulator's walls are the faces of the map's blocked cells and its lidar sees them half a cell deeper:
    the filter's ray convention. So with the lidar's noise off, every beam is the exact method's range on the same
    map, to the float32 rounding of a LaserScan (at most 2^-24 of the range: 0.6 um at 10 m)."""
    grid = request.getfixturevalue("stata_map") if map_name == "stata_basement" else load_map(map_name)
    sim = Simulator(grid, SimConfig(lidar=NOISE_FREE), start_pose=(0.0, 0.0, 0.0))  # a free start on both maps
    laser_poses = grid.sample_free_poses(200, np.random.default_rng(12))
    scans = np.stack([sim.lidar.scan(0.0, pose).ranges for pose in laser_poses]).astype(np.float64)
    sim.close()
    config = sim.config.lidar
    exact = range_method(grid, "exact", max_range=config.range_max).ranges(laser_poses, sim.lidar.angles)
    seen = np.isfinite(scans)
    np.testing.assert_allclose(scans[seen], exact[seen], rtol=2.0**-24, atol=0)
    # Nothing within range_max is +inf (the exact method caps it at range_max), too close is -inf.
    np.testing.assert_array_equal(exact[np.isposinf(scans)], config.range_max)
    assert np.all(exact[np.isneginf(scans)] < config.range_min)
    assert seen.mean() > 0.5
