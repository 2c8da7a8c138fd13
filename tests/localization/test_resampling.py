"""Resamplers: equivalence with a loop reference, count bounds, multinomial statistics, zero weights, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from localization.resampling import RESAMPLERS, effective_sample_size, multinomial, stratified, systematic


def systematic_loop(weights, rng, count):
    """Reference systematic resampling, one particle at a time (after filterpy's ``systematic_resample``)."""
    weights = np.asarray(weights, dtype=float)
    cumulative = np.cumsum(weights / weights.sum())
    cumulative[-1] = 1.0
    offset = rng.random()
    indices = []
    j = 0
    for k in range(count):
        position = (offset + k) / count
        while position >= cumulative[j]:
            j += 1
        indices.append(j)
    return np.array(indices)


def random_weights(rng, n, zero_fraction=0.2):
    weights = rng.random(n) ** 3
    weights[rng.random(n) < zero_fraction] = 0.0
    return weights


@pytest.mark.parametrize("seed", range(10))
@pytest.mark.parametrize(("n", "count"), [(1000, None), (200, 200), (50, 333), (7, 3)])
def test_systematic_equals_the_loop_reference(seed, n, count):
    weights = random_weights(np.random.default_rng(100 + seed), n)
    expected = systematic_loop(weights, np.random.default_rng(seed), n if count is None else count)
    np.testing.assert_array_equal(systematic(weights, np.random.default_rng(seed), count), expected)


@pytest.mark.parametrize("seed", range(20))
def test_systematic_draws_each_particle_floor_or_ceil_times(seed):
    rng = np.random.default_rng(seed)
    weights = random_weights(rng, 1000)
    expected = 1000 * weights / weights.sum()
    counts = np.bincount(systematic(weights, rng), minlength=1000)
    assert counts.sum() == 1000
    assert np.all((counts == np.floor(expected)) | (counts == np.ceil(expected)))


@pytest.mark.parametrize("seed", range(20))
def test_stratified_counts_within_one_of_floor_and_ceil(seed):
    rng = np.random.default_rng(seed)
    weights = random_weights(rng, 1000)
    expected = 1000 * weights / weights.sum()
    counts = np.bincount(stratified(weights, rng), minlength=1000)
    assert counts.sum() == 1000
    assert np.all(counts >= np.floor(expected) - 1) and np.all(counts <= np.ceil(expected) + 1)
    # Unlike systematic, its strata are independent: somewhere a count leaves [floor, ceil].
    assert np.any((counts < np.floor(expected)) | (counts > np.ceil(expected)))


def test_multinomial_counts_match_the_binomial_spread():
    weights = np.array([0.05, 0.1, 0.2, 0.3, 0.15, 0.2, 0.0])
    n = 1_000_000
    counts = np.bincount(multinomial(weights * 7.0, np.random.default_rng(3), n), minlength=7)
    sd = np.sqrt(n * weights * (1 - weights))
    assert np.all(np.abs(counts - n * weights) <= 4 * sd)
    assert counts[6] == 0
    # Not systematic in disguise: the deviations are of the binomial's size, not below one draw.
    assert np.max(np.abs(counts - n * weights)) > 1.0


@pytest.mark.parametrize("name", sorted(RESAMPLERS))
def test_zero_weight_particles_are_never_chosen(name):
    resample = RESAMPLERS[name]
    weights = np.zeros(40)
    weights[[3, 4, 17, 30]] = [0.1, 2.0, 0.5, 1e-3]  # leading, middle and trailing zeros
    for seed in range(5):
        indices = resample(weights, np.random.default_rng(seed), 10_000)
        assert set(np.unique(indices)) <= {3, 4, 17, 30}
        assert indices.dtype == np.int64 and indices.shape == (10_000,)
    # Ten weights of 0.1 sum to 0.9999999999999999 in floating point; the zeros after them stay out of reach.
    tenths = np.append(np.full(10, 0.1), np.zeros(5))
    assert np.max(resample(tenths, np.random.default_rng(0), 100_000)) <= 9


class _ConstantGenerator:
    """A stand-in generator whose every uniform is ``value``, to hit the edges of ``[0, 1)`` exactly."""

    def __init__(self, value):
        self.value = value

    def random(self, size=None):
        return self.value if size is None else np.full(size, self.value)


@pytest.mark.parametrize("name", sorted(RESAMPLERS))
def test_positions_rounding_up_to_one_never_index_past_the_last_weight(name):
    almost_one = np.nextafter(1.0, 0.0)
    assert (almost_one + 2) / 3 == 1.0  # the last systematic / stratified position rounds to exactly 1.0
    indices = RESAMPLERS[name]([0.5, 0.5, 0.0], _ConstantGenerator(almost_one), 3)
    assert indices.tolist() == ([1, 1, 1] if name == "multinomial" else [0, 1, 1])


@pytest.mark.parametrize("name", sorted(RESAMPLERS))
def test_a_position_on_a_slice_boundary_belongs_to_the_particle_above(name):
    # Positions 0 and 0.5 exactly: the empty slice of the zero-weight particle 0 and the boundary between 1 and 2.
    indices = RESAMPLERS[name]([0.0, 0.5, 0.5], _ConstantGenerator(0.0), 2)
    assert indices.tolist() == ([1, 1] if name == "multinomial" else [1, 2])


@pytest.mark.parametrize("name", sorted(RESAMPLERS))
@pytest.mark.parametrize(
    ("weights", "message"),
    [
        ([0.0, 0.0, 0.0], "sum to zero"),
        ([0.5, np.nan, 0.5], "NaN or inf"),
        ([0.5, np.inf, 0.5], "NaN or inf"),
        ([0.5, -0.1, 0.5], "non-negative"),
        ([], "non-empty"),
        ([[0.5, 0.5]], "1-D"),
    ],
)
def test_bad_weights_raise_a_clear_error(name, weights, message):
    with pytest.raises(ValueError, match=message):
        RESAMPLERS[name](weights, np.random.default_rng(0))


@pytest.mark.parametrize("name", sorted(RESAMPLERS))
def test_count_defaults_to_the_number_of_weights_and_is_checked(name):
    resample = RESAMPLERS[name]
    weights = np.array([1.0, 3.0, 0.0, 2.0])
    assert resample(weights, np.random.default_rng(0)).shape == (4,)
    assert resample(weights, np.random.default_rng(0), 0).shape == (0,)
    for bad in (-1, 2.5, True):
        with pytest.raises(ValueError, match="count"):
            resample(weights, np.random.default_rng(0), bad)
    # Unnormalised and huge weights resample the same as normalised ones.
    a = resample(weights, np.random.default_rng(8), 50)
    np.testing.assert_array_equal(resample(weights / 6.0, np.random.default_rng(8), 50), a)
    np.testing.assert_array_equal(resample(weights * 1e307, np.random.default_rng(8), 50), a)


@pytest.mark.parametrize("name", sorted(RESAMPLERS))
def test_same_seed_same_indices(name):
    weights = random_weights(np.random.default_rng(1), 500)
    a = RESAMPLERS[name](weights, np.random.default_rng(4))
    np.testing.assert_array_equal(a, RESAMPLERS[name](weights, np.random.default_rng(4)))
    assert not np.array_equal(a, RESAMPLERS[name](weights, np.random.default_rng(5)))


def test_resamplers_registry():
    assert RESAMPLERS == {"systematic": systematic, "stratified": stratified, "multinomial": multinomial}


def test_effective_sample_size():
    assert effective_sample_size(np.ones(200)) == pytest.approx(200.0)
    assert effective_sample_size(np.eye(1, 200, 17)[0]) == pytest.approx(1.0)
    assert effective_sample_size([3.0, 3.0, 0.0, 0.0]) == pytest.approx(2.0)
    # w = [0.5, 0.25, 0.25]: 1 / (0.25 + 0.0625 + 0.0625)
    assert effective_sample_size([2.0, 1.0, 1.0]) == pytest.approx(1 / 0.375)
    assert effective_sample_size(np.full(10, 1e300)) == pytest.approx(10.0)
    with pytest.raises(ValueError, match="sum to zero"):
        effective_sample_size(np.zeros(3))
