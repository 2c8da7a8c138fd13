"""Run metrics against hand computations."""

from __future__ import annotations

import math

import numpy as np
import pytest

from experiments.metrics import (
    convergence_dips,
    convergence_rate,
    detection_delay,
    detection_delays,
    detection_metrics,
    detection_recall,
    episode_metrics,
    false_alarm_pct,
    longest_run_above,
    path_length,
    reconvergence_time,
    relocalisation_time,
    rmse,
    time_above_pct,
    time_weighted_mean,
)


def test_rmse_by_hand():
    assert rmse([3.0, 4.0]) == pytest.approx(math.sqrt(12.5))
    assert math.isnan(rmse([]))


def test_dips_slope_from_the_lowest_point_to_the_first_return():
    t = np.arange(12) * 0.5
    c = np.array([80, 100, 100, 60, 40, 50, 100, 100, 95, 100, 70, 90], dtype=float)
    # The start below 100 % is convergence, not a dip; the 95 % is too shallow; the last dip never returns.
    assert convergence_dips(t, c) == [(2.0, 40.0, 3.0)]
    assert convergence_rate(t, c) == pytest.approx(60.0 / 1.0)
    assert convergence_dips(t, c, min_depth=5.0) == [(2.0, 40.0, 3.0), (4.0, 95.0, 4.5)]
    assert convergence_rate(t, c, min_depth=5.0) == pytest.approx((60.0 + 10.0) / 2)


def test_the_lowest_point_is_the_last_sample_at_the_minimum():
    t = np.arange(6, dtype=float)
    c = np.array([100, 50, 50, 80, 100, 100], dtype=float)
    assert convergence_dips(t, c) == [(2.0, 50.0, 4.0)]
    assert convergence_rate(t, c) == pytest.approx(25.0)


def test_no_dips_gives_nan():
    t = np.arange(4, dtype=float)
    assert math.isnan(convergence_rate(t, np.full(4, 100.0)))
    assert convergence_dips(t, np.full(4, 30.0)) == []


def test_longest_run_above_and_reconvergence():
    t = np.arange(10) * 0.5
    error = np.array([0.0, 0.6, 0.7, 0.8, 0.1, 0.1, 0.1, 0.6, 0.1, 0.1])
    assert longest_run_above(t, error, 0.5) == pytest.approx(1.5)  # from 0.5 s to the sample at 2.0 s
    # After a disturbance at 0.5 s, the error is below 0.2 m from 2.0 s and stays there for 1 s (to 3.0 s).
    assert reconvergence_time(t, error, start=0.5) == pytest.approx(1.5)
    assert reconvergence_time(t, np.zeros(10), start=1.0) == 0.0
    assert reconvergence_time(t, np.ones(10), start=1.0) is None


def test_episode_metrics_by_hand():
    t = np.arange(5) * 1.0
    series = {
        "t": t,
        "error_xy_m": np.array([0.1, 0.1, 0.7, 0.7, 0.1]),
        "error_theta_deg": np.array([1.0, 1.0, 1.0, 1.0, 1.0]),
        "convergence_pct": np.array([100.0, 100.0, 20.0, 100.0, 100.0]),
        "true_x": np.array([0.0, 3.0, 3.0, 3.0, 3.0]),
        "true_y": np.array([0.0, 4.0, 4.0, 5.0, 5.0]),
    }
    disturbances = [{"kind": "kidnap", "start_s": 1.5, "end_s": 1.5}]
    metrics = episode_metrics(series, disturbances, collisions=[{}], sim_s=5.0, wall_s=0.5)
    assert metrics["rmse_xy_m"] == pytest.approx(math.sqrt((3 * 0.01 + 2 * 0.49) / 5))
    assert metrics["rmse_theta_deg"] == pytest.approx(1.0)
    assert metrics["max_xy_m"] == 0.7
    assert metrics["final_xy_m"] == 0.1
    assert metrics["p95_xy_m"] == pytest.approx(0.7)
    assert metrics["mean_convergence_pct"] == pytest.approx(84.0)
    assert metrics["convergence_rate_pct_per_s"] == pytest.approx(80.0)
    assert metrics["lost"] is True  # above 0.5 m from 2 s to 4 s: 2 s > 1 s
    assert metrics["longest_lost_s"] == pytest.approx(2.0)
    assert metrics["lost_pct"] == pytest.approx(50.0)  # 2 of the 4 s between the first and last scan
    assert metrics["true_path_m"] == pytest.approx(6.0)
    # Back under 0.2 m at 4 s, and it stays there to the end of the run (shorter than the 1 s hold).
    assert metrics["reconvergence_s"] == [{"kind": "kidnap", "start_s": 1.5, "seconds": pytest.approx(2.5)}]
    assert metrics["collisions"] == 1
    assert metrics["realtime_factor"] == pytest.approx(10.0)
    with pytest.raises(ValueError, match="no scans"):
        episode_metrics({k: v[:0] for k, v in series.items()}, [], [], 1.0, 1.0)


