"""Drivers against hand geometry: pure pursuit's steering and speed profile, the wall fit, the command script."""

from __future__ import annotations

import math

import numpy as np
import pytest

from experiments.drivers import PurePursuit, PurePursuitSettings, Scripted, ScriptedSettings, build_driver
from experiments.drivers.pure_pursuit import START_SPEED_MPS, densify
from experiments.drivers.wall_follower import WallFollower, WallFollowerSettings, fit_wall
from racesim.car import RSS
from racesim.messages import LaserScan


def test_densify_spacing_and_closure():
    open_path = densify([(0.0, 0.0), (1.0, 0.0)], loop=False, spacing_m=0.25)
    np.testing.assert_allclose(open_path[:, 0], [0.0, 0.25, 0.5, 0.75, 1.0])
    loop = densify([(0.0, 0.0), (1.0, 0.0), (1.0, 1.0)], loop=True, spacing_m=0.5)
    assert len(loop) == 2 + 2 + 3  # the closing diagonal of 1.41 m takes 3 points
    np.testing.assert_allclose(loop[-1], [1 / 3, 1 / 3])  # from (1, 1) back towards (0, 0)


def test_on_the_path_it_steers_straight_and_offset_it_steers_back():
    settings = PurePursuitSettings(waypoints=((0.0, 0.0), (50.0, 0.0)), lookahead=1.0, loop=False)
    driver = PurePursuit(settings, RSS)
    assert driver.steering(np.array([1.0, 0.0, 0.0])) == pytest.approx(0.0, abs=1e-12)
    # 0.5 m left of the path, heading along it: the goal is the first point ahead of x = 1 that is 1 m away.
    driver = PurePursuit(settings, RSS)
    steering = driver.steering(np.array([1.0, 0.5, 0.0]))
    ahead = driver.path[driver.path[:, 0] >= 1.0 - 1e-9]
    goal_x = ahead[np.flatnonzero(np.hypot(ahead[:, 0] - 1.0, 0.5) >= 1.0)[0], 0]
    alpha = math.atan2(-0.5, goal_x - 1.0)
    assert steering == pytest.approx(math.atan2(2 * RSS.wheelbase * math.sin(alpha), 1.0))
    assert steering < 0  # to the right, back to the path


def test_steering_is_clipped_to_the_car():
    settings = PurePursuitSettings(waypoints=((0.0, 0.0), (50.0, 0.0)), lookahead=1.0, loop=False)
    assert PurePursuit(settings, RSS).steering(np.array([1.0, 0.0, math.pi / 2])) == -RSS.max_steering


def test_speed_profile_slows_before_a_corner_and_starts_at_walking_pace():
    settings = PurePursuitSettings(
        waypoints=((0.0, 0.0), (30.0, 0.0), (30.0, 30.0)),
        speed=8.0,
        lookahead=1.0,
        max_lateral_acceleration=4.0,
        max_braking=4.0,
        max_acceleration=2.0,
        loop=False,
    )
    driver = PurePursuit(settings, RSS)
    profile, spacing = driver.speed_profile, driver.spacing_m
    corner = round(30.0 / spacing)
    # Within one lookahead of the corner the window holds the whole quarter turn: v = sqrt(a / (pi / 2 / 2 L)).
    assert profile[corner] == pytest.approx(math.sqrt(4.0 * 2 * 1.0 / (math.pi / 2)), rel=1e-9)
    # Further back, braking at 4 m/s^2 limits it: v^2 = v_c^2 + 2 a d.
    back = corner - round(1.0 / spacing) - 40
    d = (corner - round(1.0 / spacing) - back) * spacing
    entry = profile[corner - round(1.0 / spacing)]
    assert profile[back] == pytest.approx(min(8.0, math.sqrt(entry**2 + 2 * 4.0 * d)), rel=1e-6)
    assert profile[0] == pytest.approx(math.sqrt(START_SPEED_MPS**2 + 2 * 2.0 * spacing))
    assert profile[-1] == 0.0
    assert profile.max() <= 8.0


def test_a_kidnapped_car_finds_its_place_on_the_path_again():
    settings = PurePursuitSettings(waypoints=((0.0, 0.0), (40.0, 0.0)), loop=False)
    driver = PurePursuit(settings, RSS)
    driver.steering(np.array([0.0, 0.0, 0.0]))
    driver.steering(np.array([30.0, 0.1, 0.0]))
    assert driver.index * driver.spacing_m == pytest.approx(30.0, abs=0.06)


def _wall_scan(distance, wall_angle, side=-1.0):
    """A scan of a straight wall ``distance`` m to one side, turned ``wall_angle`` rad relative to the car."""
    angles = np.linspace(-math.radians(135), math.radians(135), 1081)
    normal = side * math.pi / 2 + wall_angle
    with np.errstate(divide="ignore"):
        ranges = distance / np.cos(angles - normal)
    ranges = np.where((ranges > 0) & (ranges < 30), ranges, np.inf)
    return LaserScan(0.0, float(angles[0]), float(angles[1] - angles[0]), 0.0, 0.05, 30.0, ranges.astype(np.float32))


def test_fit_wall_recovers_distance_and_angle():
    scan = _wall_scan(1.3, math.radians(10.0))
    distance, angle = fit_wall(np.asarray(scan.ranges, float), scan.angles, (-math.radians(110), -0.35), 4.0)
    assert distance == pytest.approx(1.3, abs=1e-5)
    assert angle == pytest.approx(math.radians(10.0), abs=1e-5)


def test_wall_follower_steers_towards_a_far_wall_and_away_from_a_near_one():
    settings = WallFollowerSettings(side="right", distance=1.0, kp=0.4, kd=0.0)
    far = WallFollower(settings, RSS).command(0.0, None, _wall_scan(1.5, 0.0))
    near = WallFollower(settings, RSS).command(0.0, None, _wall_scan(0.8, 0.0))
    assert far[1] == pytest.approx(-settings.kp * 0.5, abs=1e-4)
    assert near[1] == pytest.approx(settings.kp * 0.2, abs=1e-4)
    assert WallFollower(settings, RSS).command(0.0, None, None) == (settings.speed, 0.0)


def test_scripted_commands_hold_until_the_next():
    driver = build_driver(ScriptedSettings(((1.0, 2.0, 0.1), (3.0, 0.5, -0.2))), RSS)
    assert isinstance(driver, Scripted)
    assert driver.command(0.5, None, None) == (0.0, 0.0)
    assert driver.command(1.0, None, None) == (2.0, 0.1)
    assert driver.command(2.99, None, None) == (2.0, 0.1)
    assert driver.command(10.0, None, None) == (0.5, -0.2)
