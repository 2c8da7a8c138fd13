"""The particle filter: tracking and convergence on Stata, global localisation, recovery, estimates, bad input."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from conftest import box_room

from localization.geometry import compose, relative, wrap_angle
from localization.map import OccupancyGrid
from localization.particle_filter import ParticleFilter
from localization.raycast import range_method
from localization.sensor_model import SensorModel

SCAN_ANGLES = np.linspace(-np.radians(135), np.radians(135), 1081)


def l_room(resolution=0.05):
    """An asymmetric L-shaped room, 8 m x 6 m with a 4 m x 3 m corner cut out and a pillar: no symmetry."""
    nx, ny = round(8.0 / resolution), round(6.0 / resolution)
    free = np.zeros((ny, nx), dtype=bool)
    free[1:-1, 1:-1] = True
    free[round(3.0 / resolution) :, round(4.0 / resolution) :] = False  # the cut-out corner (upper right)
    pillar = slice(round(1.5 / resolution), round(1.9 / resolution))
    free[pillar, round(2.0 / resolution) : round(2.4 / resolution)] = False
    return OccupancyGrid(~free, np.ones_like(free), resolution, [0.0, 0.0, 0.0], name="l_room")


def drive(pf, scanner, truth, rng, odometry_noise=0.02, range_noise=0.01):
    """Feed the filter noisy odometry and ray-cast scans along a true trajectory; returns the estimates."""
    estimates = []
    for previous, pose in itertools.pairwise(truth):
        odometry = relative(previous, pose)
        pf.predict(odometry * (1 + rng.normal(0, odometry_noise, 3)))
        scan = scanner.ranges(pose, SCAN_ANGLES)[0] + rng.normal(0, range_noise, SCAN_ANGLES.size)
        estimates.append(pf.update(scan, SCAN_ANGLES))
    return np.array(estimates)


def trajectory(start, speed, yaw_rates, dt=0.025):
    poses = [np.asarray(start, dtype=float)]
    for omega in yaw_rates:
        poses.append(compose(poses[-1], [speed * dt, 0.0, omega * dt]))
    return np.array(poses)


def position_errors(estimates, truth):
    return np.hypot(*(estimates[:, :2] - truth[1:, :2]).T)


@pytest.fixture(scope="module")
def room():
    return l_room()


@pytest.fixture(scope="module")
def room_sensor(room, tmp_path_factory):
    """The L-room's lookup sensor model, built once into a private cache and shared by the filters below."""
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("LOCALIZATION_CACHE_DIR", str(tmp_path_factory.mktemp("lookup-cache")))
        return SensorModel(room, range_method="lookup")


@pytest.fixture(scope="module")
def stata_scanner(stata_map):
    return range_method(stata_map, "exact", max_range=10.0)


def stata_hallway_run(stata_map):
    """10 s down the Stata hallway from the RSS simulator's start (0, 0) at 1.5 m/s, weaving by +-0.2 rad."""
    t = np.arange(400) * 0.025
    yaw_rates = -0.2 * (2 * np.pi / 5) * np.cos(2 * np.pi * t / 5)
    truth = trajectory([0.0, 0.0, 0.0], 1.5, yaw_rates)
    assert np.all(stata_map.is_free(truth[:, :2]))
    return truth


def test_tracks_a_known_trajectory_on_stata_within_a_decimetre(stata_map, stata_scanner):
    rng = np.random.default_rng(11)
    truth = stata_hallway_run(stata_map)
    pf = ParticleFilter(stata_map, 200, rng=np.random.default_rng(12))
    pf.initialize(truth[0])
    errors = position_errors(drive(pf, stata_scanner, truth, rng), truth)
    # The first scans narrow the default 0.1 m cloud. Over 20 other seeds the first estimate was 0.04 m off on
    # average and no error of a whole run reached 0.085 m; this seed's first estimate is 0.106 m off, so the bound
    # holds from the 10th scan (0.25 s) on.
    assert errors[10:].max() < 0.1
    assert np.sqrt(np.mean(errors**2)) < 0.05


def test_converges_from_half_a_metre_off(stata_map, stata_scanner):
    rng = np.random.default_rng(21)
    truth = stata_hallway_run(stata_map)
    pf = ParticleFilter(stata_map, 500, rng=np.random.default_rng(22))
    pf.initialize(truth[0] + [0.0, 0.5, 0.0])  # the default cloud, 0.1 m, around a pose 0.5 m to the side
    assert np.hypot(*pf.estimate()[:2]) > 0.45
    errors = position_errors(drive(pf, stata_scanner, truth, rng), truth)
    assert errors[80:].max() < 0.1  # and has converged after 2 s
    assert pf.convergence() > 90.0


