"""The likelihood field sensor model: values by hand, skipped beams, the lidar offset, its settings and a filter."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from conftest import box_room

from localization.config import FilterConfig
from localization.geometry import compose, relative, wrap_angle
from localization.likelihood_field import LikelihoodFieldModel, obstacle_distances
from localization.map import OccupancyGrid
from localization.particle_filter import ParticleFilter
from localization.raycast import range_method
from localization.sensor_model import SENSOR_MODEL_NAMES, SensorConfig, SensorModel
from localization.sensor_models import SENSOR_MODELS, sensor_model_from_config

SQUASH = 1 / 2.2


def by_hand(distance_m, z_hit=0.5, z_rand=0.5, sigma=0.2, max_range=10.0):
    """``log p`` of one beam ending ``distance_m`` from the nearest wall, from the formula of table 6.3."""
    gaussian = math.exp(-0.5 * (distance_m / sigma) ** 2) / (math.sqrt(2 * math.pi) * sigma)
    return math.log(z_hit * gaussian + z_rand / max_range)


@pytest.fixture(scope="module")
def room_model():
    """A 4 m box room at 0.1 m: free for |x|, |y| < 2 m; the walls' cell centres at x = +-2.05 m and y = +-2.05 m."""
    return LikelihoodFieldModel(box_room(4.0, resolution=0.1))


def score(model, pose, ranges, angles=None):
    ranges = np.atleast_1d(np.asarray(ranges, dtype=float))
    angles = np.zeros(ranges.size) if angles is None else np.asarray(angles, dtype=float)
    return model.log_likelihood(np.atleast_2d(pose), ranges, angles)[0]


def test_a_beam_ending_on_a_wall_scores_the_gaussians_peak(room_model):
    pose = [0.0, 0.05, 0.0]
    on_wall = score(room_model, pose, 2.05)  # ends in the east wall's cell centre (2.05, 0.05)
    assert on_wall == pytest.approx(by_hand(0.0) * SQUASH, rel=1e-6)
    assert on_wall == pytest.approx(math.log(0.5 / (math.sqrt(2 * math.pi) * 0.2) + 0.5 / 10.0) / 2.2, rel=1e-6)
    # Anywhere in the wall cell is the same cell: the field is per cell.
    assert score(room_model, pose, 2.02) == on_wall
    # Pointing north: the north wall's cell centres are at y = 2.05 m.
    assert score(room_model, [0.05, 0.0, math.pi / 2], 2.05) == pytest.approx(on_wall, rel=1e-6)


def test_a_beam_ending_30_cm_from_a_wall_scores_the_gaussian_at_30_cm(room_model):
    pose = [0.0, 0.05, 0.0]
    assert score(room_model, pose, 1.75) == pytest.approx(by_hand(0.3) * SQUASH, rel=1e-6)  # 3 cells from x = 2.05
    # The room's yaw moves nothing but the frame: the same beam in a room turned 0.3 rad about (0, 0).
    turned = LikelihoodFieldModel(box_room(4.0, resolution=0.1, origin_yaw=0.3))
    turned_pose = [-0.05 * math.sin(0.3), 0.05 * math.cos(0.3), 0.3]
    assert score(turned, turned_pose, 1.75) == pytest.approx(by_hand(0.3) * SQUASH, rel=1e-6)
    # Two beams: the sum of their logs, squashed.
    both = score(room_model, pose, [2.05, 1.75], [0.0, 0.0])
    assert both == pytest.approx((by_hand(0.0) + by_hand(0.3)) * SQUASH, rel=1e-6)


def test_beam_ends_off_the_map_or_far_from_walls_get_the_max_distance_value(room_model):
    far = by_hand(2.0) * SQUASH
    assert room_model.log_off_map == pytest.approx(by_hand(2.0), rel=1e-6)
    assert score(room_model, [0.0, 0.05, 0.0], 5.0) == pytest.approx(far, rel=1e-6)  # past the east wall, x = 5 m
    assert score(room_model, [0.0, 0.05, 0.0], 9.9, [2.5]) == pytest.approx(far, rel=1e-6)
    # In a 6 m room the centre is 3 m from every wall: clipped at likelihood_max_distance, 2 m.
    big = LikelihoodFieldModel(box_room(6.0, resolution=0.1))
    assert score(big, [-1.0, 0.05, 0.0], 1.05) == pytest.approx(far, rel=1e-6)
    assert big.obstacle_distance.max() == pytest.approx(2.0)


