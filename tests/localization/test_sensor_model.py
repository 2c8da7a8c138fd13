"""The beam sensor model: the lab's table, scoring, invalid beams, beam selection and the fused lookup path."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import box_room

from localization.geometry import compose
from localization.map import OccupancyGrid
from localization.sensor_model import (
    MAX_TABLE_WIDTH,
    TABLE_PIXEL_M,
    SensorConfig,
    SensorModel,
    _log_likelihood_ranges,
    table_width_for,
)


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
    huge = good.copy()
    huge[[1, 3]] = [1e30, np.finfo(float).max]  # past an int64's reach in table pixels: capped before rounding
    np.testing.assert_array_equal(as_max.measured_pixels(huge), as_max.measured_pixels(beyond))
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


def test_select_beams_scores_each_beam_once_when_asked_for_more_than_the_scan_has():
    model = SensorModel(box_room(6.0), num_beams_per_particle=300, range_method="exact")
    beams = model.select_beams(np.radians(np.linspace(-180.0, 180.0, 145)))  # 2.5 degree steps
    np.testing.assert_array_equal(beams, np.arange(18, 127))  # -135 to 135 degrees: the 4.71 rad field of view


@pytest.mark.parametrize("method", ["exact", "lookup"])
def test_the_labs_case_scores_bit_for_bit_as_the_lab_did(method, tmp_path, monkeypatch):
    """10 m on a 0.05 m map at scale 1: the lab's pixel (resolution * lidar_scale_to_map_scale), cast and scored."""
    monkeypatch.setenv("LOCALIZATION_CACHE_DIR", str(tmp_path))
    grid = box_room(6.0)
    model = SensorModel(grid, range_method=method, scan_theta_discretization=90)
    lab_pixel = grid.resolution * 1.0
    assert (model.pixel_m, model.map_pixel_m, model.max_range) == (lab_pixel, lab_pixel, 200 * lab_pixel)
    assert model.range_method.max_range == 10.0
    far = SensorModel(grid, range_method="exact", max_range=80.0)
    np.testing.assert_array_equal(model.sensor_model_table, far.sensor_model_table)  # pixels, whatever the range
    particles = np.array([[0.0, 0.0, 0.0], [1.0, -0.5, 0.4], [-2.2, 1.7, 2.9]])
    observation = model.range_method.ranges(particles[:1], model.beam_angles)[0] + 0.07
    observation[[3, 50, 97]] = [np.nan, 12.5, 9.99]  # an invalid beam, a return beyond the range, one just short
    expected = model.range_method.ranges(particles, model.beam_angles)
    log_table = model._log_table
    by_hand = []
    for ranges in expected:
        total = 0.0  # summed in beam order, as the kernels do
        for z, d in zip(observation, ranges, strict=True):
            z_px = 200 if np.isnan(z) else min(int(np.floor(z / lab_pixel + 0.5)), 200)
            total += float(log_table[z_px, min(int(d * (1.0 / lab_pixel) + 0.5), 200)])
        by_hand.append(total * (1 / 2.2))
    assert model.log_likelihood(particles, observation).tolist() == by_hand


def test_an_80_m_lidar_scores_a_40_m_return_as_a_hit_not_a_max_range_return():
    """A corridor 50 m long with a wall 40 m ahead: the SICK-like range sees it, the 10 m default does not."""
    occupied = np.zeros((20, 520), dtype=bool)
    occupied[[0, -1], :] = True
    occupied[:, [0, 410]] = True  # the far wall's face is 40.0 m ahead of x = 1.0 m
    grid = OccupancyGrid(occupied, np.ones_like(occupied), 0.1, [0.0, 0.0, 0.0], name="corridor")
    pose = np.array([[1.0, 1.0, 0.0]])
    sick = SensorModel(grid, range_method="exact", max_range=80.0, num_beams_per_particle=1)
    lab = SensorModel(grid, range_method="exact", num_beams_per_particle=1)
    assert sick.pixel_m == pytest.approx(0.4)
    wall = sick.range_method.ranges(pose, [0.0])[0, 0]
    assert 40.0 <= wall <= 40.1  # the exact method's convention: up to one cell past the face
    assert lab.range_method.ranges(pose, [0.0])[0, 0] == 10.0  # rays are cast no farther than max_range
    assert sick.measured_pixels(np.array([40.0, 79.9, 80.0, 300.0])).tolist() == [100, 200, 200, 200]
    assert lab.measured_pixels(np.array([40.0])).tolist() == [200]
    reading, beam = np.array([40.0]), np.array([0.0])
    hit = sick.log_likelihood(pose, reading, beam)[0]
    assert hit == float(sick._log_table[100, 100]) * sick.squash_exponent  # z = d = 100 px: the Gaussian's peak
    # A hit tells poses apart: 4 m nearer the wall the reading is 10 px, 1.25 sigma_hit, off the expected range.
    nearer = pose + np.array([4.0, 0.0, 0.0])
    assert hit - sick.log_likelihood(nearer, reading, beam)[0] > 0.3
    # A max-range return does not: both walls are beyond the 10 m lidar, whose poses score alike.
    assert lab.log_likelihood(pose, reading, beam)[0] == lab.log_likelihood(nearer, reading, beam)[0]