def test_global_localisation_finds_the_pose_in_an_asymmetric_room(room, room_sensor):
    grid = room
    rng = np.random.default_rng(31)
    truth = trajectory([0.8, 0.5, 0.0], 0.8, np.full(120, 0.2))
    assert np.all(grid.is_free(truth[:, :2]))
    pf = ParticleFilter(grid, 3000, rng=np.random.default_rng(32), sensor_model=room_sensor)
    pf.initialize_global()
    assert np.hypot(*(pf.estimate()[:2] - truth[0, :2])) > 1.0  # a uniform cloud's mean is nowhere near
    assert pf.lost  # until a search over the map, as after a kidnap, has found the pose
    errors = position_errors(drive(pf, range_method(grid, "exact"), truth, rng), truth)
    assert errors[-40:].max() < 0.1
    assert not pf.lost


def kidnapped_run(grid, sensor_model, recovery, seed, num_particles=1000, before=None, after=None, **settings):
    """Track along ``before`` (by default 1 s at one pose), then the car is carried to ``after`` (by default 5 m
    away, standing); returns the position errors after that."""
    rng = np.random.default_rng(seed)
    scanner = range_method(grid, "exact")
    before = trajectory([1.0, 1.0, 0.0], 0.5, np.zeros(40)) if before is None else before
    after = trajectory([6.0, 1.5, 2.0], 0.0, np.zeros(200)) if after is None else after
    pf = ParticleFilter(
        grid,
        num_particles,
        rng=np.random.default_rng(seed + 1),
        sensor_model=sensor_model,
        recovery=recovery,
        kld_sampling=False,
        **settings,
    )
    pf.initialize(before[0])
    assert position_errors(drive(pf, scanner, before, rng), before).max() < 0.1
    return position_errors(drive(pf, scanner, after, rng), after)


@pytest.mark.parametrize("seed", [41, 51])
def test_recovery_relocalises_after_a_kidnapping_and_without_it_the_filter_stays_lost(room, room_sensor, seed):
    assert kidnapped_run(room, room_sensor, recovery="off", seed=seed)[-20:].min() > 1.0
    # The car stands still after the kidnapping: without motion to spread them, the few particles that found the
    # pose refine it slowly, so "relocalised" here is within 0.3 m of a pose 5 m away.
    assert kidnapped_run(room, room_sensor, recovery="augmented", seed=seed)[-20:].max() < 0.3
    assert kidnapped_run(room, room_sensor, recovery="health", seed=seed)[-20:].max() < 0.3


@pytest.mark.parametrize("confirm_s", [0.0, 1.0, 2.0])
def test_a_search_over_the_map_goes_on_for_recovery_confirm_s_after_the_pose_is_found(room, room_sensor, confirm_s):
    rng = np.random.default_rng(41)
    scanner = range_method(room, "exact")
    before = trajectory([1.0, 1.0, 0.0], 0.5, np.zeros(40))
    after = trajectory([6.0, 1.5, 2.0], 0.0, np.zeros(200))  # carried 5 m away, standing
    pf = ParticleFilter(
        room, 200, rng=np.random.default_rng(42), sensor_model=room_sensor, recovery_confirm_s=confirm_s
    )
    pf.initialize(before[0])
    drive(pf, scanner, before, rng)
    lost, injected, counts, errors = [], [], [], []
    for previous, pose in itertools.pairwise(after):
        errors.append(position_errors(drive(pf, scanner, np.array([previous, pose]), rng), np.array([previous, pose])))
        lost.append(pf.lost)
        injected.append(pf.last_injected)
        counts.append(pf.num_particles)
    found = int(np.flatnonzero(lost)[-1]) + 1
    assert 10 < found < 100  # searched near the estimate for recovery_local_s (40 scans), then over the map
    confirming = round(confirm_s / 0.025)  # scans at the nominal 40 Hz
    # The guesses go on replacing recovery_rate (10/s) of the particles, 22 % a scan, at KLD's count for the cloud
    # found (its minimum, 200, here), not at the search's max_particles.
    assert all(30 <= n <= 60 for n in injected[found : found + confirming])
    # Then they stop (one scan later when the stamps, sums of 0.025 s, fall a rounding error short of the end).
    assert not any(injected[found + confirming + 1 :])
    assert max(counts[found:]) == 200
    assert np.concatenate(errors[found:]).max() < 0.1  # unweighed guesses stay out of the estimate


