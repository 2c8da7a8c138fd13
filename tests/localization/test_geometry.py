"""SE(2) algebra: wrapping, composition, inversion and exact twist integration."""

from __future__ import annotations

import numpy as np
import pytest

from localization.geometry import (
    circular_mean,
    compose,
    integrate_twist,
    inverse,
    relative,
    twist_from_displacement,
    wrap_angle,
)


def test_wrap_angle_lands_in_half_open_interval():
    angles = np.array([-np.pi, np.pi, 3 * np.pi, -3 * np.pi, 0.5, 2 * np.pi + 0.5, -7.0, np.nextafter(np.pi, 0)])
    wrapped = wrap_angle(angles)
    assert np.all(wrapped >= -np.pi) and np.all(wrapped < np.pi)
    np.testing.assert_allclose(wrapped[:6], [-np.pi, -np.pi, -np.pi, -np.pi, 0.5, 0.5], atol=1e-12)
    np.testing.assert_allclose(np.cos(wrapped), np.cos(angles), atol=1e-12)
    assert isinstance(wrap_angle(4.0), float) and wrap_angle(4.0) == pytest.approx(4.0 - 2 * np.pi)


def test_compose_by_hand():
    a = np.array([1.0, 2.0, np.pi / 2])
    b = np.array([3.0, 0.5, np.pi / 2])
    # b's x axis points along a's +y: (3, 0.5) in a's frame is (-0.5, 3) in the world.
    np.testing.assert_allclose(compose(a, b), [0.5, 5.0, -np.pi], atol=1e-12)


def test_inverse_and_relative_round_trip():
    rng = np.random.default_rng(1)
    a = np.column_stack([rng.normal(size=(50, 2)) * 10, rng.uniform(-np.pi, np.pi, 50)])
    b = np.column_stack([rng.normal(size=(50, 2)) * 10, rng.uniform(-np.pi, np.pi, 50)])
    np.testing.assert_allclose(compose(a, inverse(a)), np.zeros((50, 3)), atol=1e-12)
    back = compose(a, relative(a, b))
    np.testing.assert_allclose(back[:, :2], b[:, :2], atol=1e-12)
    np.testing.assert_allclose(wrap_angle(back[:, 2] - b[:, 2]), 0.0, atol=1e-12)


def test_integrate_twist_is_exact_on_an_arc():
    # A quarter circle of radius 2 m: v = 1 m/s, omega = 0.5 rad/s for pi seconds.
    np.testing.assert_allclose(integrate_twist(1.0, 0.0, 0.5, np.pi), [2.0, 2.0, np.pi / 2], atol=1e-12)
    # A full circle comes back to the start.
    np.testing.assert_allclose(integrate_twist(1.0, 0.0, 1.0, 2 * np.pi), [0.0, 0.0, 2 * np.pi], atol=1e-12)


def test_integrate_twist_agrees_with_fine_euler_steps_and_straight_lines():
    vx, vy, omega, dt = 2.0, 0.3, -1.7, 0.4
    steps = 200_000
    h = dt / steps
    # Fine Euler integration of the same twist, vectorised over the step headings.
    headings = omega * h * np.arange(steps)
    dx = np.sum((vx * np.cos(headings) - vy * np.sin(headings)) * h)
    dy = np.sum((vx * np.sin(headings) + vy * np.cos(headings)) * h)
    np.testing.assert_allclose(integrate_twist(vx, vy, omega, dt), [dx, dy, omega * dt], atol=1e-4)
    np.testing.assert_allclose(integrate_twist(vx, vy, 1e-9, dt), [vx * dt, vy * dt, 1e-9 * dt], atol=1e-12)
    batch = integrate_twist(np.array([1.0, 2.0]), 0.0, np.array([0.0, 0.5]), 0.1)
    assert batch.shape == (2, 3)


def test_twist_from_displacement_inverts_integrate_twist():
    # The quarter circle of radius 2 m back to its twist: 1 m/s forward, 0.5 rad/s, for pi seconds.
    np.testing.assert_allclose(twist_from_displacement(2.0, 2.0, np.pi / 2, np.pi), [1.0, 0.0, 0.5], atol=1e-12)
    rng = np.random.default_rng(3)
    displacement = np.column_stack([rng.normal(size=(500, 2)), rng.uniform(-np.pi, np.pi, 500)])
    displacement[:50, 2] = rng.normal(size=50) * 1e-8  # the Taylor branch
    dt = rng.uniform(0.001, 3.0, 500)
    twist = twist_from_displacement(*displacement.T, dt)
    np.testing.assert_allclose(integrate_twist(*twist.T, dt), displacement, rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match="dt must be positive"):
        twist_from_displacement(1.0, 0.0, 0.1, 0.0)
    with pytest.raises(ValueError, match="below 2 pi"):
        twist_from_displacement(0.0, 0.0, 2 * np.pi, 1.0)


def test_circular_mean_across_the_seam():
    angles = np.array([np.pi - 0.1, -np.pi + 0.1, np.pi - 0.05, -np.pi + 0.05])
    assert abs(wrap_angle(circular_mean(angles) - np.pi)) < 1e-12
    assert circular_mean([0.0, 1.0], weights=[3.0, 1.0]) == pytest.approx(np.arctan2(np.sin(1.0), 3 + np.cos(1.0)))


def test_single_pose_fast_paths_equal_the_vectorised_ones():
    rng = np.random.default_rng(2)
    for _ in range(200):
        a = np.array([*rng.normal(size=2) * 5, rng.uniform(-4, 4)])
        b = np.array([*rng.normal(size=2) * 5, rng.uniform(-4, 4)])
        np.testing.assert_allclose(compose(a, b), compose(a[None], b[None])[0], atol=1e-12)
        assert -np.pi <= compose(a, b)[2] < np.pi
        vx, vy, omega, dt = rng.normal(size=4)
        np.testing.assert_allclose(
            integrate_twist(float(vx), float(vy), float(omega), float(dt)),
            integrate_twist(np.array([vx]), vy, omega, dt)[0],
            atol=1e-12,
        )
    # phi = 2e-9: dy = (phi / 2) vx dt = 2e-9.
    np.testing.assert_allclose(integrate_twist(1.0, 0.0, 1e-9, 2.0), [2.0, 2e-9, 2e-9], atol=1e-15)


def test_wrap_angle_of_one_float_equals_the_array_path():
    angles = np.concatenate([np.linspace(-20, 20, 4001), [np.pi, -np.pi, 3 * np.pi, np.nextafter(np.pi, 0)]])
    for angle in angles:
        one = wrap_angle(float(angle))
        assert isinstance(one, float) and -np.pi <= one < np.pi
        assert one == pytest.approx(wrap_angle(np.array([angle]))[0], abs=1e-12)
