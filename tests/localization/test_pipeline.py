"""The Localizer: messages in, PoseEstimates out; the scan's stamp reached before weighing; bad messages warned
about and never raised; the estimate's figures equal to the filter's own."""

from __future__ import annotations

import math

import numba
import numpy as np
import pytest
from conftest import box_room

from localization import raycast
from localization.config import FilterConfig
from localization.particle_filter import ParticleFilter
from localization.pipeline import Localizer
from localization.scan_geometry import scan_angles

ANGLES = scan_angles(-math.radians(135.0), math.radians(270.0) / 1080, 1081)
MS = 1_000_000  # nanoseconds per millisecond


@pytest.fixture(scope="module")
def room():
    return box_room(6.0)


def true_scan(grid, pose):
    """Exact ranges from a lidar at ``pose`` (the filter's lidar offset is 0 here)."""
    return raycast.range_method(grid, "exact", max_range=10.0).ranges(np.array([pose]), ANGLES)[0]


def still_localizer(grid, **settings):
    """A localizer whose particles move exactly with the odometry (no noise), all at one pose."""
    config = FilterConfig.from_mapping(
        {"deterministic": True, "num_particles": 50, "range_method": "exact", **settings}
    )
    localizer = Localizer(grid, config, np.random.default_rng(0))
    localizer.on_initial_pose([0.0, 0.0, 0.0], np.zeros((3, 3)))
    return localizer


def test_the_particles_are_carried_to_the_scan_stamp_before_the_scan_weighs_them(room):
    localizer = still_localizer(room)
    for t_ms in (0, 20, 40):  # 50 Hz odometry at 1 m/s
        localizer.on_odometry(t_ms * MS, 1.0, 0.0, 0.0)
    estimate = localizer.on_scan(50 * MS, true_scan(room, [0.05, 0.0, 0.0]), ANGLES)
    # 40 ms integrated from the messages, then 10 ms more with the latest twist: x = 1 m/s * 50 ms.
    assert estimate.mean[0] == pytest.approx(0.05, abs=1e-12)
    assert estimate.stamp_ns == 50 * MS and estimate.stamp == 0.05
    # The next message integrates from the scan's stamp on, not from its own predecessor's: no step counted twice.
    localizer.on_odometry(60 * MS, 1.0, 0.0, 0.0)
    estimate = localizer.on_scan(75 * MS, true_scan(room, [0.075, 0.0, 0.0]), ANGLES)
    assert estimate.mean[0] == pytest.approx(0.075, abs=1e-12)
    assert localizer.warnings == []


def test_the_estimate_carries_the_filters_own_figures(room):
    config = FilterConfig.from_mapping({"num_particles": 300, "kld_sampling": False})
    localizer = Localizer(room, config, np.random.default_rng(3))
    localizer.on_initial_pose([0.5, -0.5, 0.3], np.diag([0.04, 0.04, 0.01]))
    estimate = localizer.on_scan(10 * MS, true_scan(room, [0.5, -0.5, 0.3]), ANGLES)
    pf = localizer.filter
    np.testing.assert_array_equal(estimate.mean, pf.estimate())
    np.testing.assert_array_equal(estimate.covariance, pf.covariance())
    assert estimate.convergence_pct == pf.convergence()
    assert estimate.ess == pf.effective_sample_size()
    assert estimate.num_particles == 300 and estimate.is_finite()
    assert localizer.latest is estimate
    assert not estimate.mean.flags.writeable and not estimate.covariance.flags.writeable


def test_a_diagonal_covariance_draws_each_axis_with_its_standard_deviation(room):
    localizer = Localizer(room, FilterConfig(), np.random.default_rng(5))
    assert localizer.on_initial_pose([1.0, 0.0, 0.5], np.diag([0.01, 0.04, 0.09]))
    reference = ParticleFilter(room, rng=np.random.default_rng(5))
    reference.initialize([1.0, 0.0, 0.5], std=[0.1, 0.2, 0.3])
    np.testing.assert_array_equal(localizer.filter.particles, reference.particles)


def test_the_mean_does_not_depend_on_the_thread_count(room):
    localizer = Localizer(room, FilterConfig.from_mapping({"num_particles": 4000}), np.random.default_rng(1))
    localizer.on_initial_pose([0.2, 0.1, 3.1], np.diag([0.5, 0.5, 0.5]))
    pf = localizer.filter
    previous = numba.get_num_threads()
    try:
        means = []
        for threads in (1, numba.config.NUMBA_NUM_THREADS):
            numba.set_num_threads(threads)
            means.append(pf.pose_estimate().mean)
    finally:
        numba.set_num_threads(previous)
    np.testing.assert_array_equal(means[0], means[1])