def test_heading_estimate_across_the_seam():
    grid = box_room(6.0)
    pf = ParticleFilter(grid, 4000, rng=np.random.default_rng(61))
    pf.initialize([0.0, 0.0, np.pi - 0.01], std=(0.05, 0.05, 0.05))
    headings = pf.particles[:, 2]
    assert headings.min() < -3.0 and headings.max() > 3.0  # the cloud really straddles +-pi
    assert abs(wrap_angle(pf.estimate()[2] - (np.pi - 0.01))) < 4 * 0.05 / np.sqrt(4000)
    # The heading variance is the cloud's, not the ~pi^2 a naive variance across the seam would give.
    standard_error = 0.05**2 * np.sqrt(2 / 4000)
    assert abs(pf.covariance()[2, 2] - 0.05**2) < 4 * standard_error


def test_tracks_a_turn_in_place_across_the_seam(room, room_sensor):
    grid = room
    rng = np.random.default_rng(62)
    truth = trajectory([2.0, 1.0, 2.8], 0.0, np.full(80, 0.5))  # from 2.8 rad through pi to -2.5 rad
    pf = ParticleFilter(grid, 300, rng=np.random.default_rng(63), sensor_model=room_sensor)
    pf.initialize(truth[0])
    estimates = drive(pf, range_method(grid, "exact"), truth, rng)
    heading_errors = np.abs(wrap_angle(estimates[:, 2] - truth[1:, 2]))
    assert truth[-1, 2] < -2.0 and heading_errors.max() < np.radians(3)


def test_convergence_by_hand():
    pf = ParticleFilter(box_room(6.0), 10, rng=np.random.default_rng(0))
    pf.set_particles([[0.0, 0.0, 0.0]] * 7 + [[1.0, 0.0, 0.0]] * 3)
    # Mean x = 0.3: the seven are 0.3 m from it and the three 0.7 m.
    assert pf.convergence() == 0.0
    assert pf.convergence(radius=0.5) == pytest.approx(70.0)
    assert pf.convergence(radius=0.8) == pytest.approx(100.0)
    pf.set_particles([[0.0, 0.0, 0.0]] * 7 + [[1.0, 0.0, 0.0]] * 3, weights=[1.0] * 7 + [7.0 / 3] * 3)
    np.testing.assert_allclose(pf.estimate(), [0.5, 0.0, 0.0], atol=1e-12)
    assert pf.convergence(radius=0.6) == pytest.approx(100.0)
    assert pf.effective_sample_size() == pytest.approx(1 / (7 * (1 / 14) ** 2 + 3 * (7 / 3 / 14) ** 2))


def test_initial_covariance_is_sampled():
    pf = ParticleFilter(box_room(6.0), 20_000, rng=np.random.default_rng(71))
    covariance = np.array([[0.04, 0.01, 0.0], [0.01, 0.09, 0.0], [0.0, 0.0, 0.01]])
    pf.initialize([0.5, -0.5, 1.0], covariance=covariance)
    standard_error = np.sqrt((covariance**2 + np.outer(np.diag(covariance), np.diag(covariance))) / 20_000)
    assert np.all(np.abs(pf.covariance() - covariance) < 4 * standard_error)


def test_ess_policy_resamples_only_when_the_weights_degenerate():
    grid = box_room(6.0)
    truth = np.array([0.5, 0.2, 0.3])
    scan = range_method(grid, "exact").ranges(truth, SCAN_ANGLES)[0]
    fixed = {"range_method": "exact", "resample_when": "ess", "kld_sampling": False}
    weak = ParticleFilter(grid, 500, np.random.default_rng(81), **fixed)
    faint = ParticleFilter(grid, 500, np.random.default_rng(81), squash_exponent=1e-4, **fixed)
    for pf in (weak, faint):
        pf.initialize(truth, std=(0.3, 0.3, 0.2))
        pf.update(scan, SCAN_ANGLES)
    # A faint likelihood keeps the ESS above half: the weights stay unequal and no particle moved.
    assert faint.effective_sample_size() > 250 and np.ptp(faint.weights) > 0
    # The full likelihood collapses the ESS below half: the filter resampled to equal weights.
    assert np.ptp(weak.weights) == 0 and weak.effective_sample_size() == pytest.approx(500)