@pytest.mark.parametrize(("max_range", "width"), [(10.0, 201), (30.0, 601), (81.83, 1638), (0.02, 3), (1e4, 4001)])
def test_a_zero_table_width_keeps_the_labs_pixel(max_range, width):
    assert table_width_for(SensorConfig(max_range=max_range, table_width=0)) == width
    if 3 < width < MAX_TABLE_WIDTH:  # 0.05 m to the rounding of the range
        assert max_range / (width - 1) == pytest.approx(TABLE_PIXEL_M, rel=1e-3)


def test_the_kept_pixel_is_the_labs_table_at_10_m_and_keeps_the_metres_at_80_m():
    lab_map = box_room(6.0)
    lab = SensorModel(lab_map, range_method="exact")
    auto = SensorModel(lab_map, range_method="exact", table_width=0)
    assert auto.table_width == 201
    np.testing.assert_array_equal(auto.sensor_model_table, lab.sensor_model_table)
    sick = SensorModel(lab_map, range_method="exact", table_width=0, max_range=80.0, sigma_hit=2.0)
    assert (sick.table_width, sick.pixel_m) == (1601, 0.05)  # sigma_hit 2 px is 0.1 m, not 0.8 m
    with pytest.raises(ValueError, match=r"table_width: expected 0 .* or at least 2, got 1"):
        SensorConfig(table_width=1)


def test_lidar_scale_converts_ray_cast_ranges_to_lidar_metres():
    """With 2 lidar metres per map metre a wall 2 map metres away reads 4 m: that reading scores as a hit."""
    grid = box_room(10.0)
    model = SensorModel(grid, range_method="exact", lidar_scale_to_map_scale=2.0, num_beams_per_particle=1)
    assert (model.max_range, model.pixel_m, model.map_pixel_m) == (10.0, 0.05, 0.025)
    assert model.range_method.max_range == 5.0  # map metres: the lidar's 10 m
    pose = np.array([[3.0, 0.0, 0.0]])  # 2 m from the east wall's face
    scores = {z: model.log_likelihood(pose, np.array([z]), np.array([0.0]))[0] for z in (2.0, 4.0, 4.1)}
    assert scores[4.0] > scores[4.1] > scores[2.0]


def test_fused_lookup_scoring_equals_scoring_the_lookup_ranges(stata_map):
    model = SensorModel(stata_map, range_method="lookup")
    rng = np.random.default_rng(3)
    particles = stata_map.sample_free_poses(2000, rng)
    observation = model.range_method.ranges([0.0, 0.0, 0.0], model.beam_angles)[0]
    ranges = model.range_method.ranges(particles, model.beam_angles)
    generic = np.empty(len(particles))
    _log_likelihood_ranges(ranges, model.measured_pixels(observation), model._log_table, 1 / model.pixel_m, generic)
    np.testing.assert_array_equal(model.log_likelihood(particles, observation), generic * model.squash_exponent)


@pytest.mark.parametrize(("max_memory_mb", "layout"), [(100.0, "cells"), (1.0, "lanes")])
def test_fused_scoring_equals_scoring_the_lookup_ranges_in_either_layout(max_memory_mb, layout, tmp_path, monkeypatch):
    monkeypatch.setenv("LOCALIZATION_CACHE_DIR", str(tmp_path))
    grid = box_room(6.0, origin_yaw=0.3)
    model = SensorModel(grid, range_method="lookup", scan_theta_discretization=90, lookup_max_memory=max_memory_mb)
    assert model.range_method.table.kind == layout
    particles = np.vstack([grid.sample_free_poses(500, np.random.default_rng(4)), [[9.0, 9.0, 0.0]]])  # one off
    observation = model.range_method.ranges([0.5, 0.2, 1.0], model.beam_angles)[0]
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