def test_the_field_is_the_distance_to_the_nearest_blocked_cell_centre_inside_the_map():
    """A small random map whose free cells reach the edge: brute-force distances, no wall around the map."""
    rng = np.random.default_rng(5)
    occupied = rng.random((7, 9)) < 0.15
    occupied[3, 4] = True
    grid = OccupancyGrid(occupied, np.ones_like(occupied), 0.25, [1.0, -2.0, 0.0], name="speckles")
    model = LikelihoodFieldModel(grid, likelihood_max_distance=1.2)
    rows, cols = np.nonzero(occupied)
    all_rows, all_cols = np.indices(occupied.shape)
    nearest = np.hypot(all_rows[..., None] - rows, all_cols[..., None] - cols).min(axis=-1) * 0.25
    np.testing.assert_allclose(model.obstacle_distance, np.minimum(nearest, 1.2), rtol=1e-6)
    assert model.log_field.dtype == np.float32 and model.log_field.shape == (7, 9)
    expected = [[by_hand(d) for d in row] for row in np.minimum(nearest, 1.2)]
    np.testing.assert_allclose(model.log_field, expected, rtol=1e-6)


def test_max_range_and_invalid_beams_contribute_nothing(room_model):
    pose = np.array([[0.0, 0.05, 0.0], [0.3, -0.4, 1.0]])
    angles = np.linspace(-1.0, 1.0, 8)
    good = np.array([2.05, 1.8, 2.2, 1.75, 2.0, 2.1, 2.3, 1.9])
    bad = good.copy()
    bad[[1, 2, 4, 5, 6]] = [np.nan, 10.0, np.inf, -1.0, 12.0]  # NaN, max range, infinite, negative, beyond
    kept = [0, 3, 7]
    np.testing.assert_array_equal(
        room_model.log_likelihood(pose, bad, angles), room_model.log_likelihood(pose, good[kept], angles[kept])
    )
    assert room_model.scored_beams(bad).tolist() == [True, False, False, True, False, False, False, True]
    # A range under range_min is invalid; every beam invalid tells nothing: log-likelihood 0 for every particle.
    short = LikelihoodFieldModel(room_model.grid, range_min=0.5)
    assert short.scored_beams(np.array([0.3, 0.5, 9.99])).tolist() == [False, True, True]
    np.testing.assert_array_equal(room_model.log_likelihood(pose, np.full(3, np.nan), np.zeros(3)), [0.0, 0.0])
    with pytest.raises(ValueError, match="observation has shape"):
        room_model.log_likelihood(pose, np.ones(3), np.zeros(2))


def test_the_lidar_offset_scores_the_pose_ahead_of_the_particle(room_model):
    offset = LikelihoodFieldModel(room_model.grid, lidar_offset_x=0.275)
    particles = np.array([[0.3, -0.2, 0.7], [-1.0, 1.0, -2.0], [0.1, 0.1, 3.0]])
    angles = np.linspace(-2.3, 2.3, 25)
    observation = range_method(room_model.grid, "exact").ranges([0.5, 0.0, 0.2], angles)[0]
    np.testing.assert_allclose(
        offset.log_likelihood(particles, observation, angles),
        room_model.log_likelihood(compose(particles, [0.275, 0.0, 0.0]), observation, angles),
        rtol=1e-12,
    )
    np.testing.assert_allclose(offset.lidar_poses(particles), compose(particles, [0.275, 0.0, 0.0]), atol=1e-12)


def test_lidar_scale_converts_measured_ranges_to_map_metres(room_model):
    """With 2 lidar metres per map metre the east wall's cell centre, 2.05 map metres ahead, reads 4.1 m."""
    scaled = LikelihoodFieldModel(room_model.grid, lidar_scale_to_map_scale=2.0)
    assert score(scaled, [0.0, 0.05, 0.0], 4.1) == pytest.approx(by_hand(0.0) * SQUASH, rel=1e-6)


def test_the_true_pose_scores_best_on_stata(stata_map):
    model = LikelihoodFieldModel(stata_map)
    truth = np.array([[0.0, 0.0, 0.0]])
    near = truth + np.array([[0.3, 0.0, 0.0], [0.0, 0.3, 0.0], [0.0, 0.0, 0.15]])
    observation = range_method(stata_map, "exact").ranges(truth, model.beam_angles)[0]
    scores = model.log_likelihood(np.vstack([truth, near]), observation)
    assert np.all(scores[0] > scores[1:])