def test_same_seed_same_particles():
    grid = box_room(6.0)
    scan = range_method(grid, "exact").ranges([0.0, 0.0, 0.0], SCAN_ANGLES)[0]
    runs = []
    for seed in (5, 5, 6):
        pf = ParticleFilter(grid, 200, rng=np.random.default_rng(seed), range_method="exact")
        pf.initialize([0.0, 0.0, 0.0])
        pf.predict([0.1, 0.0, 0.05])
        pf.update(scan, SCAN_ANGLES)
        runs.append(pf.particles)
    np.testing.assert_array_equal(runs[0], runs[1])
    assert not np.array_equal(runs[0], runs[2])


def test_a_thousand_beams_give_finite_normalised_weights():
    grid = box_room(6.0)
    scan = range_method(grid, "exact").ranges([0.0, 0.0, 0.0], SCAN_ANGLES)[0]
    pf = ParticleFilter(grid, 300, np.random.default_rng(9), range_method="exact", num_beams_per_particle=1000)
    pf.initialize([0.0, 0.0, 0.0], std=(0.2, 0.2, 0.1))
    pf.update(scan, SCAN_ANGLES)
    assert np.all(np.isfinite(pf.weights)) and pf.weights.sum() == pytest.approx(1.0)
    assert np.hypot(*pf.estimate()[:2]) < 0.05


def test_bad_input_is_rejected_or_survived():
    grid = box_room(6.0)
    pf = ParticleFilter(grid, 100, rng=np.random.default_rng(3), range_method="exact")
    pf.initialize([0.0, 0.0, 0.0])
    before = pf.particles
    with pytest.raises(ValueError, match="odometry"):
        pf.predict([np.nan, 0.0, 0.0])
    np.testing.assert_array_equal(pf.particles, before)
    with pytest.raises(ValueError, match="as many ranges as angles"):
        pf.update(np.ones(10), np.linspace(-1, 1, 11))
    with pytest.raises(ValueError, match="angles must be finite"):
        pf.update(np.ones(3), np.array([0.0, np.nan, 1.0]))
    with pytest.raises(ValueError, match="initial pose"):
        pf.initialize([0.0, np.inf, 0.0])
    with pytest.raises(ValueError, match="particles must be finite"):
        pf.set_particles(np.zeros((5, 2)))
    # A scan of nothing but invalid ranges is scored as max-range returns: no NaN reaches the pose.
    estimate = pf.update(np.full(SCAN_ANGLES.size, np.nan), SCAN_ANGLES)
    assert np.all(np.isfinite(estimate)) and np.all(np.isfinite(pf.weights))


def test_covariance_is_the_weighted_covariance_with_wrapped_headings():
    pf = ParticleFilter(box_room(), num_particles=4, rng=np.random.default_rng(0))
    particles = np.array([[1.0, 2.0, np.pi - 0.1], [1.5, 2.0, -np.pi + 0.1], [1.0, 3.0, np.pi - 0.2], [0.5, 1.0, 3.0]])
    weights = np.array([0.1, 0.2, 0.3, 0.4])
    pf.set_particles(particles, weights)
    mean = pf.estimate()
    residuals = particles - mean
    residuals[:, 2] = wrap_angle(residuals[:, 2])
    expected = (residuals * weights[:, None]).T @ residuals
    np.testing.assert_allclose(pf.covariance(), expected, rtol=1e-12, atol=1e-15)
    assert pf.effective_sample_size() == pytest.approx(1.0 / np.sum(weights**2))


def test_a_config_builds_the_filter_including_its_motion_model():
    from localization.config import FilterConfig
    from localization.motion_model import OdometryMotionModel

    config = FilterConfig.from_mapping({"num_particles": 50, "motion_model": "odometry", "kld_sampling": False})
    pf = ParticleFilter(box_room(), rng=np.random.default_rng(0), config=config)
    assert pf.num_particles == 50
    assert isinstance(pf.motion_model, OdometryMotionModel)
    with pytest.raises(TypeError, match="either config or"):
        ParticleFilter(box_room(), num_particles=50, config=config)


