"""KLD sampling: the bound of Fox (2003) and the count it keeps of a sequence of draws."""

from __future__ import annotations

import math

import numpy as np
import pytest

from localization.kld_sampling import KldConfig, kld_bound, kld_sample_count, kld_systematic_resample
from localization.resampling import systematic


def test_the_bound_matches_a_hand_computation():
    # k = 2: a = 2/9; (1 - a + sqrt(a) * 0.99)^3 / (2 * 0.05) = 1.244460^3 * 10 = 19.273
    assert kld_bound(2, 0.05, 0.99) == pytest.approx(10 * (1 - 2 / 9 + math.sqrt(2 / 9) * 0.99) ** 3)
    assert kld_bound(2, 0.05, 0.99) == pytest.approx(19.273, abs=1e-3)
    assert kld_bound(1, 0.05, 0.99) == 0.0
    # Many bins: about (k - 1) / (2 err) particles.
    assert kld_bound(1001, 0.05, 0.99) / (1000 / 0.1) == pytest.approx(1.0, abs=0.1)


def test_draws_in_one_bin_keep_min_particles_and_a_spread_keeps_up_to_max():
    config = KldConfig(min_particles=50, max_particles=3000)
    assert kld_sample_count(np.zeros((3000, 3)), config) == 50
    rng = np.random.default_rng(0)
    spread = np.column_stack([rng.uniform(0, 500, 3000), rng.uniform(0, 500, 3000), rng.uniform(-3, 3, 3000)])
    assert kld_sample_count(spread, config) == 3000
    assert kld_sample_count(spread[:700], config) == 700  # never more than were drawn


def test_the_count_is_the_first_that_meets_the_bound_of_its_own_bins():
    config = KldConfig(min_particles=10, max_particles=100000, kld_bin_xy=1.0)
    # Draw i falls in bin x = i % 100 (headings in one bin): after 100 draws every bin is occupied, and the bound
    # for 100 bins is about 1132 particles.
    draws = np.column_stack([np.arange(30000) % 100 + 0.5, np.full(30000, 0.5), np.zeros(30000)])
    n = kld_sample_count(draws, config)

    def bins(count):
        return min(count, 100)

    assert n == math.ceil(kld_bound(100, config.kld_err, config.kld_z))
    assert n >= kld_bound(bins(n), config.kld_err, config.kld_z)
    assert n - 1 < kld_bound(bins(n - 1), config.kld_err, config.kld_z)


def test_min_above_max_is_refused():
    with pytest.raises(ValueError, match="min_particles <= max_particles"):
        KldConfig(min_particles=600, max_particles=500)


def test_the_fused_draw_is_systematic_resampling_in_random_order_cut_by_the_bound():
    rng = np.random.default_rng(4)
    particles = np.column_stack([rng.normal(0, 3.0, 300), rng.normal(0, 3.0, 300), rng.uniform(-3, 3, 300)])
    weights = rng.random(300) ** 4
    # With min = max, every position is drawn: the same indices as systematic resampling with the same offset.
    full = KldConfig(min_particles=1000, max_particles=1000)
    drawn = kld_systematic_resample(weights, particles, np.random.default_rng(9), full)
    expected = systematic(weights, np.random.default_rng(9), 1000)
    np.testing.assert_array_equal(np.sort(drawn), expected)
    assert not np.array_equal(drawn, expected)  # in random order, not sorted
    # Cut by the bound: the count is kld_sample_count's on the same sequence of draws.
    config = KldConfig(min_particles=50, max_particles=1000)
    particles = particles / 10.0  # a tighter cloud, whose bins need fewer than 1000
    drawn = kld_systematic_resample(weights, particles, np.random.default_rng(9), full)
    kept = kld_systematic_resample(weights, particles, np.random.default_rng(9), config)
    assert 50 <= kept.size < 1000
    assert kept.size == kld_sample_count(particles[drawn], config)
    np.testing.assert_array_equal(kept, drawn[: kept.size])  # the same offset and order: a prefix of the full draw