def test_before_a_map_and_before_an_initial_pose_messages_are_ignored_with_warnings(room):
    localizer = Localizer(config=FilterConfig())
    assert localizer.filter is None
    assert localizer.on_scan(0, np.ones(1081), ANGLES) is None
    assert not localizer.on_initial_pose([0.0, 0.0, 0.0])
    assert localizer.on_odometry(0, 1.0, 0.0, 0.0)  # integrated all the same: the clock runs
    assert localizer.on_map(room)
    assert not localizer.on_map(room)  # the same map again
    assert localizer.on_scan(1 * MS, np.ones(1081), ANGLES) is None
    sources = [(w.source, w.message.split(":")[0]) for w in localizer.warnings]
    assert sources == [
        ("scan", "no map yet"),
        ("initial_pose", "no map yet"),
        ("odometry", "no map yet"),
        ("scan", "not initialised"),
    ]


def test_a_new_map_keeps_the_placed_particles(room):
    localizer = still_localizer(room)
    before = localizer.filter.particles
    assert localizer.on_map(box_room(8.0))
    assert localizer.initialized and localizer.filter.grid.name == "box_room"
    np.testing.assert_array_equal(localizer.filter.particles, before)


def test_a_map_without_free_space_is_a_warning_not_an_error(room):
    blocked = box_room(0.0)
    localizer = Localizer(config=FilterConfig())
    assert not localizer.on_map(blocked)
    assert localizer.filter is None
    assert "no free cell" in localizer.warnings[-1].message
    with pytest.raises(ValueError, match="no free cell"):
        Localizer(blocked)  # a map given up front that cannot be used is a configuration error


@pytest.mark.parametrize(
    ("ranges", "angles", "message"),
    [
        (np.ones(1080), ANGLES, "expected as many of each"),
        (np.ones((2, 1081)), ANGLES, "expected as many of each"),
        (np.ones(1), ANGLES[:1], "at least 2"),
        (np.ones(1081), np.where(np.arange(1081) == 7, np.nan, ANGLES), "not finite and strictly monotonic"),
        (np.ones(1081), np.sort(np.concatenate([ANGLES[:540], ANGLES[541:], ANGLES[:1]])), "strictly monotonic"),
        (["far"] * 1081, ANGLES, "not numbers"),
    ],
)
def test_a_scan_that_does_not_fit_its_angles_is_dropped_with_a_warning(room, ranges, angles, message):
    localizer = still_localizer(room)
    particles = localizer.filter.particles
    assert localizer.on_scan(5 * MS, ranges, angles) is None
    assert message in localizer.warnings[-1].message and localizer.warnings[-1].source == "scan"
    np.testing.assert_array_equal(localizer.filter.particles, particles)


def test_a_clockwise_scan_weighs_like_the_same_scan_counter_clockwise(room):
    pose = [0.3, 0.2, 0.4]
    ranges = true_scan(room, pose)
    estimates = []
    for r, a in ((ranges, ANGLES), (ranges[::-1].copy(), ANGLES[::-1].copy())):
        localizer = Localizer(room, FilterConfig(), np.random.default_rng(9))
        localizer.on_initial_pose(pose, np.diag([0.01, 0.01, 0.01]))
        estimates.append(localizer.on_scan(5 * MS, r, a))
        assert localizer.warnings == []
    np.testing.assert_array_equal(estimates[0].mean, estimates[1].mean)


def test_nan_and_negative_ranges_are_used_with_a_warning_and_infinities_silently(room):
    localizer = still_localizer(room)
    ranges = true_scan(room, [0.0, 0.0, 0.0])
    ranges[[0, 1, 2, 3]] = [np.nan, -1.0, np.inf, -np.inf]
    estimate = localizer.on_scan(5 * MS, ranges, ANGLES)
    assert estimate is not None and estimate.is_finite()
    (warning,) = localizer.warnings
    assert warning.message.startswith("2 of 1081 ranges are NaN or negative")
    assert "invalid_ranges='max'" in warning.message and str(warning).startswith("t=0.005: scan: ")