def test_particles_injected_by_recovery_stay_out_of_the_estimate_until_a_scan_weighs_them():
    pf = ParticleFilter(
        box_room(), num_particles=100, rng=np.random.default_rng(3), recovery="augmented", kld_sampling=False
    )
    pf.initialize([1.0, -1.0, 0.3], std=[0.01, 0.01, 0.01])
    # As an update does when the likelihood collapses; with no beams to score them on, the guesses are uniform.
    pf._resample_particles(0.3, None, ranges=np.zeros(0), angles=np.zeros(0))
    injected = pf.last_injected
    particles = pf.particles
    spread = np.hypot(particles[:, 0] - 1.0, particles[:, 1] + 1.0) > 0.2
    assert 15 <= injected == spread.sum() <= 45
    np.testing.assert_allclose(pf.estimate()[:2], particles[~spread, :2].mean(axis=0), atol=1e-12)
    assert pf.convergence() == pytest.approx(100.0)
    assert np.sqrt(pf.covariance()[0, 0]) < 0.05
    assert pf.effective_sample_size() == pytest.approx(100.0)  # the weights themselves stay uniform


def pinned_run(walls_stop_particles, seed=7, recovery="health"):
    """The car, its lidar 0.275 m ahead of base_link, is pinned with the lidar 5 cm from the 10 m box room's east
    wall for 3 s while the wheels report 2 m/s; returns the position errors of the pinned seconds."""
    grid = box_room()
    rng = np.random.default_rng(seed)
    scanner = range_method(grid, "exact")
    pinned = np.array([4.675, 0.0, 0.0])
    lidar = pinned + np.array([0.275, 0.0, 0.0])
    pf = ParticleFilter(
        grid,
        300,
        rng=np.random.default_rng(seed + 1),
        range_method="exact",
        lidar_offset_x=0.275,
        walls_stop_particles=walls_stop_particles,
        recovery=recovery,
    )
    pf.initialize(pinned, std=(0.02, 0.02, 0.02))
    errors = []
    for _ in range(120):  # 3 s at 40 Hz, 5 cm of wheel odometry per scan
        pf.predict(np.array([0.05, 0.0, 0.0]))
        scan = scanner.ranges(lidar, SCAN_ANGLES)[0] + rng.normal(0, 0.01, SCAN_ANGLES.size)
        errors.append(np.hypot(*(pf.update(scan, SCAN_ANGLES)[:2] - pinned[:2])))
    return np.array(errors)


def test_walls_stop_the_estimate_of_a_pinned_car_whose_wheels_spin_and_without_them_it_goes_through():
    assert pinned_run(walls_stop_particles=True).max() < 0.3
    assert pinned_run(walls_stop_particles=True, recovery="off").max() < 0.3
    # Without walls, only recovery (which searches once the estimate is far through the wall) brings it back.
    assert pinned_run(walls_stop_particles=False, recovery="off")[-1] > 1.0


def _first_back(errors, within_m=0.3):
    """Index of the first scan from which the position error stays within ``within_m``."""
    outside = np.flatnonzero(errors > within_m)
    return 0 if outside.size == 0 else int(outside[-1]) + 1


def test_scan_scored_guesses_find_a_kidnapped_car_sooner_than_uniform_ones(room, room_sensor):
    def scans_until_back(candidates, seed):
        errors = kidnapped_run(room, room_sensor, "health", seed, num_particles=100, recovery_candidates=candidates)
        return _first_back(errors)

    # 100 particles: uniform guesses take 47-192 scans over these seeds; guesses scored on the scan 47-59.
    uniform = [scans_until_back(1, seed) for seed in (41, 51, 61)]
    scored = [scans_until_back(30, seed) for seed in (41, 51, 61)]
    assert max(scored) < 100 and np.mean(scored) <= 0.6 * np.mean(uniform), (scored, uniform)


def test_global_guesses_are_drawn_where_the_scan_fits(room, room_sensor):
    truth = np.array([6.0, 1.5, 2.0])
    scan = range_method(room, "exact").ranges(truth, SCAN_ANGLES)[0]
    beams = room_sensor.select_beams(SCAN_ANGLES)

    def near_truth(candidates):
        pf = ParticleFilter(
            room, 200, rng=np.random.default_rng(5), sensor_model=room_sensor, recovery_candidates=candidates
        )
        guesses = pf._global_guesses(4000, scan[beams], SCAN_ANGLES[beams])
        assert guesses.shape == (4000, 3) and np.all(room.is_free(guesses[:, :2]))
        close = np.hypot(*(guesses[:, :2] - truth[:2]).T) < 0.5
        return np.mean(close & (np.abs(wrap_angle(guesses[:, 2] - truth[2])) < 0.3))

    # Uniform guesses land near the truth about 0.785 m^2 / 40 m^2 x 0.6 rad / 2 pi = 0.2 % of the time.
    assert near_truth(1) < 0.01
    assert near_truth(30) > 0.05


