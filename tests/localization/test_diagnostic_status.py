"""The filter's diagnostic status from hand-set figures: each level, each boundary, the same keys in every state."""

from __future__ import annotations

import math

import numpy as np
import pytest

from localization.diagnostic_status import (
    HEALTH_WARNING,
    NO_SCAN_WARNING_S,
    NOT_AVAILABLE,
    Level,
    filter_status,
    heading_std,
    position_std,
)
from localization.pose_estimate import PoseEstimate

KEYS = (
    "map",
    "initialised",
    "health",
    "lost",
    "convergence (%)",
    "ESS",
    "particles",
    "position std (m)",
    "heading std (deg)",
    "scans used",
    "warnings",
    "seconds since last scan",
)
COVARIANCE = np.diag([0.01, 0.04, 0.05**2])  # x std 0.1 m, y std 0.2 m, heading std 0.05 rad


def estimate(health=0.9, lost=False):
    return PoseEstimate(
        stamp_ns=1_000_000_000,
        mean=np.array([1.0, 2.0, 0.5]),
        covariance=COVARIANCE,
        convergence_pct=87.5,
        ess=123.4,
        num_particles=200,
        health=health,
        lost=lost,
    )


def status(estimate=None, *, has_map=True, initialized=True, seconds_since_scan=0.1, scans_used=40, warnings=3):
    return filter_status(
        has_map=has_map,
        initialized=initialized,
        estimate=estimate,
        scans_used=scans_used,
        warnings=warnings,
        seconds_since_scan=seconds_since_scan,
    )


def test_tracking_is_ok_with_every_figure_as_a_key_value():
    level, message, values = status(estimate(health=0.9))
    assert level == Level.OK
    assert message == "tracking: health 90%, convergence 88 %"
    assert dict(values) == {
        "map": "true",
        "initialised": "true",
        "health": "0.900",
        "lost": "false",
        "convergence (%)": "87.5",
        "ESS": "123.4",
        "particles": "200",
        "position std (m)": "0.200",  # the larger axis of the position covariance
        "heading std (deg)": f"{math.degrees(0.05):.2f}",
        "scans used": "40",
        "warnings": "3",
        "seconds since last scan": "0.10",
    }


@pytest.mark.parametrize(
    ("has_map", "initialized", "text"),
    [
        (False, False, "no map yet"),
        (True, False, "not initialised: waiting for /initialpose"),
        (True, True, "initialised; no scan used yet"),
    ],
)
def test_before_the_first_estimate_the_status_is_warn_and_says_what_is_missing(has_map, initialized, text):
    level, message, values = status(None, has_map=has_map, initialized=initialized, seconds_since_scan=None)
    assert (level, message) == (Level.WARN, text)
    values = dict(values)
    assert (values["map"], values["initialised"]) == (str(has_map).lower(), str(initialized).lower())
    assert {values[key] for key in KEYS[2:9]} == {NOT_AVAILABLE}
    assert values["seconds since last scan"] == NOT_AVAILABLE


def test_health_below_the_warning_level_is_warn_and_at_it_ok():
    assert status(estimate(health=HEALTH_WARNING)).level == Level.OK
    level, message, _ = status(estimate(health=HEALTH_WARNING - 0.01))
    assert level == Level.WARN
    assert message == "low health: 59% of the beams agree with the map (warning below 60%)"


@pytest.mark.parametrize("health", [0.0, 0.3, HEALTH_WARNING, 0.95])
def test_lost_is_error_whatever_the_health(health):
    level, message, values = status(estimate(health=health, lost=True))
    assert level == Level.ERROR
    assert message == f"lost: {health:.0%} of the beams agree with the map"
    assert dict(values)["lost"] == "true"


def test_no_scan_for_longer_than_the_limit_is_warn_and_at_the_limit_ok():
    assert status(estimate(), seconds_since_scan=NO_SCAN_WARNING_S).level == Level.OK
    level, message, values = status(estimate(), seconds_since_scan=NO_SCAN_WARNING_S + 0.25)
    assert (level, message) == (Level.WARN, "no scan used for 1.2 s")
    assert dict(values)["seconds since last scan"] == "1.25"


def test_the_worst_condition_sets_the_level_and_the_message_lists_every_one_worst_first():
    level, message, _ = status(estimate(health=0.1, lost=True), seconds_since_scan=5.0)
    assert level == Level.ERROR
    assert message == "lost: 10% of the beams agree with the map; no scan used for 5.0 s"
    level, message, _ = status(estimate(health=0.5), seconds_since_scan=5.0)
    assert level == Level.WARN
    assert message.split("; ") == [
        "no scan used for 5.0 s",
        "low health: 50% of the beams agree with the map (warning below 60%)",
    ]


def test_the_keys_are_the_same_in_the_same_order_in_every_state():
    states = [
        status(None, has_map=False, initialized=False, seconds_since_scan=None),
        status(None, seconds_since_scan=None),
        status(estimate()),
        status(estimate(health=0.1, lost=True), seconds_since_scan=9.0),
    ]
    for _, _, values in states:
        assert tuple(key for key, _ in values) == KEYS
        assert all(isinstance(value, str) for _, value in values)


def test_the_levels_are_ordered_as_their_severity():
    assert Level.OK < Level.WARN < Level.ERROR
    assert (int(Level.OK), int(Level.WARN), int(Level.ERROR)) == (0, 1, 2)


def test_position_std_is_the_semi_major_axis_and_heading_std_the_square_root_of_the_heading_variance():
    correlated = np.array([[1.0, 0.9, 0.0], [0.9, 1.0, 0.0], [0.0, 0.0, 0.04]])
    assert position_std(correlated) == pytest.approx(math.sqrt(1.9))
    assert heading_std(correlated) == pytest.approx(0.2)
    assert position_std(np.zeros((3, 3))) == heading_std(np.zeros((3, 3))) == 0.0
