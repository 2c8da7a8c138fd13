"""The beam sensor model: the lab's table, scoring, invalid beams, beam selection and the fused lookup path."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import box_room

from localization.geometry import compose
from localization.sensor_model import SensorModel, _log_likelihood_ranges


@pytest.fixture(scope="module")
def room_model():
    return SensorModel(box_room(6.0), range_method="exact")


def test_table_matches_the_lab_formulas_by_hand(room_model):
    table = room_model.sensor_model_table
    assert table.shape == (201, 201)
    np.testing.assert_allclose(table.sum(axis=0), 1.0, atol=1e-12)
    # Column d = 20 before normalising sums to alpha_hit + alpha_short (21 / 20) + alpha_max + alpha_rand 201 / 200,
    # since sum_{z=0}^{d} 2/d (1 - z/d) = (d + 1) / d.
    column_sum_20 = 0.74 + 0.07 * 21 / 20 + 0.07 + 0.12 * 201 / 200
    # Far above d only p_rand is left.
    assert table[150, 20] == pytest.approx(0.12 / 200 / column_sum_20, rel=1e-12)
    # At z = z_max p_max adds alpha_max.
    assert table[200, 20] == pytest.approx((0.07 + 0.12 / 200) / column_sum_20, rel=1e-12)
    # At z = d = 100: p_short is 0 there, p_hit is 1 / sum_k exp(-k^2 / 128) = 1 / (8 sqrt(2 pi)) to 1e-12.
    column_sum_100 = 0.74 + 0.07 * 101 / 100 + 0.07 + 0.12 * 201 / 200
    p_hit_peak = 1 / (8 * np.sqrt(2 * np.pi))
    assert table[100, 100] == pytest.approx((0.74 * p_hit_peak + 0.12 / 200) / column_sum_100, rel=1e-9)
    # d = 0 has no short returns: the column is the hit Gaussian's upper half, p_max and p_rand.
    assert table[5, 0] > table[6, 0] > table[7, 0]


def test_evaluate_is_the_squashed_product_of_table_entries(room_model):
    grid = room_model.grid
    particles = np.array([[0.0, 0.0, 0.0], [1.0, -0.5, 0.4]])
    expected_px = np.rint(room_model.range_method.ranges(particles, room_model.beam_angles) / grid.resolution)
    observation = room_model.range_method.ranges(particles[:1], room_model.beam_angles)[0] + 0.12
    z_px = np.rint(observation / grid.resolution).astype(int)
    table = room_model.sensor_model_table
    by_hand = [np.prod(table[z_px, d.astype(int)]) ** (1 / 2.2) for d in expected_px]
    np.testing.assert_allclose(room_model.evaluate(particles, observation), by_hand, rtol=1e-5)
    assert by_hand[0] > by_hand[1] > 0


def test_invalid_ranges_become_max_returns_or_are_dropped():
    grid = box_room(6.0)
    as_max = SensorModel(grid, range_method="exact", num_beams_per_particle=5)
    dropping = SensorModel(grid, range_method="exact", num_beams_per_particle=5, invalid_ranges="drop")
    particles = np.array([[0.0, 0.0, 0.0], [0.5, 0.5, 1.0]])
    good = as_max.range_method.ranges(particles[:1], as_max.beam_angles)[0]
    bad = good.copy()
    bad[[1, 3]] = [np.nan, -1.0]
    beyond = good.copy()
    beyond[[1, 3]] = 1e6  # clipped to z_max: what a max-range return reads as
    np.testing.assert_array_equal(as_max.log_likelihood(particles, bad), as_max.log_likelihood(particles, beyond))
    kept = [0, 2, 4]
    np.testing.assert_allclose(
        dropping.log_likelihood(particles, bad),
        as_max.log_likelihood(particles, good[kept], as_max.beam_angles[kept]),
        rtol=1e-12,
    )
    everything_bad = np.full(5, np.inf)
    assert np.all(np.isfinite(dropping.log_likelihood(particles, everything_bad)))
    below_min = SensorModel(grid, range_method="exact", num_beams_per_particle=5, range_min=0.5)
    short = good.copy()
    short[2] = 0.3
    assert below_min.measured_pixels(short)[2] == 200


def test_a_thousand_beams_do_not_underflow(room_model):
    model = SensorModel(room_model.grid, range_method="exact", num_beams_per_particle=1000)
    particles = np.array([[0.0, 0.0, 0.0], [2.0, 2.0, 3.0]])
    observation = model.range_method.ranges(particles[:1], model.beam_angles)[0]
    log_likelihood = model.log_likelihood(particles, observation)
    assert np.all(np.isfinite(log_likelihood)) and log_likelihood[0] > log_likelihood[1]
    assert log_likelihood[1] < -745  # below exp's range: a product of probabilities would have underflowed


def test_lidar_offset_scores_the_pose_ahead_of_the_particle(room_model):
    grid = room_model.grid
    offset = SensorModel(grid, range_method="exact", lidar_offset_x=0.275)
    particles = np.array([[0.3, -0.2, 0.7], [-1.0, 1.0, -2.0]])
    observation = room_model.range_method.ranges([0.5, 0.0, 0.0], room_model.beam_angles)[0]
    lidar_poses = compose(particles, [0.275, 0.0, 0.0])
    np.testing.assert_allclose(
        offset.log_likelihood(particles, observation), room_model.log_likelihood(lidar_poses, observation), rtol=1e-12
    )


def test_select_beams_spreads_evenly_over_the_field_of_view(room_model):
    scan_angles = np.linspace(-np.radians(135), np.radians(135), 1081)
    beams = room_model.select_beams(scan_angles)
    assert beams.shape == (100,)
    # 4.71 rad of a 4.712 rad scan: the ends are 1.2 mrad in, under half a beam spacing (2.2 mrad).
    assert beams[0] == 0 and beams[-1] == 1080
    picked = scan_angles[beams]
    np.testing.assert_allclose(picked, np.linspace(-2.355, 2.355, 100), atol=np.radians(0.25) / 2 + 1e-12)
    narrow = room_model.select_beams(np.linspace(-1.0, 1.0, 201))  # a scan narrower than the field of view
    assert narrow[0] == 0 and narrow[-1] == 200


def test_lidar_scale_changes_the_pixel_size():
    grid = box_room(6.0)
    assert SensorModel(grid, range_method="exact", lidar_scale_to_map_scale=2.0).max_range == pytest.approx(
        200 * 0.05 * 2
    )


def test_fused_lookup_scoring_equals_scoring_the_lookup_ranges(stata_map):
    model = SensorModel(stata_map, range_method="lookup")
    rng = np.random.default_rng(3)
    particles = stata_map.sample_free_poses(2000, rng)
    observation = model.range_method.ranges([0.0, 0.0, 0.0], model.beam_angles)[0]
    ranges = model.range_method.ranges(particles, model.beam_angles)
    generic = np.empty(len(particles))
    _log_likelihood_ranges(ranges, model.measured_pixels(observation), model._log_table, 1 / model.pixel_m, generic)
    np.testing.assert_array_equal(model.log_likelihood(particles, observation), generic * model.squash_exponent)


def test_every_range_method_prefers_the_true_pose_on_stata(stata_map):
    truth = np.array([[0.0, 0.0, 0.0]])
    near = truth + np.array([[0.3, 0.0, 0.0], [0.0, 0.0, 0.15]])
    candidates = np.vstack([truth, near])
    for name in ("exact", "ray_marching", "lookup"):
        model = SensorModel(stata_map, range_method=name)
        observation = model.range_method.ranges(truth, model.beam_angles)[0]
        scores = model.log_likelihood(candidates, observation)
        assert scores[0] > scores[1] and scores[0] > scores[2], name


def test_bad_settings_are_named():
    grid = box_room(2.0)
    with pytest.raises(ValueError, match="invalid_ranges"):
        SensorModel(grid, invalid_ranges="ignore")
    with pytest.raises(ValueError, match="sigma_hit"):
        SensorModel(grid, sigma_hit=0)
    with pytest.raises(ValueError, match="alpha_hit"):
        SensorModel(grid, alpha_hit=-0.1)
    with pytest.raises(ValueError, match="observation has shape"):
        SensorModel(grid, range_method="exact").log_likelihood(np.zeros((1, 3)), np.ones(3))
