"""Car dynamics: kinematic turning at low speed, slip at high speed, wheel spin, skids and the servo."""

from __future__ import annotations

import math

import numpy as np
import pytest

from localization.map import OccupancyGrid
from racesim.car import F1TENTH, RSS, Car, CarParams
from racesim.world import World

DT = 1 / 200


@pytest.fixture(scope="module")
def floor_grid():
    """A 60 m x 60 m free floor (one blocked cell far away, so there is a wall to trace)."""
    occupied = np.zeros((1200, 1200), dtype=bool)
    occupied[0, 0] = True
    return OccupancyGrid(occupied, np.ones_like(occupied), 0.05, [-30.0, -30.0, 0.0])


def drive(grid, params, speed, steering, seconds, start=(0.0, 0.0, 0.0)):
    """States ``(steps, 8)``: pose, body velocity, wheel speed, steering, holding one command from rest."""
    world = World(grid)
    car = Car(world.space, params, start)
    states = []
    for _ in range(round(seconds / DT)):
        car.actuate(speed, steering, DT)
        world.space.step(DT)
        states.append((*car.base_link_pose(), *car.base_link_velocity(), car.wheel_speed, car.steering))
    return np.array(states)


def fitted_radius(xy):
    """Least-squares circle through points ``(K, 2)``."""
    a = np.column_stack([2 * xy, np.ones(len(xy))])
    cx, cy, c = np.linalg.lstsq(a, (xy**2).sum(axis=1), rcond=None)[0]
    return math.sqrt(c + cx**2 + cy**2)


@pytest.mark.parametrize("steering", [0.1, 0.2, 0.34])
def test_low_speed_turning_radius_is_the_bicycle_models(floor_grid, steering):
    states = drive(floor_grid, RSS, 0.5, steering, 10.0)
    radius = fitted_radius(states[-800:, :2])
    assert radius == pytest.approx(RSS.wheelbase / math.tan(steering), rel=0.01)
    assert np.abs(states[-800:, 4]).max() < 0.01  # no sideways slip of the rear axle


def test_a_sharp_turn_at_speed_slides(floor_grid):
    slow = drive(floor_grid, RSS, 1.0, 0.2, 6.0)
    fast = drive(floor_grid, RSS, 5.0, 0.2, 6.0)
    # 5 m/s on the 1.6 m kinematic radius needs 15 m/s^2 of grip; mu g is 6.9 m/s^2.
    assert np.abs(slow[:, 4]).max() < 0.02
    assert np.abs(fast[:, 4]).max() > 0.5
    assert fitted_radius(fast[-400:, :2]) < 0.8 * RSS.wheelbase / math.tan(0.2)


def test_a_hard_launch_spins_the_wheels_and_accelerates_at_mu_g(floor_grid):
    states = drive(floor_grid, RSS, 8.0, 0.0, 2.0)
    vx, wheel = states[:, 3], states[:, 6]
    assert (wheel - vx).max() > 0.5  # the wheels run ahead of the car: odometry will read too fast
    acceleration = np.diff(vx) / DT
    assert acceleration.max() < RSS.friction * 9.81 * 1.05
    assert vx[-1] == pytest.approx(8.0, abs=0.05)  # and the car gets there


def test_a_gentle_launch_does_not_spin(floor_grid):
    gentle = CarParams(max_acceleration=3.0)
    states = drive(floor_grid, gentle, 3.0, 0.0, 2.0)
    assert np.abs(states[:, 6] - states[:, 3]).max() < 0.01


def test_hard_braking_skids(floor_grid):
    world = World(floor_grid)
    car = Car(world.space, RSS, (0.0, 0.0, 0.0))
    for _ in range(400):
        car.actuate(6.0, 0.0, DT)
        world.space.step(DT)
    skid = []
    for _ in range(100):
        car.actuate(0.0, 0.0, DT)
        world.space.step(DT)
        skid.append(car.base_link_velocity()[0] - car.wheel_speed)
    assert max(skid) > 0.5  # the wheels stop faster than the car: a skid


def test_the_servo_is_rate_limited(floor_grid):
    states = drive(floor_grid, RSS, 0.0, 0.34, 0.05)
    assert states[-1, 7] == pytest.approx(3.2 * 0.05)
    assert drive(floor_grid, RSS, 0.0, 0.34, 0.2)[-1, 7] == pytest.approx(0.34)


def test_presets_and_validation():
    assert F1TENTH.wheelbase == pytest.approx(0.3302) and RSS.wheelbase == pytest.approx(0.325)
    with pytest.raises(ValueError, match="car mass"):
        CarParams(mass=0.0)
    with pytest.raises(ValueError, match="cg_ahead_of_rear_axle"):
        CarParams(cg_ahead_of_rear_axle=0.5)
