"""The filter's health on the ROS graph: /pf/health, the status on /diagnostics, a lost pose's covariance."""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("rclpy", reason="rclpy is not installed (python3 tasks.py installs requirements/ros.txt)")

from diagnostic_msgs.msg import DiagnosticStatus
from rcl_interfaces.msg import Log

from localization.diagnostic_status import NO_SCAN_WARNING_S
from localization.lost_covariance import LOST_VARIANCES
from localization.map import load_map
from localization.ros.bench.synthetic_car import SyntheticCar, timeline
from localization.ros.conversions import covariance_from_ros

from .harness import FAST, T0

START = np.array([5.0, 0.0, 0.0])  # basement_loop's long hallway, as in test_pipeline.py
# The car turned a quarter turn in place: the cloud from /initialpose (0.26 rad of heading spread around 0) cannot
# explain its scans, and almost no beam agrees with the map seen from the estimate.
KIDNAPPED = START + np.array([0.0, 0.0, math.pi / 2])
NAME = "particle_filter: localization"
SCAN_PERIOD_S = 0.025


@pytest.fixture(scope="module")
def grid():
    return load_map("basement_loop")


def car_at(grid, pose, speed=0.0):
    return SyntheticCar(grid, pose, speed=speed, lidar_offset_x=0.275, rng=np.random.default_rng(7))


def values_of(status):
    return {kv.key: kv.value for kv in status.values}


def wait_for_status(harness, level, after=0, where=lambda status: True):
    """Spin until a status at ``level`` for which ``where`` holds arrives after the first ``after`` ones; that
    status, or None."""

    def wanted(status):
        return status.level == level and where(status)

    found = harness.spin_until(lambda: any(wanted(s) for s in harness.statuses()[after:]))
    return next(s for s in harness.statuses()[after:] if wanted(s)) if found else None


def test_a_tracking_filter_publishes_each_scans_health_and_ok_then_warn_once_the_scans_stop(harness, grid):
    pf = harness.start_filter(**FAST, diagnostics_period=0.1)
    harness.initialize(pf, START)
    car = car_at(grid, START, speed=1.0)
    for t, kind in timeline(0.5):
        if kind == "odometry":
            harness.publish_odometry(T0 + t, car.twist, car.odometry_pose(t))
            continue
        harness.scan_and_wait(car.scan(t), T0 + t, car)
        assert harness.spin_until(lambda: len(harness.health) == len(harness.poses))
        assert harness.health[-1].data == np.float32(pf.latest_estimate.health)
    assert pf.latest_estimate.health > 0.8 and not pf.latest_estimate.lost

    # The timer's next status, every 0.1 s, comes well within the second after which a pause is a warning. One the
    # timer built while the last scan was being used may arrive after that scan's pose: the test waits for the
    # status that counts every scan.
    ok = wait_for_status(
        harness,
        DiagnosticStatus.OK,
        after=len(harness.statuses()),
        where=lambda status: values_of(status).get("scans used") == str(len(harness.poses)),
    )
    assert ok is not None, [(s.level, s.message, values_of(s).get("scans used")) for s in harness.statuses()]
    assert (ok.name, ok.hardware_id) == (NAME, "particle_filter")
    assert ok.message.startswith("tracking")
    values = values_of(ok)
    assert values["lost"] == "false" and values["particles"] == "200"
    assert 0.8 < float(values["health"]) <= 1.0
    assert int(values["scans used"]) == pf.scans_used == len(harness.poses)
    assert float(values["seconds since last scan"]) >= 0.0

    # No more scans: the timer keeps publishing, and once no scan has been used for over a second, the status
    # says so.
    stale = wait_for_status(harness, DiagnosticStatus.WARN, after=len(harness.statuses()))
    assert stale is not None and stale.message.startswith("no scan used for")
    # The value is printed to 0.01 s: just past the limit reads as the limit itself.
    assert float(values_of(stale)["seconds since last scan"]) >= NO_SCAN_WARNING_S


def test_a_lost_filter_is_an_error_at_once_and_publishes_an_inflated_covariance(harness, grid):
    # A period far beyond the test: every status below is published because its level changed.
    pf = harness.start_filter(**FAST, diagnostics_period=3600.0)
    harness.initialize(pf, START)
    assert harness.spin_until(lambda: pf.count_subscribers("/diagnostics") > 0)
    car, t = car_at(grid, START), T0

    tracking = harness.scan_and_wait(car.scan(0.0), t, car)
    assert not pf.latest_estimate.lost
    assert wait_for_status(harness, DiagnosticStatus.OK) is not None
    assert np.all(np.diag(covariance_from_ros(tracking.pose.covariance)) < 0.15**2)

    kidnapped = car_at(grid, KIDNAPPED)
    for _ in range(40):
        t += SCAN_PERIOD_S
        lost = harness.scan_and_wait(kidnapped.scan(0.0), t, kidnapped)
        if pf.latest_estimate.lost:
            break
    estimate = pf.latest_estimate
    assert estimate.lost, f"not lost after 40 scans from a quarter turn away (health {estimate.health:.2f})"

    covariance = covariance_from_ros(lost.pose.covariance)
    assert np.all(np.diag(covariance) >= LOST_VARIANCES - 1e-9)
    assert np.all(np.diag(estimate.covariance) < LOST_VARIANCES)  # the filter's own is tighter: it was inflated
    assert np.allclose(covariance, covariance.T) and np.all(np.linalg.eigvalsh(covariance) > 0)

    error = wait_for_status(harness, DiagnosticStatus.ERROR)
    assert error is not None, [(s.level, s.message) for s in harness.statuses()]
    assert error.message.startswith("lost")
    assert values_of(error)["lost"] == "true"
    assert harness.wait_for_warning("localization: lost", level=Log.ERROR)