def mirror_room(resolution=0.05):
    """An 8 m x 5 m room with a 1 m pillar off its centre: a pose and its image turned half a turn about the centre
    see the same walls, and only the pillar tells them apart."""
    nx, ny = round(8.0 / resolution), round(5.0 / resolution)
    free = np.zeros((ny, nx), dtype=bool)
    free[1:-1, 1:-1] = True
    free[round(1.0 / resolution) : round(2.0 / resolution), round(2.0 / resolution) : round(3.0 / resolution)] = False
    return OccupancyGrid(~free, np.ones_like(free), resolution, [0.0, 0.0, 0.0], name="mirror_room")


@pytest.fixture(scope="module")
def mirror(tmp_path_factory):
    grid = mirror_room()
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("LOCALIZATION_CACHE_DIR", str(tmp_path_factory.mktemp("lookup-cache")))
        return grid, SensorModel(grid, range_method="lookup")


@pytest.mark.parametrize("seed", [1, 3, 5])
def test_the_watch_finds_a_car_carried_to_the_mirror_image_of_its_estimate(mirror, seed):
    grid, sensor_model = mirror
    before = trajectory([1.0, 3.8, 0.0], 0.3, np.zeros(40))
    x, y, theta = before[-1]
    after = trajectory([8.0 - x, 5.0 - y, theta + np.pi], 0.3, np.zeros(200))  # turned about the centre (4, 2.5)

    def errors_after_the_kidnap(watch):
        return kidnapped_run(grid, sensor_model, "health", seed, 200, before, after, recovery_watch_candidates=watch)

    # Nearly every beam agrees with the mirror image (health 0.88), so the lost detector alone never flags it.
    assert errors_after_the_kidnap(0)[-20:].min() > 3.0
    # The watch's rivals near the true pose beat it on the pillar's beams: back within 130 scans in these seeds.
    errors = errors_after_the_kidnap(30)
    assert _first_back(errors) < 130 and errors[-20:].max() < 0.1


def test_while_tracked_a_scan_with_fewer_than_min_scan_returns_changes_nothing(room, room_sensor):
    pose = np.array([2.0, 4.0, 0.0])
    angles = np.linspace(-2.35, 2.35, 100)
    scan = range_method(room, "exact").ranges(pose, angles)[0]
    dark = np.full(angles.size, np.inf)  # black walls: nothing returns
    dark[:9] = scan[:9]

    def weighed(ranges, **settings):
        pf = ParticleFilter(room, 200, rng=np.random.default_rng(9), sensor_model=room_sensor, **settings)
        pf.initialize(pose)
        before = pf.particles, pf.weights
        pf.weigh(ranges, angles)
        return not (np.array_equal(pf.particles, before[0]) and np.array_equal(pf.weights, before[1]))

    assert not weighed(dark)  # 9 returns, under the default 10
    assert weighed(dark, min_scan_returns=9)
    assert weighed(np.where(np.arange(angles.size) < 10, scan, np.inf))
    assert weighed(np.full(angles.size, np.inf), min_scan_returns=0)  # the lab's filter weighs every scan


@pytest.mark.parametrize("min_beams", [1, 10])
def test_one_beam_through_a_wall_among_scans_without_returns_sends_the_estimate_off_only_when_one_beam_counts(
    room, room_sensor, min_beams
):
    # The car stands in the L room with black walls: every beam but one returns nothing, and that one reads 1 m
    # past the wall it points at (a stray return). 100 beams, the filter's scored count, so that it is scored; every
    # scan weighed, so that the health alone decides.
    pose = np.array([2.0, 4.0, 0.0])
    angles = np.linspace(-2.35, 2.35, 100)
    pf = ParticleFilter(
        room,
        200,
        rng=np.random.default_rng(5),
        sensor_model=room_sensor,
        kld_sampling=False,
        health_min_beams=min_beams,
        min_scan_returns=0,
    )
    pf.initialize(pose)
    scan = range_method(room, "exact").ranges(pose, angles)[0]
    for _ in range(10):
        pf.update(scan, angles)
    assert not pf.lost and pf.health == 1.0
    dark = np.full(angles.size, np.inf)
    dark[50] = scan[50] + 1.0  # straight ahead, through the east wall
    errors = [np.hypot(*(pf.update(dark, angles)[:2] - pose[:2])) for _ in range(10)]
    if min_beams == 1:  # flagged on the first scan, and the search wanders off: 0.86 m after 10 scans
        assert pf.lost and max(errors) > 0.5
    else:
        assert not pf.lost and pf.health == 1.0 and max(errors) < 0.05


