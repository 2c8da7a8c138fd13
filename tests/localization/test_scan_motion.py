"""Motion from the scans against the wheel odometry: nothing while they agree, the scans' motion where they fix it
when the odometry is contradicted, the odometry's along a bare hallway, and no step back from a wall that already
held the particles."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import HALLWAY, RIBBED_WALL, ROOM, segment_scan
from hypothesis import given, settings
from hypothesis import strategies as st

from localization.geometry import compose
from localization.motion_model import MotionModel
from localization.scan_motion import MAX_KEYFRAME_AGE_S, ScanMotion, ScanMotionConfig
from localization.sensor_model import SensorConfig

ANGLES = np.linspace(-math.radians(135.0), math.radians(135.0), 1081)
STEPS = 10  # odometry messages between the two scans, 0.1 s apart
FUSED_M = 0.01
"""How close to the scans' motion the fused one lands: the contradicted odometry is widened only until the two are
one standard deviation apart, so it keeps a little of its say."""


def scan_motion(lidar_offset_m=0.0, **settings):
    sensor = SensorConfig(max_range=10.0, lidar_offset_x=lidar_offset_m)
    return ScanMotion(ScanMotionConfig(**settings), sensor)


def lidar_pose(base, lidar_offset_m):
    return compose(base, np.array([lidar_offset_m, 0.0, 0.0]))


def correction_for(motion, segments, start, odometry_step, true_motion, moved_share=1.0, lidar_offset_m=0.0):
    """Keyframe at ``start`` (base_link), ``STEPS`` odometry steps, then a scan from ``start (+) true_motion``."""
    motion.correction(0.0, segment_scan(segments, lidar_pose(start, lidar_offset_m), ANGLES), ANGLES)
    for _ in range(STEPS):
        motion.add_odometry(np.asarray(odometry_step, dtype=float), moved_share)
    end = lidar_pose(compose(start, np.asarray(true_motion, dtype=float)), lidar_offset_m)
    return motion.correction(0.1, segment_scan(segments, end, ANGLES), ANGLES)


START = np.array([0.5, -1.0, 0.3])


def test_odometry_that_agrees_with_the_scans_is_left_alone():
    step = np.array([0.03, 0.0, 0.005])
    true_motion = np.zeros(3)
    for _ in range(STEPS):
        true_motion = compose(true_motion, step)
    assert correction_for(scan_motion(), ROOM, START, step, true_motion) is None


def test_wheels_spinning_on_the_spot_are_undone():
    # The odometry says 0.3 m ahead; the scans say the car stood still.
    correction = correction_for(scan_motion(), ROOM, START, [0.03, 0.0, 0.0], [0.0, 0.0, 0.0])
    np.testing.assert_allclose(correction, [-0.3, 0.0, 0.0], atol=FUSED_M)


def test_a_skid_the_wheels_did_not_count_is_followed():
    correction = correction_for(scan_motion(), ROOM, START, [0.0, 0.0, 0.0], [0.25, 0.08, -0.04])
    np.testing.assert_allclose(correction, [0.25, 0.08, -0.04], atol=FUSED_M)


def test_particles_a_wall_held_are_not_moved_back_from_it():
    # Pinned: the odometry says 0.3 m ahead, the walls stopped every particle, the scans see no motion.
    correction = correction_for(scan_motion(), ROOM, START, [0.03, 0.0, 0.0], [0.0, 0.0, 0.0], moved_share=0.0)
    np.testing.assert_allclose(correction, [0.0, 0.0, 0.0], atol=FUSED_M)


PIN_STEP = np.array([0.03, 0.0, 0.0])
"""Wheels spinning on the spot: 0.3 m of odometry an interval, and no motion."""


def _pinned(motion, intervals, last_true_motion=(0.0, 0.0, 0.0)):
    """A keyframe at ``START``, then ``intervals`` intervals of :data:`PIN_STEP` odometry, each step as
    :meth:`ScanMotion.carried` gives it, the car standing still but for the last interval, which ends at
    ``START (+) last_true_motion``: the last interval's steps and its correction."""
    motion.correction(0.0, segment_scan(ROOM, START, ANGLES), ANGLES)
    for interval in range(1, intervals + 1):
        taken = [motion.carried(PIN_STEP) for _ in range(STEPS)]
        for carried in taken:
            motion.add_odometry(PIN_STEP, 1.0, carried)
        end = compose(START, np.asarray(last_true_motion if interval == intervals else np.zeros(3), dtype=float))
        correction = motion.correction(0.1 * interval, segment_scan(ROOM, end, ANGLES), ANGLES)
    return taken, correction


