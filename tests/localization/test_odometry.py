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
def test_repeated_or_backward_stamp_warns_and_restarts(new_stamp):
    integrator = TwistIntegrator()
    integrator.step(5.0, 1.0, 0.0, 0.0)
    integrator.step(5.25, 1.0, 0.0, 0.0)
    step = integrator.step(new_stamp, 1.0, 0.0, 0.0)
    assert step.odometry is None
    assert "5.250000" in step.warning and f"{new_stamp:.6f}" in step.warning
    assert "restart" in step.warning
    # The integrator restarted from the new stamp: the next message covers 0.02 s only.
    following = integrator.step(new_stamp + 0.02, 1.0, 0.0, 0.0)
    assert following.warning is None
    np.testing.assert_allclose(following.odometry, [0.02, 0.0, 0.0], atol=1e-12)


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
    # The message stamped 0.025 s arrives late: covered by the extrapolation, so no motion and no warning.
    late = twists.step(0.025, 3.0, 0.0, 0.0)
    assert late.odometry is None and late.warning is None
    # The next one integrates its own twist from 0.03 s, where integration stands.
    after = twists.step(0.04, 4.0, 0.0, 0.0)
    np.testing.assert_allclose(after.odometry, [0.04, 0.0, 0.0])
    assert after.warning is None
    # A stamp before the latest message is still a fault.
    assert "not after the previous stamp" in twists.step(0.01, 1.0, 0.0, 0.0).warning
    twists.step(1.0, 1.0, 0.0, 0.5)
    np.testing.assert_allclose(twists.advance(3.0).odometry, integrate_twist(1.0, 0.0, 0.5, twists.max_dt))