def test_time_above_counts_each_samples_interval():
    t = [0.0, 1.0, 2.0, 4.0, 5.0]
    error = [0.1, 0.7, 0.2, 0.9, 0.0]  # above from 1 to 2 s and from 4 to 5 s: 2 of 5 s
    assert time_above_pct(t, error, 0.5) == pytest.approx(40.0)
    assert time_above_pct(t, [1.0] * 5, 0.5) == 100.0 and time_above_pct(t, [0.0] * 5, 0.5) == 0.0


def test_path_length_skips_points_without_a_reference():
    assert path_length([0.0, 3.0, np.nan, 3.0], [0.0, 4.0, np.nan, 5.0]) == pytest.approx(6.0)
    assert path_length([1.0], [1.0]) == 0.0


def _lost_3_to_6_flagged_4_to_7():
    """t = 0..9 s at 1 Hz; the error above 0.5 m at t = 3, 4, 5, 6 s; the detector's flag up at t = 4, 5, 6, 7 s."""
    t = np.arange(10, dtype=float)
    error = np.where((t >= 3) & (t <= 6), 0.8, 0.1)
    flags = ((t >= 4) & (t <= 7)).astype(float)
    return t, error, flags


def test_detection_by_hand():
    t, error, flags = _lost_3_to_6_flagged_4_to_7()
    # Each sample holds until the next: lost over [3, 7) = 4 s, of which [4, 7) = 3 s flagged.
    assert detection_recall(t, error, flags) == pytest.approx(75.0)
    # Tracking over [0, 3) and [7, 9) = 5 s (the last sample holds for no time), of which [7, 8) = 1 s flagged.
    assert false_alarm_pct(t, error, flags) == pytest.approx(20.0)
    # Lost at 3 s, first flag at 4 s.
    assert detection_delays(t, error, flags) == [pytest.approx(1.0)]
    assert detection_delay(t, error, flags) == pytest.approx(1.0)


def test_detection_of_two_episodes_one_missed_and_one_flagged_before_it_began():
    t = np.arange(12, dtype=float)
    error = np.array([0.1, 0.9, 0.9, 0.1, 0.1, 0.1, 0.1, 0.7, 0.7, 0.7, 0.1, 0.1])
    flags = np.array([0, 0, 0, 1, 0, 0, 1, 1, 1, 1, 0, 0], dtype=float)
    # Episode 1 (1-2 s) is never flagged while it lasts (the flag at 3 s comes after it); episode 2 (7-9 s) was
    # flagged already at 6 s: a delay of 0.
    assert detection_delays(t, error, flags) == [None, 0.0]
    assert detection_delay(t, error, flags) == 0.0
    # Lost [1, 3) and [7, 10): 5 s, flagged [7, 10): 3 s. Tracking 6 s (the last sample holds for none), flagged
    # at 3 s and 6 s: 2 s.
    assert detection_recall(t, error, flags) == pytest.approx(60.0)
    assert false_alarm_pct(t, error, flags) == pytest.approx(100.0 * 2 / 6)


def test_detection_without_a_detector_column_or_a_lost_time_is_nan():
    t, error, flags = _lost_3_to_6_flagged_4_to_7()
    for function in (detection_recall, false_alarm_pct, detection_delay):
        assert math.isnan(function(t, error, None))
    assert detection_delays(t, error, None) == []
    never_lost = np.full(10, 0.1)
    assert math.isnan(detection_recall(t, never_lost, flags)) and math.isnan(detection_delay(t, never_lost, flags))
    assert false_alarm_pct(t, never_lost, flags) == pytest.approx(100.0 * 4 / 9)
    # Scans without a ground truth are left out: the flag at 7 s no longer counts against the tracking time.
    unknown = error.copy()
    unknown[7] = np.nan
    assert false_alarm_pct(t, unknown, flags) == pytest.approx(0.0)


