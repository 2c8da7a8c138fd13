"""The covariance published with a lost estimate: the filter's own when tracking, lifted to the floors when lost."""

from __future__ import annotations

import math

import numpy as np
import pytest

from localization.lost_covariance import (
    LOST_HEADING_STD_RAD,
    LOST_POSITION_STD_M,
    LOST_VARIANCES,
    published_covariance,
)

TIGHT = np.array([[0.01, 0.004, 0.001], [0.004, 0.02, -0.002], [0.001, -0.002, 0.003]])


def test_while_tracking_the_filters_covariance_is_published_as_it_is():
    assert np.array_equal(published_covariance(TIGHT, lost=False), TIGHT)


def test_while_lost_each_variance_is_at_least_the_floor_and_the_cross_terms_are_kept():
    inflated = published_covariance(TIGHT, lost=True)
    assert np.allclose(np.diag(inflated), [LOST_POSITION_STD_M**2, LOST_POSITION_STD_M**2, LOST_HEADING_STD_RAD**2])
    off_diagonal = ~np.eye(3, dtype=bool)
    assert np.array_equal(inflated[off_diagonal], TIGHT[off_diagonal])
    assert np.array_equal(inflated, inflated.T)
    assert np.all(np.linalg.eigvalsh(inflated) > 0)


def test_while_lost_a_variance_already_above_its_floor_is_kept():
    wide = np.diag([400.0, 0.01, 5.0])
    assert np.allclose(np.diag(published_covariance(wide, lost=True)), [400.0, LOST_POSITION_STD_M**2, 5.0])


def test_the_floors_are_the_lidars_reach_and_a_heading_uniform_over_the_circle():
    assert LOST_POSITION_STD_M == 10.0
    uniform_heading_variance = np.var(np.linspace(-math.pi, math.pi, 1_000_001))
    assert LOST_HEADING_STD_RAD**2 == pytest.approx(uniform_heading_variance, rel=1e-5)
    assert np.allclose(LOST_VARIANCES, [100.0, 100.0, math.pi**2 / 3])
    assert not LOST_VARIANCES.flags.writeable


def test_a_covariance_that_is_not_3_by_3_is_refused():
    with pytest.raises(ValueError, match="3 x 3"):
        published_covariance(np.eye(6), lost=True)
