"""The health score (share of returns that agree with the map at the estimate) and the lost detector on it."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import box_room
from hypothesis import given
from hypothesis import strategies as st

from localization.health import HealthConfig, LostDetector, ScanHealth, detector_says_searching
from localization.sensor_model import SensorConfig

# The four walls of the 10 m box room seen from its centre; a range reaches half a cell into the first blocked
# cell: 5 m to the wall's face plus 0.025 m.
FOUR_WAYS = np.array([0.0, math.pi / 2, math.pi, -math.pi / 2])
WALL_M = 5.025


def test_health_is_the_share_of_returns_within_the_tolerance_and_beams_without_a_return_are_left_out():
    health = ScanHealth(box_room(), SensorConfig(), tolerance_m=0.3)
    # 0.025 and 0.075 m off agree, 0.475 m off does not, NaN says nothing: 2 of 3 returns.
    assert health(np.zeros(3), np.array([5.0, 5.1, 5.5, math.nan]), FOUR_WAYS) == pytest.approx(2 / 3)
    # max-range (10 m) and short (below range_min) beams are not returns either.
    short = ScanHealth(box_room(), SensorConfig(range_min=0.1), tolerance_m=0.3)
    assert short(np.zeros(3), np.array([WALL_M, 10.0, 0.05, WALL_M + 0.31]), FOUR_WAYS) == pytest.approx(1 / 2)
    assert math.isnan(health(np.zeros(3), np.full(4, math.nan), FOUR_WAYS))
    for pose in ([math.nan, 0.0, 0.0], [0.0, 0.0, math.inf]):
        assert math.isnan(health(np.array(pose), np.full(4, WALL_M), FOUR_WAYS))


def test_a_scan_with_fewer_than_min_beams_agreeing_or_through_a_wall_says_nothing():
    health = ScanHealth(box_room(), SensorConfig(), tolerance_m=0.3, min_beams=3)
    # One agrees and one went through the east wall; a NaN and a return 2 m short say nothing: 2 of 3.
    assert math.isnan(health(np.zeros(3), np.array([WALL_M, WALL_M + 1.0, math.nan, 3.0]), FOUR_WAYS))
    assert health(np.zeros(3), np.array([WALL_M, WALL_M + 1.0, WALL_M, 3.0]), FOUR_WAYS) == pytest.approx(2 / 3)


def test_a_return_short_of_the_map_says_nothing_and_one_through_a_wall_disagrees():
    health = ScanHealth(box_room(), SensorConfig(), tolerance_m=0.3)
    # 2 m short (a person in front) is left out; 1 m long went through the wall.
    assert health(np.zeros(3), np.array([WALL_M, 3.0, 3.0, WALL_M + 1.0]), FOUR_WAYS) == pytest.approx(1 / 2)
    assert math.isnan(health(np.zeros(3), np.full(4, 3.0), FOUR_WAYS))


def test_health_casts_from_the_lidar_ahead_of_the_pose_in_lidar_metres():
    mounted = ScanHealth(box_room(), SensorConfig(lidar_offset_x=1.0), tolerance_m=0.05)
    # The lidar is 1 m ahead (east): 4.025 m to the east wall, 6.025 m to the west one.
    ranges = np.array([WALL_M - 1.0, WALL_M, WALL_M + 1.0, WALL_M])
    assert mounted(np.zeros(3), ranges, FOUR_WAYS) == 1.0
    # At 2 lidar metres per map metre every expected range doubles.
    scaled = ScanHealth(box_room(), SensorConfig(lidar_scale_to_map_scale=2.0, max_range=20.0), tolerance_m=0.05)
    assert scaled(np.zeros(3), np.full(4, 2 * WALL_M), FOUR_WAYS) == 1.0


def test_a_wrong_pose_has_a_low_health():
    health = ScanHealth(box_room(), SensorConfig(), tolerance_m=0.3)
    angles = np.linspace(-2.35, 2.35, 100)
    from localization.raycast import range_method

    scan = range_method(box_room(), "exact").ranges(np.array([1.0, 2.0, 0.5]), angles)[0]
    assert health(np.array([1.0, 2.0, 0.5]), scan, angles) == 1.0
    assert health(np.array([-1.0, 0.0, 0.5]), scan, angles) < 0.3


def test_the_detector_flags_a_fall_below_lost_below_times_its_baseline_and_clears_above_found_above():
    config = HealthConfig(
        health_time_constant=0.0, health_baseline_time_constant=1e9, lost_below=0.8, found_above=0.9, lost_after_scans=1
    )
    detector = LostDetector(config)
    # The baseline is the first health, 0.9 (a real robot's level): lost below 0.72, found above 0.81.
    healths = [0.9, 0.75, 0.7, 0.8, 0.85, math.nan, 0.71]
    assert [detector.update(float(t), h) for t, h in enumerate(healths)] == [
        False,
        False,
        True,
        True,
        False,
        False,
        True,
    ]
    assert detector.baseline == pytest.approx(0.9)


def test_one_scan_below_is_no_evidence_at_the_default_two_in_a_row():
    config = HealthConfig(health_time_constant=0.0, health_baseline_time_constant=1e9)
    assert config.lost_after_scans == 2
    detector = LostDetector(config)
    # The baseline is 0.9: lost below 0.72. One scan below, then one above, resets the count.
    healths = [0.9, 0.7, 0.75, 0.7, math.nan, 0.6, 0.6]
    assert [detector.update(float(t), h) for t, h in enumerate(healths)] == [
        False,
        False,
        False,
        False,
        False,  # a scan without returns neither counts nor resets
        True,
        True,
    ]


def test_the_detector_smooths_with_its_time_constants_in_seconds():
    config = HealthConfig(
        health_time_constant=1.0,
        health_baseline_time_constant=10.0,
        lost_below=0.5,
        lost_after_scans=1,
        lost_at_once_below=0.0,
    )
    detector = LostDetector(config)
    detector.update(0.0, 1.0)
    # One second later a health of 0 moves the smoothed value by 1 - exp(-1), to exp(-1) = 0.368, and the baseline
    # by 1 - exp(-0.1) of the way to it: 1 - (1 - exp(-0.1)) (1 - exp(-1)) = 0.940; 0.368 < 0.5 * 0.940: lost.
    assert detector.update(1.0, 0.0)
    assert detector.smoothed == pytest.approx(math.exp(-1.0))
    assert detector.baseline == pytest.approx(1 - (1 - math.exp(-0.1)) * (1 - math.exp(-1.0)))
    # While lost the baseline holds.
    detector.update(1.5, 0.0)
    assert detector.baseline == pytest.approx(1 - (1 - math.exp(-0.1)) * (1 - math.exp(-1.0)))
    detector.reset()
    assert not detector.lost and math.isnan(detector.smoothed) and math.isnan(detector.baseline)


def test_a_sudden_fall_flags_at_once_and_the_smoothed_health_climbs_back_from_it():
    config = HealthConfig(
        health_time_constant=1.0, health_baseline_time_constant=1e9, lost_at_once_below=0.5, found_after_scans=0
    )
    detector = LostDetector(config)
    detector.update(0.0, 1.0)
    # 0.6 is above half the baseline: only averaged in, 1 - 0.4 (1 - exp(-0.025)) = 0.990, not lost.
    assert not detector.update(0.025, 0.6)
    assert detector.smoothed == pytest.approx(1.0 - 0.4 * (1.0 - math.exp(-0.025)))
    # 0.3 is below it: the smoothed health starts again from 0.3, which is lost at once.
    assert detector.update(0.05, 0.3)
    assert detector.smoothed == 0.3
    # Back to 1.0, the smoothed health takes ln(0.7 / 0.1) = 1.95 s to climb above found_above (0.9).
    flags = [detector.update(0.05 + 0.025 * k, 1.0) for k in range(1, 121)]
    assert flags.index(False) + 1 == math.ceil(math.log(0.7 / 0.1) / 0.025)  # the 78th scan after
    # Off (the value 0), the same fall is averaged: 0.3 after 0.990 gives 0.973, not lost.
    off = LostDetector(HealthConfig(health_time_constant=1.0, health_baseline_time_constant=1e9, lost_at_once_below=0))
    off.update(0.0, 1.0)
    assert not off.update(0.025, 0.3)


@pytest.mark.parametrize(("start", "flagged"), [(0.9, True), (0.0, False)])
def test_a_first_health_below_the_baseline_start_is_flagged_as_a_fall_from_it(start, flagged):
    detector = LostDetector(HealthConfig(health_baseline_start=start))
    # A wrong initial pose: 0.3 is below lost_at_once_below (0.5) x 0.9 = 0.45, lost at once; from a baseline of its
    # own, 0.3 is no fall at all.
    assert detector.update(0.0, 0.3) is flagged
    assert detector.baseline == pytest.approx(max(0.3, start))
    good = LostDetector(HealthConfig(health_baseline_start=start))
    assert not good.update(0.0, 0.95) and good.baseline == 0.95  # a first health above it is the baseline


def test_thresholds_out_of_order_are_refused():
    with pytest.raises(ValueError, match="lost_below <= found_above"):
        HealthConfig(lost_below=0.7, found_above=0.6)


@given(st.lists(st.floats(min_value=0.0, max_value=1.0) | st.just(math.nan), max_size=50))
def test_the_smoothed_health_stays_within_the_scores_seen(scores):
    detector = LostDetector(HealthConfig())
    for i, score in enumerate(scores):
        detector.update(0.025 * i, score)
    seen = [s for s in scores if not math.isnan(s)]
    if seen:
        assert min(seen) - 1e-12 <= detector.smoothed <= max(seen) + 1e-12
    else:
        assert math.isnan(detector.smoothed) and not detector.lost


def test_only_a_pose_far_off_starts_a_search():
    detector = LostDetector(HealthConfig(health_time_constant=0.0, lost_after_scans=1))
    detector.update(0.0, 0.95)  # the baseline: 0.95; lost below 0.76, searching below 0.38 at recovery_below 0.4
    assert detector.update(1.0, 0.6) and not detector_says_searching(detector, 0.4)  # a false alarm's level
    assert detector.update(2.0, 0.2) and detector_says_searching(detector, 0.4)  # a kidnapping's
    assert not detector_says_searching(LostDetector(HealthConfig()), 0.4)  # no health yet


def test_a_run_of_good_scans_finds_the_pose_before_the_smoothed_health_has_climbed_back():
    config = HealthConfig(health_time_constant=1.0, health_baseline_time_constant=1e9, found_after_scans=8)
    detector = LostDetector(config)
    detector.update(0.0, 1.0)  # the baseline: 1.0; found above 0.9
    detector.flag_lost()  # the smoothed health: 0.8, which takes ln(2) / 0.025 = 28 scans of 1.0 to pass 0.9
    # A scan of 0.95 (above 0.9) starts the run, one of 0.85 breaks it; then eight in a row find the pose at the
    # eighth, and the smoothed health starts again from that scan's level.
    verdicts = [detector.update(0.025 * k, h) for k, h in enumerate([0.95, 0.85] + [0.95] * 8, start=1)]
    assert verdicts == [True] * 9 + [False]
    assert detector.smoothed == pytest.approx(0.95)
    # Off, the same scans leave it lost: the smoothed health is still below 0.9.
    off = LostDetector(HealthConfig(health_time_constant=1.0, health_baseline_time_constant=1e9, found_after_scans=0))
    off.update(0.0, 1.0)
    off.flag_lost()
    assert all(off.update(0.025 * k, h) for k, h in enumerate([0.95, 0.85] + [0.95] * 8, start=1))


def test_a_pose_flagged_lost_on_other_evidence_is_found_once_the_health_climbs_back():
    detector = LostDetector(HealthConfig(health_time_constant=0.5))
    detector.update(0.0, 1.0)  # the baseline: 1.0
    detector.flag_lost()
    assert detector.lost and detector.smoothed == pytest.approx(0.8)  # lost_below x baseline
    # Scans of health 1.0 every 0.1 s: the gap of 0.2 shrinks by exp(-0.2) a scan, below found_above's 0.1 at the
    # 4th (0.2 exp(-0.6) = 0.110, 0.2 exp(-0.8) = 0.090).
    verdicts = [detector.update(0.1 * k, 1.0) for k in range(1, 5)]
    assert verdicts == [True, True, True, False]


def test_health_counts_the_beams_as_the_exact_range_method_predicts_them():
    # The fused kernel against the same count done from the exact method's ranges, with the mount and a map scale.
    from localization.raycast import range_method

    grid = box_room(4.0, resolution=0.1)
    sensor = SensorConfig(lidar_offset_x=0.3, lidar_scale_to_map_scale=1.5, max_range=9.0, range_min=0.2)
    health = ScanHealth(grid, sensor, tolerance_m=0.1)
    exact = range_method(grid, "exact", max_range=sensor.max_range / sensor.lidar_scale_to_map_scale)
    rng = np.random.default_rng(3)
    angles = np.linspace(-2.35, 2.35, 60)
    for pose in grid.sample_free_poses(20, rng):
        lidar = pose + np.array([0.3 * math.cos(pose[2]), 0.3 * math.sin(pose[2]), 0.0])
        expected = exact.ranges(lidar, angles)[0] * sensor.lidar_scale_to_map_scale
        measured = expected + rng.normal(0.0, 0.15, angles.size)
        measured[::7] = math.nan
        returns = np.isfinite(measured) & (measured >= 0.2) & (measured < 9.0)
        agreeing = np.count_nonzero(returns & (np.abs(measured - expected) <= 0.1))
        through = np.count_nonzero(returns & (measured > expected + 0.1))
        assert health(pose, measured, angles) == agreeing / (agreeing + through)


def _evidence_detector(**settings):
    # Health 1.0 first (the baseline, which a 1e9 s time constant holds at 1 to within 1e-10), lost_below low
    # enough that the smoothed health never flags here, and no flag at once.
    chosen = {
        "lost_evidence": 0.25,
        "lost_evidence_drift": 0.1,
        "lost_evidence_max_step": 0.1,
        "health_baseline_time_constant": 1e9,
        "lost_below": 0.5,
        "found_above": 0.9,
        "lost_at_once_below": 0.0,
    }
    detector = LostDetector(HealthConfig(**{**chosen, **settings}))
    detector.update(0.0, 1.0, 0.0)
    return detector


def test_the_health_shortfall_counted_over_the_distance_travelled_flags_the_pose_once_it_adds_up():
    # Health 0.6: a shortfall of 0.4, less the 0.1 drift, times 0.1 m a scan: 0.03 a scan, past 0.25 on the 9th.
    # Meanwhile the smoothed health is 0.6 + 0.4 exp(-9 x 0.025 / 0.5) = 0.855, far above lost_below.
    detector = _evidence_detector()
    flags = [detector.update(0.025 * k, 0.6, 0.1) for k in range(1, 10)]
    assert flags == [False] * 8 + [True]
    assert detector.lost_on_evidence
    assert detector.smoothed == pytest.approx(0.5)  # found again only above found_above, as after flag_lost
    # A scan a whole metre on counts for lost_evidence_max_step (0.1 m) only: the same 9th scan.
    far = _evidence_detector()
    assert [far.update(0.025 * k, 0.6, 1.0) for k in range(1, 10)] == [False] * 8 + [True]
    # Found again: the flag's reason is cleared, and the sum starts from 0.
    for k in range(10, 18):
        detector.update(0.025 * k, 1.0, 0.1)
    assert not detector.lost and not detector.lost_on_evidence
    assert [detector.update(0.025 * k, 0.6, 0.1) for k in range(18, 27)] == [False] * 8 + [True]


def test_no_evidence_adds_up_standing_still_within_the_drift_or_when_switched_off():
    standing = _evidence_detector()
    assert not any(standing.update(0.025 * k, 0.6, 0.0) for k in range(1, 400))  # a car against a wall
    within_drift = _evidence_detector()
    assert not any(within_drift.update(0.025 * k, 0.92, 0.1) for k in range(1, 400))  # 0.08 short, drift 0.1
    off = _evidence_detector(lost_evidence=0.0)
    assert not any(off.update(0.025 * k, 0.6, 0.1) for k in range(1, 400))
    assert not off.lost_on_evidence
