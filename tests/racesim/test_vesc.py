"""VESC odometry: the bicycle-model yaw rate, dead reckoning, and each noise term's statistics."""

from __future__ import annotations

import math

import numpy as np
import pytest

from localization.geometry import integrate_twist
from racesim.vesc import VescConfig, VescOdometry

QUIET = VescConfig(speed_noise=0.0, steering_noise=0.0)
L = 0.325


def messages(config, wheel_speed, steering, count=500, seed=0):
    vesc = VescOdometry(config, L, np.random.default_rng(seed))
    out = [vesc.measure(0.02 * k, wheel_speed, steering) for k in range(count + 1)]
    return vesc, [m for m in out[1:] if m is not None]


def test_yaw_rate_from_the_commanded_steering_and_exact_dead_reckoning():
    _, out = messages(QUIET, 2.0, 0.2, count=100)
    omega = 2.0 * math.tan(0.2) / L
    assert all(m.vx == 2.0 and m.vy == 0.0 and m.omega == pytest.approx(omega) for m in out)
    # 100 messages 0.02 s apart: a 2 s arc of the constant twist.
    np.testing.assert_allclose(out[-1].pose, integrate_twist(2.0, 0.0, omega, 2.0), atol=1e-9)


def test_scale_error_and_steering_offset_are_exact_biases():
    config = VescConfig(speed_noise=0.0, steering_noise=0.0, speed_scale_error=0.03, steering_offset=0.01)
    _, out = messages(config, 2.0, 0.1, count=5)
    assert out[0].vx == pytest.approx(2.06)
    assert out[0].omega == pytest.approx(2.06 * math.tan(0.11) / L)


def test_speed_and_steering_noise_have_their_configured_spread():
    n = 20_000
    _, out = messages(VescConfig(speed_noise=0.02, steering_noise=0.0), 3.0, 0.0, count=n)
    ratio = np.array([m.vx for m in out]) / 3.0 - 1.0
    assert abs(ratio.mean()) < 4 * 0.02 / math.sqrt(n)
    assert abs(ratio.std() - 0.02) < 4 * 0.02 / math.sqrt(2 * n)
    _, out = messages(VescConfig(speed_noise=0.0, steering_noise=0.01), 1.0, 0.0, count=n)
    steering = np.arctan(np.array([m.omega for m in out]) * L / 1.0)
    assert abs(steering.std() - 0.01) < 4 * 0.01 / math.sqrt(2 * n)


def test_drops_and_stamp_jitter():
    n = 20_000
    _, out = messages(VescConfig(drop_probability=0.1, stamp_jitter=0.002), 1.0, 0.0, count=n)
    dropped = 1 - len(out) / n
    assert abs(dropped - 0.1) < 4 * math.sqrt(0.1 * 0.9 / n)
    jitter = np.array([m.stamp for m in out]) - 0.02 * np.round(np.array([m.stamp for m in out]) / 0.02)
    assert abs(jitter.std() - 0.002) < 4 * 0.002 / math.sqrt(2 * len(out))


def test_dropped_messages_still_dead_reckon():
    dropping, _ = messages(VescConfig(speed_noise=0.0, steering_noise=0.0, drop_probability=0.5), 1.0, 0.0, 200)
    complete, _ = messages(QUIET, 1.0, 0.0, 200)
    np.testing.assert_allclose(dropping.pose, complete.pose, atol=1e-12)
    assert dropping.pose[0] == pytest.approx(4.0)


def test_same_seed_same_messages():
    _, a = messages(VescConfig(), 2.0, 0.1, 50, seed=3)
    _, b = messages(VescConfig(), 2.0, 0.1, 50, seed=3)
    _, c = messages(VescConfig(), 2.0, 0.1, 50, seed=4)
    assert [m.vx for m in a] == [m.vx for m in b] and [m.vx for m in a] != [m.vx for m in c]


def test_bad_config_is_named():
    with pytest.raises(ValueError, match="vesc rate_hz"):
        VescConfig(rate_hz=0)
    with pytest.raises(ValueError, match="vesc drop_probability"):
        VescConfig(drop_probability=1.0)
    with pytest.raises(ValueError, match="vesc speed_noise"):
        VescConfig(speed_noise=-0.1)
