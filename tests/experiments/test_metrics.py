"""Run metrics against hand computations."""

from __future__ import annotations

import math

import numpy as np
import pytest

from experiments.metrics import (
    convergence_dips,
    convergence_rate,
    episode_metrics,
    longest_run_above,
    path_length,
    reconvergence_time,
    rmse,
    time_above_pct,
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