def test_a_contradiction_seen_twice_in_a_row_is_carried_on_to_the_odometry_until_the_next_match():
    motion = scan_motion()
    _pinned(motion, 1)
    assert motion.carried(PIN_STEP) is PIN_STEP  # once is not carried: a bad match, a kidnap
    motion = scan_motion()
    _pinned(motion, 2)
    # The interval's odometry went 0.3 m, the scans' fused motion about none: a step of the same kind is taken as
    # the scans saw the car move, its share of the interval's 0.3 m (clamped to the whole) of the difference.
    np.testing.assert_allclose(motion.carried(PIN_STEP), np.zeros(3), atol=FUSED_M / STEPS)
    np.testing.assert_allclose(motion.carried(np.array([0.6, 0.0, 0.0])), [0.3, 0.0, 0.0], atol=FUSED_M)
    # A step the other way (reversing out) is taken as it is, and none is carried after a reset.
    np.testing.assert_array_equal(motion.carried(np.array([-0.03, 0.0, 0.0])), [-0.03, 0.0, 0.0])
    motion.reset()
    assert motion.carried(PIN_STEP) is PIN_STEP


@pytest.mark.parametrize(("noise", "carried"), [(0.2, True), (2.0, False)])
def test_a_contradiction_the_motion_noise_covers_is_not_carried(noise, carried):
    # 0.3 m of odometry, none seen: with 0.2 m/m of noise (and the 4 mm floor) that is 0.3 / 0.064 = 4.7 standard
    # deviations, beyond the cloud's spread; with 2 m/m it is 0.3 / 0.604 = 0.5, within it.
    sigma = MotionModel(noise=(noise, noise, noise), noise_floor=(0.004, 0.004, 0.004)).sigma
    motion = ScanMotion(ScanMotionConfig(), SensorConfig(max_range=10.0), sigma)
    _pinned(motion, 2)
    assert (motion.carried(PIN_STEP) is not PIN_STEP) == carried


def test_still_pinned_at_the_next_match_nothing_is_left_to_undo():
    taken, correction = _pinned(scan_motion(), 3)
    np.testing.assert_allclose(np.sum(taken, axis=0), np.zeros(3), atol=FUSED_M)
    np.testing.assert_allclose(correction, np.zeros(3), atol=FUSED_M)


def test_wheels_that_grip_again_have_the_carry_undone_at_the_next_match():
    # The third interval the car drives the odometry's 0.3 m: the scans agree with the odometry, and half the cloud
    # is moved on by what the carry held back.
    taken, correction = _pinned(scan_motion(), 3, last_true_motion=(0.3, 0.0, 0.0))
    np.testing.assert_allclose(np.sum(taken, axis=0), np.zeros(3), atol=FUSED_M)
    np.testing.assert_allclose(compose(np.sum(taken, axis=0), correction), [0.3, 0.0, 0.0], atol=FUSED_M)


def test_wheels_spinning_and_steering_against_a_ribbed_wall_are_undone():
    # Pinned at an angle, the wall follower steering: the odometry says 0.26 m and 0.27 rad, which puts the ribs'
    # points past the matcher's gate; the match from standing still finds that the car did not move.
    step = np.array([0.024, 0.01, 0.027])
    odometry = np.zeros(3)
    for _ in range(STEPS):
        odometry = compose(odometry, step)
    correction = correction_for(scan_motion(), RIBBED_WALL, np.array([0.0, 0.0, 1.3]), step, np.zeros(3))
    np.testing.assert_allclose(compose(odometry, correction), np.zeros(3), atol=FUSED_M)


