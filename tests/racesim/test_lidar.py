"""The simulated lidar: beam layout, the error model's statistics, REP 117 limits, determinism and motion skew."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from racesim.lidar import Lidar, LidarConfig
from racesim.messages import LaserScan
from racesim.raycaster import SegmentRaycaster
from racesim.world import DarkSurface, Rectangle

NOISE_FREE = {"sigma_hit_m": 0.0, "p_short": 0.0, "p_dropout": 0.0, "p_random": 0.0}


def square(half=5.0):
    h = half
    return np.array([[-h, -h, h, -h], [h, -h, h, h], [h, h, -h, h], [-h, h, -h, -h]], dtype=float)


def polygon_room(radius, sides):
    """A regular polygon of walls inscribed in a circle of ``radius`` about the origin."""
    a = np.linspace(0.0, 2 * np.pi, sides + 1)
    pts = radius * np.column_stack([np.cos(a), np.sin(a)])
    return np.column_stack([pts[:-1], pts[1:]])


def make_lidar(seed=0, segments=None, **overrides):
    config = LidarConfig(**overrides)
    caster = SegmentRaycaster(square() if segments is None else segments, cell_size=0.5)
    return Lidar(config, caster, np.random.default_rng(seed))


def test_default_config_is_the_ust_10lx():
    cfg = LidarConfig()
    assert (cfg.num_beams, cfg.rate_hz, cfg.range_min, cfg.range_max) == (1081, 40.0, 0.06, 10.0)
    assert cfg.field_of_view == pytest.approx(math.radians(270.0))
    assert (cfg.offset_x, cfg.sigma_hit_m, cfg.p_short, cfg.p_dropout, cfg.p_random) == (
        0.275,
        0.01,
        0.005,
        0.005,
        0.002,
    )
    assert cfg.motion_skew is False and cfg.sweep_time == 0.025
    assert cfg.period == 0.025


def test_beam_angles_span_minus_to_plus_135_degrees_symmetrically():
    lidar = make_lidar()
    angles = lidar.angles
    assert angles.shape == (1081,)
    # The first angle and the increment are float32 (as in sensor_msgs/LaserScan): each is within a float32
    # rounding (relative 2^-24) of its exact value, so the last beam is within 1081 of those of +135 degrees.
    config = lidar.config
    assert np.float32(config.angle_min) == config.angle_min
    assert np.float32(config.angle_increment) == config.angle_increment
    bound = 2.0**-24 * (math.radians(135.0) + 1080 * math.radians(0.25))
    assert angles[0] == pytest.approx(math.radians(-135.0), abs=2.0**-24 * math.radians(135.0))
    assert angles[-1] == pytest.approx(math.radians(135.0), abs=bound)
    assert abs(angles[540]) <= bound
    np.testing.assert_allclose(angles, -angles[::-1], rtol=0, atol=2 * bound)
    np.testing.assert_allclose(np.diff(angles), math.radians(0.25), rtol=2.0**-23)
    scan = lidar.scan(1.5, np.zeros(3))
    assert isinstance(scan, LaserScan)
    np.testing.assert_array_equal(scan.angles, angles)  # the message's angles are the lidar's, bit for bit
    assert (scan.stamp, scan.range_min, scan.range_max, scan.time_increment) == (1.5, 0.06, 10.0, 0.0)
    assert scan.angle_min == angles[0]


def test_noise_free_scan_is_the_raycasters_ranges_as_float32():
    lidar = make_lidar(**NOISE_FREE)
    pose = np.array([1.0, -2.0, 0.4])
    scan = lidar.scan(0.0, pose)
    expected = lidar.raycaster.sweep(pose, lidar.angles, 10.0)
    assert scan.ranges.dtype == np.float32
    np.testing.assert_array_equal(scan.ranges, expected.astype(np.float32))
    assert np.all(np.isfinite(scan.ranges))  # a 10 m square: every beam hits a wall within 10 m
    # Straight ahead from (1, -2) heading 0.4 rad the beam meets the wall x = 5.
    assert scan.ranges[540] == np.float32(4.0 / math.cos(0.4))


def test_gaussian_noise_on_hits_has_zero_mean_and_sigma_hit_spread():
    sigma = 0.01
    lidar = make_lidar(seed=1, **{**NOISE_FREE, "sigma_hit_m": sigma})
    pose = np.array([0.3, 0.2, 0.1])
    truth = lidar.true_ranges(pose)
    errors = np.concatenate([lidar.scan(0.0, pose).ranges - truth for _ in range(200)])
    n = errors.size
    assert abs(errors.mean()) < 4 * sigma / math.sqrt(n)
    assert abs(errors.std() - sigma) < 4 * sigma / math.sqrt(2 * n)


def test_dropout_fraction_matches_p_dropout():
    p = 0.2
    lidar = make_lidar(seed=2, **{**NOISE_FREE, "p_dropout": p})
    ranges = np.concatenate([lidar.scan(0.0, np.zeros(3)).ranges for _ in range(100)])
    n = ranges.size
    dropped = np.isposinf(ranges)
    assert abs(dropped.mean() - p) < 4 * math.sqrt(p * (1 - p) / n)
    # The beams that came back are exact.
    truth = np.tile(lidar.true_ranges(np.zeros(3)).astype(np.float32), 100)
    np.testing.assert_array_equal(ranges[~dropped], truth[~dropped])


def test_short_returns_lie_between_range_min_and_the_truth_uniformly():
    lidar = make_lidar(seed=3, **{**NOISE_FREE, "p_short": 1.0})
    pose = np.array([4.0, 4.5, 0.0])  # close to a corner: ranges from 0.5 m to 12 m
    truth = lidar.true_ranges(pose)
    scans = np.stack([lidar.scan(0.0, pose).ranges for _ in range(100)])
    hit = np.isfinite(truth) & (truth <= 10.0)
    short = scans[:, hit]
    assert np.all(short >= np.float32(0.06)) and np.all(short < truth[hit])
    # Uniform in [range_min, r): the fraction of the interval covered has mean 1/2 and variance 1/12.
    fraction = (short - 0.06) / (truth[hit] - 0.06)
    assert abs(fraction.mean() - 0.5) < 4 * math.sqrt(1 / 12 / fraction.size)
    # Beams with nothing within range stay without a return: a short return needs an obstacle.
    assert np.all(np.isposinf(scans[:, ~hit]))


def test_random_returns_are_uniform_over_the_valid_interval():
    lidar = make_lidar(seed=4, **{**NOISE_FREE, "p_random": 1.0})
    ranges = np.concatenate([lidar.scan(0.0, np.zeros(3)).ranges for _ in range(50)])
    assert np.all((ranges >= np.float32(0.06)) & (ranges <= np.float32(10.0)))
    fraction = (ranges - 0.06) / (10.0 - 0.06)
    assert abs(fraction.mean() - 0.5) < 4 * math.sqrt(1 / 12 / fraction.size)


def test_error_modes_apply_in_order_dropout_random_short():
    # Dropout comes first: with certain dropout nothing else shows.
    lidar = make_lidar(seed=5, **{**NOISE_FREE, "p_dropout": 1.0, "p_random": 1.0, "p_short": 1.0})
    assert np.all(np.isposinf(lidar.scan(0.0, np.zeros(3)).ranges))
    # Random before short: with both certain, returns beyond the walls (5 to 7.1 m away) appear.
    lidar = make_lidar(seed=5, **{**NOISE_FREE, "p_random": 1.0, "p_short": 1.0})
    ranges = lidar.scan(0.0, np.zeros(3)).ranges
    assert np.mean(ranges > lidar.true_ranges(np.zeros(3))) > 0.2
    # Half the beams dropped, the rest all random.
    lidar = make_lidar(seed=5, **{**NOISE_FREE, "p_dropout": 0.5, "p_random": 1.0})
    ranges = np.concatenate([lidar.scan(0.0, np.zeros(3)).ranges for _ in range(20)])
    assert abs(np.isposinf(ranges).mean() - 0.5) < 4 * math.sqrt(0.25 / ranges.size)
    assert np.all(np.isposinf(ranges) | (ranges <= 10.0))


def test_range_max_cut_gives_inf_and_too_close_gives_minus_inf():
    lidar = make_lidar(**{**NOISE_FREE, "range_max": 6.0})
    scan = lidar.scan(0.0, np.zeros(3))
    truth = lidar.raycaster.sweep(np.zeros(3), lidar.angles, 20.0)
    np.testing.assert_array_equal(np.isposinf(scan.ranges), truth > 6.0)
    np.testing.assert_array_equal(scan.ranges[truth <= 6.0], truth[truth <= 6.0].astype(np.float32))
    # Walls just beyond range_max are cast (noise can bring them in); whatever happens to them, no finite value
    # above range_max comes out, short returns included.
    for p_short in (0.0, 0.5):
        lidar = make_lidar(seed=7, **{**NOISE_FREE, "sigma_hit_m": 0.01, "p_short": p_short, "range_max": 4.99})
        ranges = np.concatenate([lidar.scan(0.0, np.zeros(3)).ranges for _ in range(20)])
        assert np.isfinite(ranges).any() and np.isposinf(ranges).any()
        assert np.all(np.isposinf(ranges) | (ranges <= np.float32(4.99)))
    # A wall 3 cm ahead is closer than range_min: -inf, while the other walls still read normally.
    near = np.vstack([square(), [[0.03, -1.0, 0.03, 1.0]]])
    lidar = make_lidar(segments=near, **NOISE_FREE)
    ranges = lidar.scan(0.0, np.zeros(3)).ranges
    assert ranges[540] == -np.inf
    assert np.isneginf(ranges).sum() > 10 and np.isfinite(ranges).sum() > 500
    # Inside a round obstacle every beam is too close.
    inside = make_lidar(**NOISE_FREE).scan(0.0, np.zeros(3), circles=[[0.0, 0.0, 0.3]]).ranges
    assert np.all(np.isneginf(inside))
    # Noise near range_min gives -inf, never a finite value below it.
    lidar = make_lidar(seed=6, segments=np.vstack([square(), [[0.065, -1.0, 0.065, 1.0]]]), **NOISE_FREE)
    lidar = Lidar(dataclasses.replace(lidar.config, sigma_hit_m=0.01), lidar.raycaster, np.random.default_rng(6))
    ranges = np.concatenate([lidar.scan(0.0, np.zeros(3)).ranges for _ in range(20)])
    assert np.isneginf(ranges).any()
    assert not np.any(np.isfinite(ranges) & (ranges < 0.06))


def test_obstacles_reach_the_scan():
    lidar = make_lidar(**NOISE_FREE)
    box = np.array([[2.0, -0.5, 3.0, -0.5], [3.0, -0.5, 3.0, 0.5], [3.0, 0.5, 2.0, 0.5], [2.0, 0.5, 2.0, -0.5]])
    assert lidar.scan(0.0, np.zeros(3), extra_segments=box).ranges[540] == np.float32(2.0)
    assert lidar.scan(0.0, np.zeros(3), circles=[[3.0, 0.0, 0.5]]).ranges[540] == np.float32(2.5)


@pytest.mark.parametrize("motion_skew", [False, True])
def test_dark_walls_return_nothing_from_beyond_their_range(motion_skew):
    lidar = make_lidar(motion_skew=motion_skew, **NOISE_FREE)
    east = DarkSurface(3.0, Rectangle(5.0, 0.0, 1.0, 10.0))  # the square's east wall, x = 5 m
    ahead, up_30, left, right = 540, 660, 900, 180  # beams at 0, 30, 90 and -90 degrees
    still = np.zeros(3)
    far = lidar.true_ranges(np.zeros(3), still, dark_surfaces=(east,))
    assert np.isinf(far[ahead]) and np.isinf(far[up_30])  # 5 m and 5 / cos 30 = 5.77 m on the dark wall
    assert far[left] == pytest.approx(5.0) and far[right] == pytest.approx(5.0)  # other walls, as bright as ever
    near = lidar.true_ranges(np.array([3.0, 0.0, 0.0]), still, dark_surfaces=(east,))
    np.testing.assert_allclose(near[[ahead, up_30]], [2.0, 2.0 / math.cos(math.radians(30.0))], rtol=1e-6)
    everywhere = lidar.true_ranges(np.array([3.0, 0.0, 0.0]), still, dark_surfaces=(DarkSurface(4.0),))
    assert everywhere[ahead] == pytest.approx(2.0) and np.isinf(everywhere[left])  # 5 m up: beyond 4 m
    # Something standing in front of a dark wall is not dark: a bin 4.4 m ahead is seen.
    seen = lidar.true_ranges(np.zeros(3), still, circles=[[4.6, 0.0, 0.2]], dark_surfaces=(east,))
    assert seen[ahead] == pytest.approx(4.4) and np.isinf(seen[up_30])
    assert np.isposinf(lidar.scan(0.0, np.zeros(3), still, dark_surfaces=(east,)).ranges[ahead])  # no return


def test_same_seed_same_scans_different_seed_different_scans():
    def run(seed):
        lidar = make_lidar(seed=seed)
        return np.stack([lidar.scan(0.025 * k, np.array([0.1 * k, 0.0, 0.05 * k])).ranges for k in range(5)])

    first, again, other = run(11), run(11), run(12)
    np.testing.assert_array_equal(first, again)
    assert not np.array_equal(first, other)
    assert np.mean(first != other) > 0.5  # the noise differs on most beams


def test_a_scan_draws_the_same_random_numbers_whatever_the_config_and_scene():
    rng_a, rng_b = np.random.default_rng(9), np.random.default_rng(9)
    a = Lidar(LidarConfig(), SegmentRaycaster(square()), rng_a)
    b = Lidar(LidarConfig(**NOISE_FREE, range_max=3.0), SegmentRaycaster(square(2.0)), rng_b)
    a.scan(0.0, np.zeros(3))
    b.scan(0.0, np.array([1.0, 0.5, 2.0]), circles=[[0.0, 1.0, 0.2]])
    assert rng_a.bit_generator.state == rng_b.bit_generator.state


def test_spinning_in_place_in_a_round_room_sees_the_radius_with_or_without_skew():
    radius, sides = 3.0, 3600
    room = polygon_room(radius, sides)
    inscribed = radius * math.cos(math.pi / sides)
    omega = 20.0  # rad/s: a fast spin, 0.37 rad over the sweep
    for skew in (False, True):
        lidar = make_lidar(segments=room, motion_skew=skew, **NOISE_FREE)
        ranges = lidar.scan(0.0, np.zeros(3), velocity=[0.0, 0.0, omega]).ranges
        assert np.all((ranges >= np.float32(inscribed) - 1e-6) & (ranges <= np.float32(radius) + 1e-6))


def test_spinning_skew_turns_beam_i_by_omega_times_its_time():
    # An asymmetric room, so the spin shows in the ranges: each beam leaves at theta0 + angle_i + omega t_i.
    segments = np.array(
        [[-2.0, -3.0, 4.0, -1.0], [4.0, -1.0, 3.0, 5.0], [3.0, 5.0, -3.0, 2.0], [-3.0, 2.0, -2.0, -3.0]]
    )
    lidar = make_lidar(segments=segments, motion_skew=True, **NOISE_FREE)
    pose, omega = np.array([0.2, 0.1, 0.3]), -8.0
    ranges = lidar.scan(0.0, pose, velocity=[0.0, 0.0, omega]).ranges
    t = np.arange(1081) * lidar.config.time_increment
    expected = lidar.raycaster.cast(np.tile(pose[:2], (1081, 1)), pose[2] + lidar.angles + omega * t, 10.0)
    np.testing.assert_allclose(ranges, expected, rtol=1e-6)
    unskewed = lidar.raycaster.sweep(pose, lidar.angles, 10.0)
    assert np.max(np.abs(ranges - unskewed)) > 0.1


def test_moving_straight_at_a_wall_shortens_later_beams():
    v = 2.0
    lidar = make_lidar(motion_skew=True, **NOISE_FREE)
    dt = lidar.config.time_increment
    assert dt == pytest.approx(0.025 * 0.75 / 1080)
    scan = lidar.scan(0.0, np.zeros(3), velocity=[v, 0.0, 0.0])
    assert scan.time_increment == dt
    # By hand: the beam straight ahead, number 540, fires 540 * 17.36 us = 9.375 ms after the first; the lidar
    # has covered 18.75 mm of the 5 m to the wall x = 5.
    assert scan.ranges[540] == pytest.approx(5.0 - 0.01875, abs=1e-6)
    # Every beam that meets the wall ahead is shortened by what the lidar covered, v t_i, seen along the beam.
    angles = lidar.angles
    ahead = np.abs(angles) < math.atan(1.0) - 0.01
    t = np.arange(1081) * dt
    np.testing.assert_allclose(scan.ranges[ahead], (5.0 - v * t[ahead]) / np.cos(angles[ahead]), rtol=1e-6)
    # Without skew, or without a velocity, the sweep is instantaneous.
    static = make_lidar(**NOISE_FREE).scan(0.0, np.zeros(3), velocity=[v, 0.0, 0.0])
    assert static.ranges[540] == 5.0 and static.time_increment == 0.0
    assert lidar.scan(0.0, np.zeros(3)).ranges[540] == 5.0


def test_laser_pose_and_velocity_from_base_link():
    lidar = make_lidar()
    np.testing.assert_allclose(lidar.laser_pose([1.0, 2.0, np.pi / 2]), [1.0, 2.275, np.pi / 2], atol=1e-12)
    # Turning at 2 rad/s swings the laser, 0.275 m ahead, sideways at 0.55 m/s.
    np.testing.assert_allclose(lidar.laser_velocity([1.0, 0.0, 2.0]), [1.0, 0.55, 2.0])


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("num_beams", 1),
        ("num_beams", 10.5),
        ("num_beams", True),
        ("field_of_view", 0.0),
        ("field_of_view", 7.0),
        ("rate_hz", -1.0),
        ("range_min", -0.1),
        ("range_max", 0.05),
        ("range_max", 31.0),
        ("range_max", math.inf),
        ("offset_x", math.nan),
        ("sigma_hit_m", -0.01),
        ("p_short", 1.5),
        ("p_dropout", -0.1),
        ("p_random", "0.1"),
        ("motion_skew", 1),
        ("sweep_time", 0.0),
        ("sweep_time", 0.05),
    ],
)
def test_config_validation_names_the_field(field, value):
    with pytest.raises(ValueError, match=f"LidarConfig.{field}"):
        LidarConfig(**{field: value})


def test_config_accepts_the_30m_limit_and_numpy_numbers():
    cfg = LidarConfig(range_max=30.0, num_beams=np.int64(100), sigma_hit_m=np.float32(0.02))
    assert cfg.range_max == 30.0 and cfg.num_beams == 100 and type(cfg.num_beams) is int
    assert type(cfg.sigma_hit_m) is float


def test_bad_poses_and_velocities_are_refused():
    lidar = make_lidar(motion_skew=True)
    with pytest.raises(ValueError, match="laser_pose"):
        lidar.scan(0.0, [0.0, np.nan, 0.0])
    with pytest.raises(ValueError, match="velocity"):
        lidar.scan(0.0, np.zeros(3), velocity=[1.0, 0.0])
    with pytest.raises(TypeError, match="Generator"):
        Lidar(LidarConfig(), lidar.raycaster, 0)