def test_negative_ranges_weigh_and_match_as_nan_ranges_do(room):
    # The car drives at 1 m/s while the lidar reports only -1: before, the scan matching took the ranges for returns
    # nearer than its nearest range (a lidar against a wall) and held half the cloud still (0.52 m for 0.985 m).
    estimates = {}
    for name, value in (("nan", np.nan), ("negative", -1.0)):
        localizer = still_localizer(room)
        bad = np.full(ANGLES.size, value)
        for step in range(51):
            localizer.on_odometry(step * 20 * MS, 1.0, 0.0, 0.0)
            if step % 2 == 1:
                estimate = localizer.on_scan(step * 20 * MS + 5 * MS, bad, ANGLES)
        estimates[name] = estimate.mean
        assert all("1081 of 1081 ranges are NaN or negative" in w.message for w in localizer.warnings)
    np.testing.assert_array_equal(estimates["negative"], estimates["nan"])
    assert estimates["negative"][0] == pytest.approx(0.985, abs=1e-9)  # the odometry's, to the last scan's stamp


def test_a_scan_whose_beams_change_is_used_with_a_warning_naming_both_geometries(room):
    localizer = still_localizer(room)
    narrow = scan_angles(-1.0, 2.0 / 540, 541)
    assert localizer.on_scan(5 * MS, true_scan(room, [0.0, 0.0, 0.0]), ANGLES) is not None
    assert localizer.on_scan(30 * MS, np.full(narrow.size, 2.0), narrow) is not None
    assert localizer.on_scan(55 * MS, np.full(narrow.size, 2.0), narrow) is not None  # the same again: no warning
    (warning,) = localizer.warnings
    assert warning.message == (
        "the scan's beams changed from 1081 over [-2.3562, 2.3562] rad to 541 over [-1.0000, 1.0000] rad "
        "(another lidar or driver setting on the topic?): using the scan's own angles"
    )
    assert warning.stamp_ns == 30 * MS


def test_scan_stamps_a_duplicate_and_a_step_back_are_dropped_and_a_gap_is_used(room):
    localizer = still_localizer(room)
    scan = true_scan(room, [0.0, 0.0, 0.0])
    assert localizer.on_scan(1000 * MS, scan, ANGLES) is not None
    assert localizer.on_scan(1000 * MS, scan, ANGLES) is None
    assert localizer.on_scan(900 * MS, scan, ANGLES) is None
    assert localizer.on_scan(3000 * MS, scan, ANGLES) is not None
    assert localizer.on_scan(4000.5 * MS, scan, ANGLES) is None  # not integer nanoseconds
    messages = [w.message for w in localizer.warnings]
    assert "same stamp" in messages[0]
    assert messages[1].startswith("ignored a scan stamped 0.100 s before the previous one")
    assert messages[2].startswith("2.000 s since the previous scan")
    assert "expected integer nanoseconds" in messages[3]
    assert [e.stamp_ns for e in [localizer.latest]] == [3000 * MS]


def odometry_and_scans(localizer, room, scan_stamps_s, odometry_until_s, odometry_from_s=0.0):
    """Feed still odometry at 50 Hz from ``odometry_from_s`` up to each scan, until ``odometry_until_s``, then the
    scan; the stamps (s) of the scans used."""
    scan = true_scan(room, [0.0, 0.0, 0.0])
    used, odometry_s = [], odometry_from_s
    for stamp_s in scan_stamps_s:
        while odometry_s <= min(stamp_s, odometry_until_s):
            localizer.on_odometry(round(odometry_s * 1e9), 0.0, 0.0, 0.0)
            odometry_s = round(odometry_s + 0.02, 9)
        if localizer.on_scan(round(stamp_s * 1e9), scan, ANGLES) is not None:
            used.append(stamp_s)
    return used


def test_a_scan_stamped_an_hour_ahead_is_dropped_and_odometry_still_moves_the_particles(room):
    # Issue #13 S1: the scan at +1 h moved the odometry clock there, and nothing moved the particles after it.
    localizer = still_localizer(room)
    used = odometry_and_scans(localizer, room, [0.025, 0.05, 3600.075], odometry_until_s=0.06)
    used += odometry_and_scans(localizer, room, [0.1, 0.125], odometry_until_s=0.12, odometry_from_s=0.08)
    assert used == [0.025, 0.05, 0.1, 0.125]
    (warning,) = localizer.warnings
    assert "3600.015 s after the newest odometry message" in warning.message
    localizer.on_odometry(140 * MS, 1.0, 0.0, 0.0)
    localizer.on_odometry(160 * MS, 1.0, 0.0, 0.0)
    assert localizer.filter.particles[0, 0] == pytest.approx(0.035)  # 1 m/s from the scan at 0.125 s to 0.16 s


