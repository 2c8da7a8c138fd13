"""The closed loop on the project's own map: determinism, accuracy, and each disturbance's effect."""

from __future__ import annotations

import math

import numpy as np
import pytest

from experiments.runner import EpisodeListener, decimate_particles, run_episode, snapshot_array
from experiments.scenario import load_scenario
from experiments.timeseries import TIMESERIES_COLUMNS


@pytest.fixture(scope="module")
def short_run(four_second_scenario):
    scenario = load_scenario(four_second_scenario)
    return scenario, run_episode(scenario, seed=3)


def test_same_seed_same_run_bit_for_bit(short_run):
    scenario, first = short_run
    second = run_episode(scenario, seed=3)
    for name in TIMESERIES_COLUMNS:
        np.testing.assert_array_equal(first.timeseries[name], second.timeseries[name], err_msg=name)
    np.testing.assert_array_equal(first.particles, second.particles)
    other = run_episode(scenario, seed=4)
    assert not np.array_equal(first.timeseries["est_x"], other.timeseries["est_x"])


def test_one_row_per_scan_and_snapshots_at_their_rate(short_run):
    _, record = short_run
    t = record.timeseries["t"]
    assert len(t) == 160  # 4 s of a 40 Hz lidar
    np.testing.assert_allclose(np.diff(t), 0.025, atol=1e-9)
    # 5 Hz snapshots of particle_snapshot_count (200) rows (the 100 particles, spread over them: see
    # decimate_particles): at the first scan, then at the first scan at or after each 0.2 s.
    assert record.particles.shape == (21, 200, 3)
    np.testing.assert_allclose(record.particle_times, [0.025, *(0.2 * np.arange(1, 21))], atol=1e-9)
    assert record.sim_s == pytest.approx(4.0)


def test_the_filter_tracks_the_car(short_run):
    _, record = short_run
    ts = record.timeseries
    assert ts["true_x"][-1] > 4.0  # it drove
    error = ts["error_xy_m"]
    recomputed = np.hypot(ts["est_x"] - ts["true_x"], ts["est_y"] - ts["true_y"])
    np.testing.assert_allclose(error, recomputed)
    assert math.sqrt(np.mean(error**2)) < 0.08
    assert np.all(ts["error_theta_deg"] < 3.0)
    assert np.all(np.isfinite(np.column_stack([ts[c] for c in TIMESERIES_COLUMNS])))


def test_odometry_pose_is_dead_reckoned_from_the_start(short_run):
    _, record = short_run
    ts = record.timeseries
    drift = np.hypot(ts["odom_x"] - ts["true_x"], ts["odom_y"] - ts["true_y"])
    assert drift[0] < 0.01
    assert 0.0 < drift[-1] < 0.5


def test_kidnapping_moves_the_truth_but_not_the_odometry(write_scenario):
    extra = """
        [[disturbances]]
        kind = "kidnap"
        at_s = 1.0
        to = { x = 15.0, y = 0.0, theta_deg = 0.0 }
    """
    record = run_episode(load_scenario(write_scenario(duration=1.5, extra=extra)), seed=0)
    ts = record.timeseries
    after = ts["t"] > 1.0
    assert ts["true_x"][after][0] == pytest.approx(15.0, abs=0.1)
    assert np.all(ts["odom_x"][after] < 4.0)
    assert ts["error_xy_m"][after][0] > 10.0
    assert record.disturbances == [{"kind": "kidnap", "start_s": 1.0, "end_s": 1.0}]


def test_a_kidnap_on_the_last_physics_step_reaches_the_last_scan(write_scenario):
    # 0.5 s at 200 Hz: the last step begins at 0.495 s; the scan at its end, 0.5 s, sees the car at x = 15 m.
    extra = """
        [[disturbances]]
        kind = "kidnap"
        at_s = 0.495
        to = { x = 15.0, y = 0.0, theta_deg = 0.0 }
    """
    ts = run_episode(load_scenario(write_scenario(duration=0.5, extra=extra)), seed=0).timeseries
    assert ts["t"][-1] == pytest.approx(0.5)
    assert ts["true_x"][-1] == pytest.approx(15.0, abs=1e-3)
    assert np.all(ts["true_x"][:-1] < 1.0)


def test_a_crowd_with_no_room_beside_the_car_is_left_out_with_a_warning_in_the_record(write_scenario):
    # The one person's centre must lie on y = 0 within 0.25 m of x = 0.8 (a region 0.5 m wide for radius 0.25 m):
    # room when the scenario is read, but at 0.5 s the car's body centre (x = 0.83 m) is within its reach (0.88 m).
    extra = """
        [[disturbances]]
        kind = "crowd"
        at_s = 0.5
        count = 1
        radius_m = 0.25
        region = { x = 0.8, y = 0.0, length_m = 1.0, width_m = 0.5 }
    """
    record = run_episode(load_scenario(write_scenario(duration=1.0, extra=extra)), seed=0)
    (warning,) = [w for w in record.warnings if w["source"] == "disturbances"]
    assert warning["t"] == pytest.approx(0.5)
    assert warning["message"].startswith("crowd crowd0: room for only 0 of its 1 people of radius 0.25 m")
    assert len(record.timeseries["t"]) == 40  # the run went on to its end