def test_detection_metrics_from_the_columns_there_are():
    t, error, flags = _lost_3_to_6_flagged_4_to_7()
    health = np.where(error > 0.5, 0.2, 0.9)
    particles = np.array([100, 100, 100, 100, 100, 300, 300, 300, 300, 300], dtype=float)
    full = detection_metrics(
        {"t": t, "error_xy_m": error, "lost_detected": flags, "health": health, "num_particles": particles}
    )
    assert full["detection_recall_pct"] == pytest.approx(75.0) and full["false_alarm_pct"] == pytest.approx(20.0)
    assert full["detection_delay_s"] == pytest.approx(1.0)
    assert (full["lost_episodes"], full["missed_episodes"]) == (1, 0)
    assert full["health_tracking"] == pytest.approx(0.9) and full["health_lost"] == pytest.approx(0.2)
    # 100 particles over [0, 5), 300 over [5, 9): (500 + 1200) / 9.
    assert full["mean_num_particles"] == pytest.approx(1700.0 / 9.0)
    bare = detection_metrics({"t": t, "error_xy_m": error})
    assert all(math.isnan(bare[key]) for key in ("detection_recall_pct", "false_alarm_pct", "detection_delay_s"))
    assert math.isnan(bare["health_tracking"]) and math.isnan(bare["mean_num_particles"])
    assert bare["lost_episodes"] is None


def test_time_weighted_mean_by_hand():
    assert time_weighted_mean([0.0, 1.0, 3.0], [2.0, 5.0, 100.0]) == pytest.approx((2.0 * 1 + 5.0 * 2) / 3)
    assert time_weighted_mean([0.0, 1.0, 3.0], [2.0, 5.0, 100.0], [False, True, True]) == pytest.approx(5.0)
    assert time_weighted_mean([4.0], [7.0]) == 7.0
    assert math.isnan(time_weighted_mean([0.0, 1.0], [1.0, 2.0], [False, False]))


def test_relocalisation_time_by_hand():
    t = np.arange(20) * 0.5  # 0 to 9.5 s
    error = np.full(20, 0.05)
    error[6:] = 3.0  # kidnapped at 3 s
    error[8] = 0.1  # one lucky scan at 4 s: not held for 1 s
    error[11:] = 0.15  # below 0.2 m from 5.5 s on
    assert relocalisation_time(t, error, end_s=3.0) == pytest.approx(2.5)
    assert relocalisation_time(t, error, end_s=3.0, threshold=0.12) != relocalisation_time(t, error, 3.0)
    assert math.isnan(relocalisation_time(t, error, end_s=3.0, threshold=0.12))  # never under 0.12 m again
    assert relocalisation_time(t, np.full(20, 0.05), end_s=3.0) == 0.0


def test_episode_metrics_relocalisation_only_with_a_kidnap():
    t = np.arange(20) * 0.5
    error = np.full(20, 0.05)
    error[6:11] = 3.0
    series = {
        "t": t,
        "error_xy_m": error,
        "error_theta_deg": np.zeros(20),
        "convergence_pct": np.full(20, 100.0),
        "true_x": np.zeros(20),
        "true_y": np.zeros(20),
    }
    kidnap = {"kind": "kidnap", "start_s": 3.0, "end_s": 3.0}
    metrics = episode_metrics(series, [kidnap], [], sim_s=10.0, wall_s=1.0)
    assert metrics["kidnaps"] == 1 and metrics["relocalisation_s"] == pytest.approx(2.5)
    assert math.isnan(metrics["detection_recall_pct"]) and math.isnan(metrics["mean_num_particles"])
    plain = episode_metrics(series, [{"kind": "brake", "start_s": 3.0, "end_s": 3.6}], [], 10.0, 1.0)
    assert plain["kidnaps"] == 0 and math.isnan(plain["relocalisation_s"])