def test_scans_on_their_own_clock_are_followed_from_the_second_one(room):
    # The odometry died at 0.1 s: the scans go on, the first after a long pause is dropped, the next is used.
    localizer = still_localizer(room)
    used = odometry_and_scans(localizer, room, [0.025, 0.05, 0.075, 0.5, 0.9, 1.3, 5.0, 5.025], odometry_until_s=0.1)
    assert used == [0.025, 0.05, 0.075, 0.5, 0.9, 1.3, 5.025]
    dropped, gap = (w.message for w in localizer.warnings)
    assert "4.900 s after the newest odometry message and 3.700 s after the previous scan" in dropped
    assert gap.startswith("3.725 s since the previous scan")


def test_a_reset_of_both_clocks_is_followed_and_a_lone_scan_going_back_is_not(room):
    localizer = still_localizer(room)
    scan = true_scan(room, [0.0, 0.0, 0.0])
    for stamp_ms in (0, 20, 40):
        localizer.on_odometry(stamp_ms * MS, 0.0, 0.0, 0.0)
    assert localizer.on_scan(45 * MS, scan, ANGLES) is not None
    assert localizer.on_scan(5 * MS, scan, ANGLES) is None  # 40 ms back: out of order
    for stamp_ms in (40_000, 40_020, 40_040):  # a loop of a bag: both clocks jump
        localizer.on_odometry(stamp_ms * MS, 0.0, 0.0, 0.0)
    assert localizer.on_scan(40_045 * MS, scan, ANGLES) is not None
    for stamp_ms in (0, 20):  # and back again to the start
        localizer.on_odometry(stamp_ms * MS, 0.0, 0.0, 0.0)
    assert localizer.on_scan(25 * MS, scan, ANGLES) is not None
    assert "scan clock went back 40.020 s" in localizer.warnings[-1].message


@pytest.mark.parametrize("twist", [(math.nan, 0.0, 0.0), (1.0, 0.0, math.inf)])
def test_a_non_finite_twist_never_raises_and_never_reaches_a_pose(room, twist):
    localizer = still_localizer(room)
    localizer.on_odometry(0, 0.0, 0.0, 0.0)
    assert not localizer.on_odometry(20 * MS, *twist)
    estimate = localizer.on_scan(30 * MS, true_scan(room, [0.0, 0.0, 0.0]), ANGLES)
    assert estimate is not None and estimate.is_finite()
    assert np.all(np.isfinite(localizer.filter.particles))
    assert [w.source for w in localizer.warnings] == ["odometry"]


def test_an_implausible_twist_is_ignored_with_a_warning_naming_the_limit(room):
    localizer = still_localizer(room)
    localizer.on_odometry(0, 0.0, 0.0, 0.0)
    assert not localizer.on_odometry(20 * MS, 1e300, 0.0, 0.0)
    assert not localizer.on_odometry(30 * MS, 0.0, 0.0, -1500.0)
    estimate = localizer.on_scan(40 * MS, true_scan(room, [0.0, 0.0, 0.0]), ANGLES)
    np.testing.assert_allclose(estimate.mean, [0.0, 0.0, 0.0], atol=1e-12)
    first, second = (w.message for w in localizer.warnings)
    assert "speed of 1e+300 m/s, above max_speed = 1000 m/s" in first
    assert "yaw rate of -1500 rad/s, beyond max_yaw_rate = 1000 rad/s" in second


# Past the plausibility limits, the filter's own guards still keep a huge displacement from any pose.
NO_TWIST_LIMIT = {"max_odometry_speed": 1e308, "max_odometry_yaw_rate": 1e308}


def test_an_absurd_twist_never_raises_and_no_estimate_it_spoils_is_returned(room):
    localizer = still_localizer(room, walls_stop_particles=False, **NO_TWIST_LIMIT)
    localizer.on_odometry(0, 0.0, 0.0, 0.0)
    localizer.on_odometry(20 * MS, 1e300, 0.0, 0.0)
    estimate = localizer.on_scan(30 * MS, true_scan(room, [0.0, 0.0, 0.0]), ANGLES)
    assert estimate is None or estimate.is_finite()
    assert "not finite" in localizer.warnings[-1].message


