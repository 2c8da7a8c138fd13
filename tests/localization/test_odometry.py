"""TwistIntegrator: each rule of the odometry stream, and the exact arc composed message by message."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from localization.geometry import compose, integrate_twist
from localization.odometry import OdometryStep, TwistIntegrator


def test_first_message_gives_nothing_and_remembers_the_stamp():
    integrator = TwistIntegrator()
    step = integrator.step(12.5, 1.0, 0.0, 0.3)
    assert step.odometry is None and step.warning is None
    assert integrator.previous_stamp == 12.5


def test_a_message_integrates_its_own_twist_over_the_time_since_the_previous():
    integrator = TwistIntegrator()
    integrator.step(0.0, 5.0, 0.0, 0.0)  # the first twist is never integrated
    step = integrator.step(0.1, 1.0, 0.2, 0.5)
    assert step.warning is None
    np.testing.assert_allclose(step.odometry, integrate_twist(1.0, 0.2, 0.5, 0.1), atol=1e-15)
    # By hand: 0.05 rad of turn over 0.1 s, chord along 0.025 rad.
    np.testing.assert_allclose(step.odometry, [0.0994, 0.0224, 0.05], atol=2e-4)
    assert step.odometry.shape == (3,) and step.odometry.dtype == np.float64
    assert integrator.previous_stamp == 0.1


@pytest.mark.parametrize("new_stamp", [5.25, 3.5])
def test_a_repeated_or_backward_stamp_is_ignored_and_the_clock_kept(new_stamp):
    integrator = TwistIntegrator()
    integrator.step(5.0, 1.0, 0.0, 0.0)
    integrator.step(5.25, 1.0, 0.0, 0.0)
    step = integrator.step(new_stamp, 1.0, 0.0, 0.0)
    assert step.odometry is None
    assert "5.250000" in step.warning and f"{new_stamp:.6f}" in step.warning
    assert integrator.previous_stamp == 5.25
    # A glitch: the next message continues the old clock and covers 0.02 s since 5.25, not the jump.
    following = integrator.step(5.27, 1.0, 0.0, 0.0)
    assert following.warning is None
    np.testing.assert_allclose(following.odometry, [0.02, 0.0, 0.0], atol=1e-12)


def test_a_clock_that_restarts_is_followed_from_the_second_message_on_it():
    integrator = TwistIntegrator()
    integrator.step(5.0, 1.0, 0.0, 0.0)
    integrator.step(5.25, 1.0, 0.0, 0.0)
    assert integrator.step(3.5, 1.0, 0.0, 0.0).odometry is None
    restarted = integrator.step(3.52, 2.0, 0.0, 0.0)  # after 3.5: the clock went back there
    assert "restarted at 3.500000" in restarted.warning
    np.testing.assert_allclose(restarted.odometry, [0.04, 0.0, 0.0], atol=1e-12)  # 2 m/s over 0.02 s
    assert integrator.previous_stamp == 3.52
    assert integrator.step(3.54, 1.0, 0.0, 0.0).warning is None


def test_a_stamp_two_seconds_back_on_every_seventh_message_costs_only_those_messages():
    # Issue #13 S1: each jump back used to restart the clock, and the next good message integrated 2 s.
    integrator = TwistIntegrator()
    pose, warnings = np.zeros(3), 0
    for k in range(351):  # 7 s at 50 Hz, 1 m/s
        stamp = k * 0.02 - (2.0 if k % 7 == 6 else 0.0)
        step = integrator.step(stamp, 1.0, 0.0, 0.0)
        warnings += step.warning is not None
        if step.odometry is not None:
            pose = compose(pose, step.odometry)
    assert warnings == 50
    np.testing.assert_allclose(pose, [7.0, 0.0, 0.0], atol=1e-9)  # every good message covers its own 0.02 s


@pytest.mark.parametrize(
    ("twist", "expected"),
    [((31.0, 0.0, 0.0), "speed of 31 m/s"), ((0.0, -30.5, 0.0), "speed of 30.5"), ((1.0, 0.0, 1e300), "yaw rate")],
)
def test_an_implausible_twist_is_ignored_and_the_previous_stamp_kept(twist, expected):
    integrator = TwistIntegrator(max_speed=30.0, max_yaw_rate=30.0)
    integrator.step(0.0, 1.0, 0.0, 0.0)
    step = integrator.step(0.02, *twist)
    assert step.odometry is None and expected in step.warning
    np.testing.assert_allclose(integrator.step(0.04, 1.0, 0.0, 0.0).odometry, [0.04, 0.0, 0.0], atol=1e-12)


@pytest.mark.parametrize("name", ["max_speed", "max_yaw_rate"])
@pytest.mark.parametrize("bad", [0.0, -1.0, np.nan])
def test_the_twist_limits_must_be_positive(name, bad):
    with pytest.raises(ValueError, match=name):
        TwistIntegrator(**{name: bad})


def test_a_gap_is_clamped_to_max_dt_with_a_warning():
    integrator = TwistIntegrator(max_dt=0.5)
    integrator.step(10.0, 1.0, 0.0, 0.0)
    step = integrator.step(12.0, 1.0, 0.0, 0.2)
    np.testing.assert_allclose(step.odometry, integrate_twist(1.0, 0.0, 0.2, 0.5), atol=1e-15)
    np.testing.assert_allclose(step.odometry[2], 0.1)  # 0.5 s at 0.2 rad/s, not 2 s
    assert "2.000000 s" in step.warning and "0.500000" in step.warning
    # Integration continues from the late stamp.
    following = integrator.step(12.04, 1.0, 0.0, 0.0)
    assert following.warning is None
    np.testing.assert_allclose(following.odometry, [0.04, 0.0, 0.0], atol=1e-12)
    # Exactly max_dt is not a gap.
    assert integrator.step(12.54, 1.0, 0.0, 0.0).warning is None


@pytest.mark.parametrize(
    "bad",
    [
        (np.nan, 1.0, 0.0, 0.0),
        (np.inf, 1.0, 0.0, 0.0),
        (0.02, np.nan, 0.0, 0.0),
        (0.02, 1.0, -np.inf, 0.0),
        (0.02, 1.0, 0.0, np.nan),
        (0.02, None, 0.0, 0.0),
        (0.02, "fast", 0.0, 0.0),
    ],
)
def test_non_finite_message_is_skipped_and_the_previous_stamp_kept(bad):
    integrator = TwistIntegrator()
    integrator.step(0.0, 1.0, 0.0, 0.0)
    step = integrator.step(*bad)
    assert step.odometry is None and "non-finite" in step.warning
    assert integrator.previous_stamp == 0.0
    # The next good message covers the whole 0.04 s since the last good stamp.
    following = integrator.step(0.04, 1.0, 0.0, 0.0)
    assert following.warning is None
    np.testing.assert_allclose(following.odometry, [0.04, 0.0, 0.0], atol=1e-12)


def test_a_non_finite_first_message_does_not_start_the_stream():
    integrator = TwistIntegrator()
    assert integrator.step(0.0, np.nan, 0.0, 0.0).warning is not None
    assert integrator.previous_stamp is None
    step = integrator.step(0.02, 1.0, 0.0, 0.0)
    assert step.odometry is None and step.warning is None


def test_reset_forgets_the_stamp():
    integrator = TwistIntegrator()
    integrator.step(0.0, 1.0, 0.0, 0.0)
    integrator.reset()
    assert integrator.previous_stamp is None
    step = integrator.step(100.0, 1.0, 0.0, 0.0)  # would be a 100 s gap without the reset
    assert step.odometry is None and step.warning is None
    np.testing.assert_allclose(integrator.step(100.02, 1.0, 0.0, 0.0).odometry, [0.02, 0.0, 0.0], atol=1e-12)


@pytest.mark.parametrize("start", [0.0, 1000.0])
def test_message_by_message_arc_composes_exactly(start):
    # v = 1 m/s, omega = 0.5 rad/s for pi seconds is a quarter circle of radius 2 m, in 0.02 s messages (the last
    # one shorter, landing on pi).
    stamps = start + np.append(np.arange(0.0, np.pi, 0.02), np.pi)
    integrator = TwistIntegrator()
    pose = np.zeros(3)
    steps = 0
    for stamp in stamps:
        step = integrator.step(stamp, 1.0, 0.0, 0.5)
        assert step.warning is None
        if step.odometry is not None:
            pose = compose(pose, step.odometry)
            steps += 1
    assert steps == len(stamps) - 1 == 158
    np.testing.assert_allclose(pose, [2.0, 2.0, np.pi / 2], atol=1e-9)


def test_odometry_step_is_frozen_and_read_only():
    integrator = TwistIntegrator()
    integrator.step(0.0, 1.0, 0.0, 0.0)
    step = integrator.step(0.02, 1.0, 0.0, 0.0)
    assert isinstance(step, OdometryStep)
    with pytest.raises(dataclasses.FrozenInstanceError):
        step.warning = "changed"
    with pytest.raises(ValueError, match="read-only"):
        step.odometry[0] = 1.0


@pytest.mark.parametrize("bad", [0.0, -0.1, np.nan, np.inf])
def test_max_dt_must_be_positive_and_finite(bad):
    with pytest.raises(ValueError, match="max_dt"):
        TwistIntegrator(max_dt=bad)


def test_advance_extrapolates_the_latest_twist_and_a_late_message_is_absorbed():
    twists = TwistIntegrator()
    assert twists.advance(1.0).odometry is None  # nothing to extrapolate yet
    twists.step(0.0, 1.0, 0.0, 0.0)
    first = twists.step(0.02, 2.0, 0.0, 0.0)
    np.testing.assert_allclose(first.odometry, [0.04, 0.0, 0.0])
    # A scan at 0.03 s: the last twist (2 m/s) carries the particles 0.02 m further.
    np.testing.assert_allclose(twists.advance(0.03).odometry, [0.02, 0.0, 0.0])
    assert twists.advance(0.03).odometry is None  # already there
    # The message stamped 0.025 s arrives late, within the extrapolation: 0.02 -> 0.03 s becomes its 3 m/s, 0.03 m,
    # not the 0.02 m extrapolated, so it moves the particles 0.01 m on, without a warning.
    late = twists.step(0.025, 3.0, 0.0, 0.0)
    np.testing.assert_allclose(late.odometry, [0.01, 0.0, 0.0], atol=1e-15)
    assert late.warning is None
    # The next one integrates its own twist from 0.03 s, where integration stands.
    after = twists.step(0.04, 4.0, 0.0, 0.0)
    np.testing.assert_allclose(after.odometry, [0.04, 0.0, 0.0])
    assert after.warning is None
    # A stamp before the latest message is still a fault.
    assert "not after the previous stamp" in twists.step(0.01, 1.0, 0.0, 0.0).warning
    twists.step(1.0, 1.0, 0.0, 0.5)
    np.testing.assert_allclose(twists.advance(3.0).odometry, integrate_twist(1.0, 0.0, 0.5, twists.max_dt))


def test_a_late_turn_corrects_the_stretch_extrapolated_straight():
    twists = TwistIntegrator()
    twists.step(0.0, 1.0, 0.0, 0.0)
    twists.step(0.1, 1.0, 0.0, 0.0)
    np.testing.assert_allclose(twists.advance(0.3).odometry, [0.2, 0.0, 0.0])  # straight on at 1 m/s
    # The message of 0.2 s says the car was turning at 1 rad/s: the 0.2 s from 0.1 s are an arc, and the particles
    # at the end of the straight 0.2 m are carried to the arc's end.
    late = twists.step(0.2, 1.0, 0.0, 1.0)
    arc = integrate_twist(1.0, 0.0, 1.0, 0.2)  # [sin 0.2, 1 - cos 0.2, 0.2]
    np.testing.assert_allclose(compose([0.2, 0.0, 0.0], late.odometry), arc, atol=1e-15)
    np.testing.assert_allclose(arc, [np.sin(0.2), 1 - np.cos(0.2), 0.2], atol=1e-15)


def test_a_scan_stamped_an_hour_ahead_cannot_make_the_later_messages_late():
    # Issue #13 S1: advance(now + 1 h) used to move the clock there, and no later message moved the particles.
    twists = TwistIntegrator(max_dt=0.5)
    twists.step(0.0, 1.0, 0.0, 0.0)
    twists.step(0.02, 1.0, 0.0, 0.0)
    np.testing.assert_allclose(twists.advance(3600.0).odometry, [0.5, 0.0, 0.0])  # max_dt past the newest message
    assert twists.previous_stamp == 0.52
    assert twists.step(0.5, 1.0, 0.0, 0.0).odometry is None  # within the stretch extrapolated: late
    np.testing.assert_allclose(twists.step(0.54, 1.0, 0.0, 0.0).odometry, [0.02, 0.0, 0.0], atol=1e-12)
