"""Disturbances on their own: what each does to commands, scans and the simulator, at the right times."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from experiments.disturbances import KINDS, disturbance_from_table
from experiments.tables import ScenarioError, TableReader


def build(table):
    return disturbance_from_table(TableReader(table, "d.toml", "disturbances[0]"), 0)


def test_speed_and_steering_overrides():
    accelerate = build({"kind": "accelerate", "at_s": 2.0, "speed_mps": 6.0})
    assert (accelerate.start, accelerate.end) == (2.0, 3.0)
    assert accelerate.command(2.5, 3.0, 0.1) == (6.0, 0.1)
    assert build({"kind": "brake", "at_s": 1.0}).command(1.2, 3.0, -0.1) == (0.0, -0.1)
    turn = build({"kind": "sharp_turn", "at_s": 1.0, "steering_deg": 20.0})
    assert turn.command(1.1, 3.0, 0.0) == (3.0, pytest.approx(math.radians(20.0)))
    swerve = build({"kind": "swerve", "at_s": 1.0, "steering_deg": 10.0, "duration_s": 0.4, "speed_mps": 2.0})
    assert swerve.command(1.1, 3.0, 0.0) == (2.0, pytest.approx(math.radians(10.0)))
    assert swerve.command(1.2, 3.0, 0.0) == (2.0, pytest.approx(-math.radians(10.0)))


def test_occlusion_covers_its_sector_only():
    occlusion = build({"kind": "occlusion", "at_s": 0.0, "from_deg": -30.0, "to_deg": 30.0, "range_m": 0.2})
    angles = np.radians([-45.0, -30.0, 0.0, 30.0, 45.0])
    ranges = np.full(5, 5.0, dtype=np.float32)
    np.testing.assert_array_equal(occlusion.scan(ranges, angles), np.float32([5.0, 0.2, 0.2, 0.2, 5.0]))


def test_simulator_side_effects_begin_and_end():
    sim = SimpleNamespace(odometry_bias=(0.0, 0.0), lidar_blocked=False, obstacles={}, teleported=None)
    sim.add_obstacle = lambda o: sim.obstacles.__setitem__(o.name, o)
    sim.remove_obstacle = lambda name: sim.obstacles.pop(name)
    sim.teleport = lambda pose: setattr(sim, "teleported", pose)
    run = SimpleNamespace(sim=sim)
    slip = build({"kind": "odometry_bias", "at_s": 1.0, "speed_scale": 0.1, "steering_offset_deg": 2.0})
    slip.begin(run)
    assert sim.odometry_bias == (0.1, pytest.approx(math.radians(2.0)))
    slip.finish(run)
    assert sim.odometry_bias == (0.0, 0.0)
    assert build({"kind": "wheel_slip", "at_s": 1.0}).speed_scale == 0.3
    dropout = build({"kind": "lidar_dropout", "at_s": 1.0})
    dropout.begin(run)
    assert sim.lidar_blocked
    dropout.finish(run)
    assert not sim.lidar_blocked
    box = build({"kind": "obstacle", "at_s": 1.0, "pose": {"x": 1.0, "y": 2.0}, "length_m": 1.0, "width_m": 0.5})
    box.begin(run)
    assert sim.obstacles["obstacle0"].size == (1.0, 0.5)
    box.finish(run)
    assert sim.obstacles == {}
    build({"kind": "kidnap", "at_s": 1.0, "to": {"x": 3.0, "y": 4.0, "theta_deg": 90.0}}).begin(run)
    assert sim.teleported == (3.0, 4.0, pytest.approx(math.pi / 2))


def test_reinitialize_uses_the_truth_unless_given_a_pose():
    calls = []
    run = SimpleNamespace(
        reinitialize=lambda pose, std: calls.append((list(pose), std)),
        truth=lambda: np.array([1.0, 2.0, 0.5]),
    )
    build({"kind": "reinitialize", "at_s": 1.0, "position_std_m": 0.3}).begin(run)
    build({"kind": "reinitialize", "at_s": 1.0, "pose": {"x": 0.0, "y": 0.0}}).begin(run)
    assert calls[0] == ([1.0, 2.0, 0.5], (0.3, 0.3, pytest.approx(math.radians(5.0))))
    assert calls[1][0] == [0.0, 0.0, 0.0]


@pytest.mark.parametrize(
    ("table", "message"),
    [
        ({"kind": "obstacle", "at_s": 1.0, "pose": {"x": 0.0, "y": 0.0}}, "either radius_m"),
        ({"kind": "occlusion", "at_s": 1.0, "from_deg": 10.0, "to_deg": -10.0}, "to_deg: expected an angle above"),
        ({"kind": "brake", "at_s": -1.0}, "at_s: expected a number >= 0.0"),
        ({"kind": "brake", "at_s": 1.0, "speed": 2.0}, r"unknown key\(s\) \['speed'\]"),
        ({"kind": "kidnap", "at_s": 1.0, "to": {"x": 1.0}}, r"to.y: required key is missing"),
    ],
)
def test_bad_disturbances_are_explained(table, message):
    with pytest.raises(ScenarioError, match=message):
        build(table)


def test_every_kind_is_documented():
    import experiments.disturbances as module

    for kind in KINDS:
        assert f"``{kind}``" in module.__doc__
