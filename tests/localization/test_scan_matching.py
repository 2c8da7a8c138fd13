"""Point-to-line ICP between two scans: the motion of a lidar in a room drawn with exact segments, the blind direction
of a bare hallway in its information matrix, and no answer for two scans of different places."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import HALLWAY, RIBBED_WALL, ROOM, segment_scan

from localization.geometry import compose
from localization.scan_matching import MIN_MATCHES, best_match, match_scans, scan_points, turn_guess

ANGLES = np.linspace(-math.radians(135.0), math.radians(135.0), 271)
MAX_RANGE_M = 10.0


def ranges_in(segments, pose, noise_m=0.0, rng=None):
    """The matcher's input: :func:`segment_scan` ranges with the returns beyond ``MAX_RANGE_M`` as NaN."""
    return scan_points(segment_scan(segments, pose, ANGLES, noise_m, rng), 0.0, MAX_RANGE_M, 1.0)


@pytest.mark.parametrize("motion", [(0.3, 0.0, 0.0), (0.2, -0.05, 0.08), (-0.1, 0.1, -0.15)])
def test_the_motion_between_two_scans_of_a_room_is_recovered_from_the_odometry_guess(motion):
    start = np.array([0.5, -1.0, 0.3])
    older = ranges_in(ROOM, start)
    newer = ranges_in(ROOM, compose(start, np.array(motion)))
    match = match_scans(older, newer, ANGLES, np.zeros(3))
    assert match.converged
    # Exact geometry: only the corners keep it from being exact, where two neighbouring points on different walls
    # stand for a segment that is not there.
    np.testing.assert_allclose(match.motion, motion, atol=2e-3)
    assert match.rms_m < 1e-2
    assert match.matches > 0.8 * np.count_nonzero(np.isfinite(newer))


def test_with_lidar_noise_the_error_is_within_a_few_standard_errors():
    rng = np.random.default_rng(4)
    start = np.array([0.5, -1.0, 0.3])
    motion = np.array([0.25, 0.02, 0.05])
    errors = []
    for _ in range(20):
        older = ranges_in(ROOM, start, noise_m=0.01, rng=rng)
        newer = ranges_in(ROOM, compose(start, motion), noise_m=0.01, rng=rng)
        match = match_scans(older, newer, ANGLES, np.zeros(3))
        assert match.converged
        # 0.01 m of noise in each scan: each match's distance has a spread of about sqrt(2) * 0.01 m.
        assert match.rms_m == pytest.approx(math.sqrt(2) * 0.01, rel=0.35)
        errors.append(match.motion - motion)
    # The Gauss-Newton covariance (rms^2 H^-1) bounds the spread of the answers over independent noise.
    spread = np.std(errors, axis=0)
    predicted = np.sqrt(np.diag(np.linalg.inv(match.information))) * match.rms_m
    assert np.all(spread < 3 * predicted + 1e-3)


def test_a_bare_hallway_leaves_the_motion_along_it_at_the_guess_and_says_so():
    start = np.array([0.0, 0.0, 0.0])
    older = ranges_in(HALLWAY, start)
    newer = ranges_in(HALLWAY, compose(start, np.array([0.4, 0.1, 0.02])))
    guess = np.array([0.1, 0.0, 0.0])
    match = match_scans(older, newer, ANGLES, guess)
    assert match.converged
    # Sideways and the turn are fixed by the walls; along the hallway the damped steps keep the guess.
    assert match.motion[1] == pytest.approx(0.1, abs=2e-3)
    assert match.motion[2] == pytest.approx(0.02, abs=1e-3)
    assert match.motion[0] == pytest.approx(guess[0], abs=1e-3)
    eigenvalues, eigenvectors = np.linalg.eigh(match.information)
    assert eigenvalues[0] < 1e-6 * eigenvalues[-1]
    assert abs(eigenvectors[0, 0]) == pytest.approx(1.0, abs=1e-3)  # the blind direction is x, along the walls


PINNED = np.array([0.0, 0.0, 1.3])  # facing along the ribbed wall, 0.4 m from it
SPINNING_WHEELS_GUESS = np.array([0.24, 0.1, 0.27])  # what 0.1 s of odometry says, at 2.4 m/s and steering