@pytest.mark.parametrize("seed", [1, 3, 5])
def test_a_health_a_little_short_while_driving_sends_the_search_over_the_whole_map(mirror, seed):
    grid, sensor_model = mirror
    before = trajectory([6.0, 1.8, 0.0], 1.0, np.full(80, 2.0))  # circling 0.5 m about (6.0, 2.3), 2.5 cm a scan
    x, y, theta = before[-1]
    after = trajectory([8.0 - x, 5.0 - y, theta + np.pi], 1.0, np.full(400, 2.0))  # the same, in the mirror image

    def errors_after_the_kidnap(**evidence):
        return kidnapped_run(grid, sensor_model, "health", seed, 200, before, after, **evidence)

    # The mirror image's health is 0.93 of the baseline: the smoothed health never flags it, nor does a sum with
    # the default drift of 0.1 in this small room, so the settings here ask for less.
    assert errors_after_the_kidnap(lost_evidence=0.0)[-20:].min() > 3.0
    errors = errors_after_the_kidnap(lost_evidence=0.02, lost_evidence_drift=0.03)
    assert _first_back(errors) < 40 and errors[-20:].max() < 0.1


def test_predict_every_other_particle_moves_half_the_cloud_and_leaves_the_rest():
    pf = ParticleFilter(box_room(6.0), 7, deterministic=True, range_method="exact", kld_sampling=False)
    pf.initialize(np.array([0.0, 0.0, 0.5]), std=np.array([0.3, 0.3, 0.2]))
    before = pf.particles
    pf.predict([0.2, 0.0, 0.1], every=2)
    after = pf.particles
    np.testing.assert_allclose(after[::2], compose(before[::2], np.array([0.2, 0.0, 0.1])), atol=1e-12)
    np.testing.assert_array_equal(after[1::2], before[1::2])


def test_predict_every_other_particle_can_move_the_rest_by_a_step_of_their_own():
    # In a 6 m box room the wall starts at x = 3 m: with every particle heading east from x = 2.8 m, the half given
    # 0.2 m is stopped, and the half given 0.05 m is not.
    pf = ParticleFilter(box_room(6.0), 7, deterministic=True, range_method="exact", kld_sampling=False)
    pf.initialize(np.array([2.8, 0.0, 0.0]), std=np.array([0.0, 0.5, 0.0]))
    before = pf.particles
    pf.predict([0.2, 0.0, 0.0], every=2, others=[0.05, 0.0, 0.0])
    after = pf.particles
    np.testing.assert_array_equal(after[::2], before[::2])
    np.testing.assert_allclose(after[1::2], before[1::2] + np.array([0.05, 0.0, 0.0]), atol=1e-12)
    assert pf.last_stopped == 4
    with pytest.raises(ValueError, match="three finite numbers"):
        pf.predict([0.2, 0.0, 0.0], every=2, others=[math.nan, 0.0, 0.0])
    np.testing.assert_array_equal(pf.particles, after)


@pytest.mark.parametrize(("scans", "started"), [(1, [True, False, True, True]), (2, [False, False, False, True])])
def test_a_candidate_must_fit_better_on_several_scans_in_a_row_to_start_the_search(monkeypatch, scans, started):
    pf = ParticleFilter(box_room(6.0), 7, range_method="exact", kld_sampling=False, recovery_margin_scans=scans)
    outcomes = iter([True, False, True, True])
    monkeypatch.setattr(pf, "_fits_better_elsewhere", lambda *args: next(outcomes))
    results = [pf._fits_better_elsewhere_again(np.zeros(7), np.ones(3), np.zeros(3)) for _ in range(4)]
    # With 2, the lone first scan and the one after a miss are not enough; the second of two in a row is.
    assert results == started