def test_a_spin_the_odometry_did_not_see_is_followed():
    # A collision knocks the car round by 0.35 rad while its odometry says 0.25 m straight on.
    step = np.array([0.025, 0.0, 0.0])
    true_motion = np.array([0.06, -0.05, 0.35])
    correction = correction_for(scan_motion(), ROOM, START, step, true_motion)
    np.testing.assert_allclose(compose(STEPS * step, correction), true_motion, atol=FUSED_M)


def test_along_a_bare_hallway_the_odometry_is_kept_and_the_sideways_slide_is_followed():
    start = np.array([0.0, 0.0, 0.0])
    correction = correction_for(scan_motion(), HALLWAY, start, [0.03, 0.0, 0.0], [0.5, 0.1, 0.0])
    assert correction[1] == pytest.approx(0.1, abs=FUSED_M)
    assert correction[0] == pytest.approx(0.0, abs=1e-3)  # the scans cannot see the 0.2 m along the walls
    assert correction[2] == pytest.approx(0.0, abs=2e-3)


def test_a_turn_on_the_spot_is_recovered_through_the_lidar_mount():
    # The lidar 0.3 m ahead of base_link swings sideways when the car turns in place: the scans see a lidar that
    # moved and turned, which is a pure turn of base_link.
    correction = correction_for(
        scan_motion(lidar_offset_m=0.3), ROOM, START, [0.0, 0.0, 0.0], [0.0, 0.0, 0.2], lidar_offset_m=0.3
    )
    np.testing.assert_allclose(correction, [0.0, 0.0, 0.2], atol=FUSED_M)


def test_behind_a_wide_enough_gate_the_odometry_is_never_contradicted():
    correction = correction_for(scan_motion(scan_matching_gate=1e9), ROOM, START, [0.03, 0.0, 0.0], [0.0, 0.0, 0.0])
    assert correction is None


def test_a_scan_is_matched_only_once_the_period_has_passed_and_never_against_an_old_keyframe():
    motion = scan_motion()
    still = segment_scan(ROOM, START, ANGLES)
    moved = segment_scan(ROOM, compose(START, np.array([0.3, 0.0, 0.0])), ANGLES)
    assert motion.correction(0.0, still, ANGLES) is None  # the first keyframe
    motion.add_odometry(np.zeros(3))
    assert motion.correction(0.05, moved, ANGLES) is None  # before the period: not matched
    assert motion.correction(0.1, moved, ANGLES) is not None  # the wheels said nothing, the car moved 0.3 m
    # After a gap longer than MAX_KEYFRAME_AGE_S the scan becomes the keyframe instead of being matched.
    assert motion.correction(0.1 + MAX_KEYFRAME_AGE_S + 0.01, still, ANGLES) is None
    assert motion.correction(0.25 + MAX_KEYFRAME_AGE_S, still, ANGLES) is None  # and agrees with the next one


RANGE = st.one_of(st.floats(min_value=-1.0, max_value=20.0), st.just(math.nan), st.just(math.inf), st.just(-math.inf))


SMALL = st.floats(min_value=-0.3, max_value=0.3)
BEAMS = 271  # 1 degree apart: dense enough for the matcher to find the room's walls


@settings(max_examples=300, deadline=None)
@given(
    corrupt_older=st.lists(RANGE, min_size=30, max_size=30),
    corrupt_newer=st.lists(RANGE, min_size=30, max_size=30),
    every=st.integers(min_value=1, max_value=10),
    true_motion=st.tuples(SMALL, SMALL, SMALL),
    step=st.tuples(SMALL, SMALL, SMALL),
    moved_share=st.floats(min_value=0.0, max_value=1.0),
)
def test_any_pair_of_scans_gives_no_correction_or_a_finite_one(
    corrupt_older, corrupt_newer, every, true_motion, step, moved_share
):
    # Two scans of the room, every so many of their beams replaced by anything a driver may deliver (30 values, in
    # turn).
    angles = np.linspace(-math.radians(135.0), math.radians(135.0), BEAMS)
    corrupted = np.arange(BEAMS) % every == 0
    older = np.where(corrupted, np.resize(corrupt_older, BEAMS), segment_scan(ROOM, START, angles))
    moved = segment_scan(ROOM, compose(START, np.array(true_motion)), angles)
    newer = np.where(corrupted, np.resize(corrupt_newer, BEAMS), moved)
    motion = scan_motion()
    assert motion.correction(0.0, older, angles) is None
    motion.add_odometry(np.array(step), moved_share)
    correction = motion.correction(0.1, newer, angles)
    assert correction is None or (correction.shape == (3,) and np.all(np.isfinite(correction)))