def test_settings_choose_the_model_and_bad_ones_are_named():
    grid = box_room(2.0)
    assert tuple(SENSOR_MODELS) == SENSOR_MODEL_NAMES
    assert FilterConfig.setting_fields()["sensor_model"].metadata["choices"] == SENSOR_MODEL_NAMES
    config = FilterConfig.from_mapping({"sensor_model": "likelihood_field", "likelihood_sigma_hit": 0.1})
    model = sensor_model_from_config(grid, config.sensor)
    assert type(model) is LikelihoodFieldModel and model.config.likelihood_sigma_hit == 0.1
    assert type(sensor_model_from_config(grid, SensorConfig(range_method="exact"))) is SensorModel
    # nav2 amcl's defaults (nav2_amcl's AmclNode: z_hit, z_rand, sigma_hit, laser_likelihood_max_dist).
    defaults = SensorConfig()
    assert defaults.sensor_model == "beam"
    assert (defaults.likelihood_z_hit, defaults.likelihood_z_rand) == (0.5, 0.5)
    assert (defaults.likelihood_sigma_hit, defaults.likelihood_max_distance) == (0.2, 2.0)
    with pytest.raises(ValueError, match="sensor_model"):
        SensorConfig(sensor_model="beams")
    with pytest.raises(ValueError, match="likelihood_sigma_hit"):
        LikelihoodFieldModel(grid, likelihood_sigma_hit=0.0)
    with pytest.raises(ValueError, match="likelihood_max_distance"):
        LikelihoodFieldModel(grid, likelihood_max_distance=-1.0)
    with pytest.raises(ValueError, match="likelihood_z_hit, likelihood_z_rand"):
        SensorConfig(likelihood_z_hit=0.0, likelihood_z_rand=0.0)


def cluttered_room(resolution=0.05):
    """A 7 m x 5 m room with a pillar, a wall stub and a cut corner: no symmetry to confuse the filter."""
    nx, ny = round(7.0 / resolution), round(5.0 / resolution)
    occupied = np.zeros((ny, nx), dtype=bool)
    occupied[[0, -1], :] = True
    occupied[:, [0, -1]] = True

    def cells(metres):
        return round(metres / resolution)

    occupied[cells(3.5) :, cells(5.5) :] = True  # the cut corner
    occupied[cells(1.0) : cells(1.5), cells(2.0) : cells(2.4)] = True  # the pillar
    occupied[cells(2.5) :, cells(4.0) : cells(4.1)] = True  # a stub down from the north wall
    return OccupancyGrid(occupied, np.ones_like(occupied), resolution, [0.0, 0.0, 0.0], name="cluttered_room")


def test_a_filter_with_the_likelihood_field_localises_from_noisy_scans():
    """Three metres of driving past the pillar and the stub, started 0.3 m and 0.1 rad off: tracked to 5 cm."""
    grid = cluttered_room()
    truth = [np.array([1.0, 2.5, 0.0])]
    for step in range(60):
        truth.append(compose(truth[-1], [0.05, 0.0, 0.02 if step < 30 else -0.03]))
    truth = np.array(truth)
    assert grid.is_free(truth[:, :2]).all()
    angles = np.linspace(-np.radians(135), np.radians(135), 541)
    exact = range_method(grid, "exact")
    rng = np.random.default_rng(100)
    settings = {"sensor_model": "likelihood_field", "num_particles": 300, "seed": 0, "motion_noise": (0.1, 0.1, 0.1)}
    config = FilterConfig.from_mapping(settings)
    pf = ParticleFilter(grid, config=config)
    assert isinstance(pf.sensor_model, LikelihoodFieldModel)
    pf.initialize(truth[0] + [0.25, -0.2, 0.1], std=(0.3, 0.3, 0.15))
    errors = []
    for previous, pose in itertools.pairwise(truth):
        pf.predict(relative(previous, pose) * (1 + rng.normal(0.0, 0.05, 3)))
        scan = exact.ranges(pose, angles)[0] + rng.normal(0.0, 0.02, angles.size)
        estimate = pf.update(scan, angles)
        errors.append([math.hypot(*(estimate[:2] - pose[:2])), abs(wrap_angle(estimate[2] - pose[2]))])
    position, heading = np.array(errors[-20:]).T
    assert position.max() < 0.05 and heading.max() < 0.02


def test_only_the_surface_of_a_thick_wall_is_an_obstacle():
    grid = box_room(10.0, wall_cells=4)  # walls 4 cells (0.2 m) thick around the free [-5, 5] m square
    distances = obstacle_distances(grid, 2.0)
    row = grid.height // 2
    # From the outer edge inwards along the middle row: 3, 2, 1 cells to the inner face's cells, then 0.
    np.testing.assert_allclose(distances[row, :5], [0.15, 0.1, 0.05, 0.0, 0.05], atol=1e-9)