def test_steering_on_the_estimate_follows_the_path(write_scenario):
    path = write_scenario(duration=3.0)
    path.write_text(path.read_text().replace('kind = "pure_pursuit"', 'kind = "pure_pursuit"\nsteer_on = "estimate"'))
    record = run_episode(load_scenario(path), seed=0)
    assert np.all(np.abs(record.timeseries["true_y"]) < 0.2)
    assert record.timeseries["true_x"][-1] > 3.0


class _ScanRecorder(EpisodeListener):
    """Keeps the ranges of every scan the filter is given."""

    def __init__(self):
        self.scans = []

    def scan(self, message, estimate, truth):
        self.scans.append(np.array(message.ranges))


def test_lidar_dropout_occlusion_and_obstacle_reach_the_scan(write_scenario):
    extra = """
        [[disturbances]]
        kind = "lidar_dropout"
        at_s = 0.5
        duration_s = 0.25

        [[disturbances]]
        kind = "occlusion"
        at_s = 1.0
        duration_s = 0.25
        from_deg = -10.0
        to_deg = 10.0
        range_m = 0.3

        [[disturbances]]
        kind = "obstacle"
        at_s = 1.5
        pose = { x = 5.0, y = 0.0 }
        radius_m = 0.25
    """
    scenario = load_scenario(write_scenario(duration=2.0, extra=extra))
    recorder = _ScanRecorder()
    record = run_episode(scenario, seed=0, listener=recorder)
    scans, t = recorder.scans, record.timeseries["t"]
    angles = np.linspace(-math.radians(135), math.radians(135), 1081)
    for i, stamp in enumerate(t):
        ranges = scans[i]
        if 0.5 < stamp <= 0.75:
            assert np.all(np.isinf(ranges))
        elif 1.0 < stamp <= 1.25:
            front = np.abs(angles) <= math.radians(10.0) - 1e-9
            np.testing.assert_allclose(ranges[front], 0.3)
        elif stamp > 1.6:
            centre = ranges[540]
            car_x = record.timeseries["true_x"][i] + 0.275
            assert centre == pytest.approx(5.0 - 0.25 - car_x, abs=0.06)  # the obstacle, not the far wall


def test_the_seed_reports_experiment_on_stata_stays_within_its_goals(stata_map):
    import dataclasses
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "scenarios" / "stata_disturbances.toml"
    scenario = load_scenario(path)
    # The first 15 s: the quick acceleration at 6 s and the swerve at 12 s, at the lab's 200 particles.
    scenario = dataclasses.replace(scenario, duration=15.0, disturbances=scenario.disturbances[:2])
    metrics = run_episode(scenario, seed=1).metrics()
    assert metrics["rmse_xy_m"] < 0.06
    assert metrics["p95_xy_m"] < 0.12
    assert metrics["rmse_theta_deg"] < 1.5
    assert metrics["lost"] is False and metrics["collisions"] == 0


def test_a_filter_lidar_offset_that_differs_from_the_mount_is_warned_about(write_scenario):
    matched = run_episode(load_scenario(write_scenario(duration=0.2)))
    assert not [w for w in matched.warnings if w["source"] == "scenario"]
    text = write_scenario(name="mismatch", duration=0.2).read_text()
    path = write_scenario(name="mismatch", duration=0.2)
    path.write_text(text.replace("[filter]", "[filter]\nlidar_offset_x = 0.0"))
    (warning,) = [w for w in run_episode(load_scenario(path)).warnings if w["source"] == "scenario"]
    assert warning["t"] == 0.0
    assert "lidar_offset_x is 0.0 m but the car's lidar is mounted 0.275 m ahead" in warning["message"]


def test_snapshots_keep_their_shape_whatever_the_particle_count():
    particles = np.arange(12.0).reshape(4, 3)
    np.testing.assert_array_equal(decimate_particles(particles, 2), particles[[0, 3]])
    # Fewer particles than the snapshot holds: indices 0, 0.43, 0.86, ... 3 truncated, each particle kept.
    few = decimate_particles(particles, 8)
    assert few.shape == (8, 3) and few.dtype == np.float32
    np.testing.assert_array_equal(few, particles[[0, 0, 0, 1, 1, 2, 2, 3]])


def test_snapshots_keep_their_shape_even_when_there_are_none():
    assert snapshot_array([], 200).shape == (0, 200, 3)
    two = snapshot_array([np.zeros((200, 3)), np.ones((200, 3))], 200)
    assert two.shape == (2, 200, 3) and two.dtype == np.float32 and two[1].sum() == 600.0