@pytest.mark.parametrize(("min_range_m", "contradicted"), [(0.5, False), (0.0, True)])
def test_something_on_the_sensor_is_left_out_of_the_matching(min_range_m, contradicted):
    # A third of the beams read 0.25 m whatever the car does (an occlusion); the car drives 0.3 m as its odometry
    # says. Those beams, matched, pull the answer to no motion and contradict the odometry.
    blocked = np.abs(ANGLES) < math.radians(45.0)
    motion = scan_motion(scan_matching_min_range=min_range_m)
    motion.correction(0.0, np.where(blocked, 0.25, segment_scan(ROOM, START, ANGLES)), ANGLES)
    for _ in range(STEPS):
        motion.add_odometry(np.array([0.03, 0.0, 0.0]))
    moved = segment_scan(ROOM, compose(START, np.array([0.3, 0.0, 0.0])), ANGLES)
    correction = motion.correction(0.1, np.where(blocked, 0.25, moved), ANGLES)
    assert (correction is not None) == contradicted


def test_after_a_reset_the_next_scan_starts_a_keyframe_instead_of_being_matched():
    motion = scan_motion()
    motion.correction(0.0, segment_scan(ROOM, START, ANGLES), ANGLES)
    for _ in range(STEPS):
        motion.add_odometry(np.array([0.03, 0.0, 0.0]))
    motion.reset()  # the particles were placed anew (an initial pose): the odometry since says nothing of them
    assert motion.correction(0.1, segment_scan(ROOM, START, ANGLES), ANGLES) is None


def _against_the_wall(far_share, near_m=0.2):
    """A scan of 1081 beams: ``far_share`` of them at 3 m, a quarter no return, the rest ``near_m`` away."""
    ranges = np.full(ANGLES.size, near_m)
    ranges[: ANGLES.size // 4] = np.nan
    ranges[-round(far_share * ANGLES.size) :] = 3.0
    return ranges


@pytest.mark.parametrize(
    ("scan", "odometry_step", "stands_still"),
    [
        (_against_the_wall(0.01), [0.03, 0.0, 0.01], True),  # pinned: 10 far returns match nothing
        (np.full(ANGLES.size, np.nan), [0.03, 0.0, 0.01], False),  # a dropout: the odometry carries the car
        (np.where(_against_the_wall(0.01) == 3.0, 3.0, np.nan), [0.03, 0.0, 0.01], False),  # few, all far
        (_against_the_wall(0.01), [0.0, 0.0, 0.0], False),  # the wheels stand: nothing to undo
    ],
)
def test_a_lidar_against_a_wall_that_matches_nothing_moves_half_the_cloud_back_to_standing_still(
    scan, odometry_step, stands_still
):
    motion = scan_motion()
    assert motion.correction(0.0, scan, ANGLES) is None
    applied = np.zeros(3)
    for _ in range(STEPS):
        motion.add_odometry(np.array(odometry_step))
        applied = compose(applied, np.array(odometry_step))
    correction = motion.correction(0.1, scan, ANGLES)
    if stands_still:
        np.testing.assert_allclose(compose(applied, correction), np.zeros(3), atol=1e-12)
    else:
        assert correction is None


def test_an_interval_that_carried_nothing_has_nothing_to_undo():
    # A contradiction is being carried, but the particles took the odometry's steps (the pose was flagged lost):
    # when the next scan agrees with the odometry there is no correction, not a step of zero.
    motion = scan_motion()
    _pinned(motion, 2)
    assert motion.carried(PIN_STEP) is not PIN_STEP
    for _ in range(STEPS):
        motion.add_odometry(PIN_STEP, 1.0, PIN_STEP)
    moved = segment_scan(ROOM, compose(START, np.array([0.3, 0.0, 0.0])), ANGLES)
    assert motion.correction(0.1 * 3, moved, ANGLES) is None  # the stamps _pinned gives, a period on