def test_walls_stop_an_absurd_twist_and_the_estimate_stays_where_the_car_is(room):
    localizer = still_localizer(room, **NO_TWIST_LIMIT)
    localizer.on_odometry(0, 0.0, 0.0, 0.0)
    localizer.on_odometry(20 * MS, 1e300, 0.0, 0.0)
    estimate = localizer.on_scan(30 * MS, true_scan(room, [0.0, 0.0, 0.0]), ANGLES)
    assert estimate is not None and estimate.is_finite()
    assert math.hypot(*estimate.mean[:2]) < 0.1
    assert localizer.filter.last_stopped == localizer.filter.num_particles


@pytest.mark.parametrize(
    ("pose", "covariance", "warned", "placed"),
    [
        ([0.0, math.nan, 0.0], None, "not 3 finite numbers", False),
        ([0.0, 0.0], None, "not 3 finite numbers", False),
        ("here", None, "not 3 finite numbers", False),
        ([0.0, 0.0, 0.0], np.full((3, 3), np.nan), "covariance is not finite", True),
        ([0.0, 0.0, 0.0], np.eye(2), "covariance is not finite or not 3x3", True),
        ([0.0, 0.0, 0.0], np.diag([0.1, -0.1, 0.1]), "covariance has a negative variance", True),
        ([0.0, 0.0, 0.0], np.diag([0.1, 0.1, 40.0]), "spreads beyond the map (8.6 m across) or a full turn", True),
        ([0.0, 0.0, 0.0], np.full((3, 3), 9e307), "spreads beyond the map", True),
    ],
)
def test_a_bad_initial_pose_is_warned_about(room, pose, covariance, warned, placed):
    localizer = Localizer(room, FilterConfig(), np.random.default_rng(0))
    assert localizer.on_initial_pose(pose, covariance, stamp_ns=7) is placed
    assert localizer.initialized is placed
    assert warned in localizer.warnings[-1].message and localizer.warnings[-1].stamp_ns == 7
    if placed:
        np.testing.assert_allclose(np.std(localizer.filter.particles[:, 0]), 0.1, rtol=0.2)


def test_warnings_go_to_the_callback_when_one_is_given(room):
    heard = []
    localizer = Localizer(room, FilterConfig(), on_warning=heard.append)
    localizer.on_scan(0, np.ones(1081), ANGLES)
    assert [w.source for w in heard] == ["scan"] and localizer.warnings == []


def test_asking_for_more_beams_than_the_scan_has_warns_once_and_scores_each_beam_once(room):
    # Issue #13 S3: 2000 beams of a 1081-beam scan counted most beams twice.
    localizer = still_localizer(room, num_beams_per_particle=2000)
    scan = true_scan(room, [0.0, 0.0, 0.0])
    for stamp_ms in (25, 50, 75):
        assert localizer.on_scan(stamp_ms * MS, scan, ANGLES) is not None
    (warning,) = localizer.warnings
    assert warning.message == (
        "num_beams_per_particle = 2000, but the scan has only 1081 beams in scan_field_of_view: "
        "scoring each of those 1081 once"
    )


@pytest.mark.parametrize(("scan_matching", "expected_x_m", "within_m"), [(True, 0.0, 0.04), (False, 2.0, 0.11)])
def test_scan_matching_holds_a_car_whose_wheels_spin_where_it_stands(room, scan_matching, expected_x_m, within_m):
    # The wheels report 1 m/s for 2 s; every scan is taken from the origin. The particles all move exactly with the
    # odometry (deterministic), so only the scan matching can tell them the car did not move.
    localizer = still_localizer(room, scan_matching=scan_matching, recovery="off")
    scan = true_scan(room, [0.0, 0.0, 0.0])
    for step in range(101):
        localizer.on_odometry(step * 20 * MS, 1.0, 0.0, 0.0)
        if step % 2 == 1:
            estimate = localizer.on_scan(step * 20 * MS + 5 * MS, scan, ANGLES)
    # With it, the estimate is pulled back at every 0.1 s keyframe and held between them by the contradiction
    # carried on to the odometry (without the carry it ran 0.066 m ahead, most of a period's 0.1 m of odometry).
    assert estimate.mean[0] == pytest.approx(expected_x_m, abs=within_m)
    assert localizer.warnings == []