def test_a_guess_far_off_settles_in_a_wrong_fit_and_standing_still_as_a_second_guess_finds_the_right_one():
    scan = ranges_in(RIBBED_WALL, PINNED)
    trapped = match_scans(scan, scan, ANGLES, SPINNING_WHEELS_GUESS)
    # The trap this guards against: a converged answer one rib pair along the wall, on 81 of the 112 returns.
    assert trapped.converged
    assert np.hypot(*trapped.motion[:2]) > 0.5
    match = best_match(scan, scan, ANGLES, [SPINNING_WHEELS_GUESS, np.zeros(3)])
    assert match.converged
    np.testing.assert_allclose(match.motion, np.zeros(3), atol=1e-3)
    assert match.matches > 0.9 * np.count_nonzero(np.isfinite(scan))


@pytest.mark.parametrize("motion", [SPINNING_WHEELS_GUESS, (0.6, 0.0, 0.0)])
def test_when_the_car_moved_as_the_odometry_says_its_guess_is_kept(motion):
    # 0.6 m along the ribs is two pitches: standing still fits as well there (one more match, at 0.2 mm), and the
    # first guess decides.
    motion = np.asarray(motion, dtype=float)
    older = ranges_in(RIBBED_WALL, PINNED)
    newer = ranges_in(RIBBED_WALL, compose(PINNED, motion))
    match = best_match(older, newer, ANGLES, [motion, np.zeros(3)])
    assert match.converged
    # Every rib is a corner, where two neighbouring points on different faces stand for a segment that is not there.
    np.testing.assert_allclose(match.motion, motion, atol=3e-3)


@pytest.mark.parametrize("motion", [(0.0, 0.0, 0.3), (0.1, -0.1, 0.35), (0.05, 0.0, -0.4)])
def test_the_turn_guess_reads_a_spin_off_the_range_profiles(motion):
    start = np.array([0.5, -1.0, 0.3])
    older = ranges_in(ROOM, start)
    newer = ranges_in(ROOM, compose(start, np.array(motion)))
    # A whole number of 1-degree bearing steps, and the translation's parallax costs about one more.
    assert turn_guess(older, newer, ANGLES, 0.6) == pytest.approx(motion[2], abs=2 * math.radians(1.0))


def test_a_spin_standing_still_cannot_reach_is_found_from_the_turn_guess():
    start = np.array([0.5, -1.0, 0.3])
    motion = np.array([0.05, -0.1, 0.5])  # knocked round by a collision, while the odometry says straight on
    older = ranges_in(ROOM, start)
    newer = ranges_in(ROOM, compose(start, motion))
    guesses = [np.array([0.25, 0.0, 0.0]), np.zeros(3)]
    assert not best_match(older, newer, ANGLES, guesses).converged
    guesses.append(np.array([0.0, 0.0, turn_guess(older, newer, ANGLES, 0.6)]))
    match = best_match(older, newer, ANGLES, guesses)
    assert match.converged
    np.testing.assert_allclose(match.motion, motion, atol=2e-3)


def test_the_turn_guess_is_no_turn_when_the_scans_share_too_few_returns():
    older = ranges_in(ROOM, np.array([0.5, -1.0, 0.3]))
    newer = ranges_in(ROOM, compose(np.array([0.5, -1.0, 0.3]), np.array([0.0, 0.0, 0.3])))
    newer[MIN_MATCHES - 1 :] = np.nan
    assert turn_guess(older, newer, ANGLES, 0.6) == 0.0
    assert turn_guess(older, older, np.zeros_like(ANGLES), 0.6) == 0.0  # every beam at one bearing


def test_two_scans_of_different_places_give_no_answer():
    older = ranges_in(ROOM, np.array([0.5, -1.0, 0.3]))
    newer = ranges_in(ROOM, np.array([-2.5, 3.5, -2.0]))
    assert not match_scans(older, newer, ANGLES, np.zeros(3)).converged


def test_too_few_returns_give_no_answer_and_bad_shapes_are_refused():
    older = ranges_in(ROOM, np.array([0.5, -1.0, 0.3]))
    newer = older.copy()
    newer[MIN_MATCHES - 1 :] = np.nan
    match = match_scans(older, newer, ANGLES, np.zeros(3))
    assert not match.converged
    with pytest.raises(ValueError, match="older_ranges, newer_ranges: expected 271 ranges each"):
        match_scans(older[:-1], newer, ANGLES, np.zeros(3))


def test_scan_points_keeps_only_returns_in_range_in_map_metres():
    ranges = np.array([0.05, 1.0, np.inf, np.nan, -1.0, 9.99, 10.0, 4.0])
    np.testing.assert_array_equal(
        scan_points(ranges, 0.1, 10.0, 2.0), [np.nan, 0.5, np.nan, np.nan, np.nan, 4.995, np.nan, 2.0]
    )
