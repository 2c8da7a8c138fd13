"""The rival poses the filter's watch keeps, and the cumulative sum test on their lead."""

from __future__ import annotations

import numpy as np
import pytest

from localization.rival_poses import KEPT_RIVALS, RivalPoses


def test_keeps_the_best_far_candidates_in_order_and_returns_the_best_score():
    # 30 candidates on a line 0.1 m apart, scored by their index: the 11 within 1 m of the estimate are not rivals.
    candidates = np.column_stack([np.arange(30) * 0.1, np.zeros(30), np.zeros(30)])
    scores = np.arange(30.0)
    scores[5] = 100.0  # the best score of all, but next to the estimate
    rivals = RivalPoses()
    assert rivals.keep(candidates, scores, np.zeros(3), min_distance_m=1.0) == 29.0
    assert rivals.poses.shape == (KEPT_RIVALS - 1, 3)  # 19 candidates lie beyond 1 m (1.1 to 2.9 m)
    np.testing.assert_allclose(rivals.poses[:, 0], np.arange(29, 10, -1) * 0.1)


def test_keeps_at_most_kept_rivals():
    rng = np.random.default_rng(0)
    candidates = np.column_stack([rng.uniform(5, 10, (100, 2)), np.zeros(100)])
    scores = rng.normal(size=100)
    rivals = RivalPoses()
    best = rivals.keep(candidates, scores, np.zeros(3), min_distance_m=1.0)
    assert best == scores.max() and rivals.poses.shape == (KEPT_RIVALS, 3)
    np.testing.assert_array_equal(rivals.poses, candidates[np.argsort(scores)[::-1][:KEPT_RIVALS]])


def test_no_candidate_far_enough_is_no_rival():
    rivals = RivalPoses()
    assert rivals.keep(np.zeros((3, 3)), np.ones(3), np.zeros(3), min_distance_m=1.0) == -np.inf
    assert rivals.poses.shape == (0, 3)


def test_the_evidence_is_a_cumulative_sum_that_never_falls_below_zero():
    rivals = RivalPoses()
    # Leads 0.3, 0.3, -1, 0.5, 0.5, 0.5 less a drift of 0.1: 0.2, 0.4, 0 (not -0.7), 0.4, 0.8, 1.2.
    verdicts = [rivals.weigh_evidence(lead, drift=0.1, threshold=0.9) for lead in (0.3, 0.3, -1.0, 0.5, 0.5)]
    assert rivals.evidence == pytest.approx(0.8) and not any(verdicts)
    assert rivals.weigh_evidence(0.5, drift=0.1, threshold=0.9) and rivals.evidence == pytest.approx(1.2)
    assert not rivals.weigh_evidence(-np.inf, drift=0.1, threshold=0.9) and rivals.evidence == 0.0  # no rival
    rivals.keep(np.full((1, 3), 5.0), np.zeros(1), np.zeros(3), 1.0)
    rivals.weigh_evidence(2.0, drift=0.1, threshold=0.9)
    rivals.clear()
    assert rivals.evidence == 0.0 and rivals.poses.shape == (0, 3)
