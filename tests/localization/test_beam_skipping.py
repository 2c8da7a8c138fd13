"""Beam skipping in both sensor models: a beam too few particles agree with is left out and the sum scaled to every
beam; nothing changes when every beam agrees, or when too many would be left out; the filter asks for it only
while it tracks the pose."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import box_room

from localization.likelihood_field import LikelihoodFieldModel
from localization.particle_filter import ParticleFilter
from localization.sensor_model import SensorModel

BEAMS = 20
TRUE_POSE = np.array([0.5, -0.3, 0.2])


def room_model(model=SensorModel, **settings):
    return model(box_room(6.0), range_method="exact", num_beams_per_particle=BEAMS, **settings)


MODELS = [SensorModel, LikelihoodFieldModel]


def cloud(rng, count=50, spread_m=0.02):
    """Particles within ``spread_m`` of the true pose."""
    return TRUE_POSE + rng.normal(0.0, [spread_m, spread_m, 0.01], size=(count, 3))


def true_scan(model):
    """The ranges the lidar at the true pose measures in the room, metres."""
    return room_model().range_method.ranges(TRUE_POSE[None, :], model.beam_angles)[0]


def assert_every_beam_kept(model, particles):
    """Skipping on the true scan leaves no beam out and scores as the plain model does."""
    scan = true_scan(model)
    skipping = model.log_likelihood(particles, scan, skip_beams=True)
    assert model.skipped_beams == 0
    np.testing.assert_allclose(skipping, model.log_likelihood(particles, scan), rtol=1e-12)


@pytest.mark.parametrize("kind", MODELS)
def test_with_every_beam_agreeing_skipping_changes_nothing(kind):
    assert_every_beam_kept(room_model(kind, beam_skip_distance=100.0), cloud(np.random.default_rng(1)))


@pytest.mark.parametrize("kind", MODELS)
def test_a_beam_at_an_unmapped_obstacle_is_left_out_and_the_rest_scaled_to_every_beam(kind):
    # The box is 2 m from every wall: the beam model expects the wall behind it, the likelihood field finds no
    # obstacle at the beam's end.
    model = room_model(kind, beam_skip_distance=0.3)
    particles = cloud(np.random.default_rng(2))
    scan = true_scan(model)
    scan[7] = 0.8  # a box the map does not have, metres before the wall
    skipped = model.log_likelihood(particles, scan, skip_beams=True)
    assert model.skipped_beams == 1
    kept = np.arange(BEAMS) != 7
    by_hand = model.log_likelihood(particles, scan[kept], model.beam_angles[kept]) * BEAMS / (BEAMS - 1)
    np.testing.assert_allclose(skipped, by_hand, rtol=1e-12)


def test_a_beam_agreeing_with_enough_of_the_particles_is_kept():
    # Half the cloud where the scan was taken, half 1 m to the side: the beams that see a different wall from
    # there agree with half the particles, kept at a 0.3 share and left out at 0.6.
    rng = np.random.default_rng(3)
    particles = np.vstack([cloud(rng, 25), cloud(rng, 25) + np.array([0.0, 1.0, 0.0])])
    scan = true_scan(room_model())
    lenient = room_model(beam_skip_distance=0.2, beam_skip_threshold=0.3)
    strict = room_model(beam_skip_distance=0.2, beam_skip_threshold=0.6)
    lenient.log_likelihood(particles, scan, skip_beams=True)
    strict.log_likelihood(particles, scan, skip_beams=True)
    assert lenient.skipped_beams == 0
    assert 0 < strict.skipped_beams < BEAMS


def test_when_too_many_beams_would_be_left_out_every_beam_is_kept():
    # A cloud 2 m off disagrees with most of the scan: the cloud is at fault, not the map.
    particles = cloud(np.random.default_rng(4)) + np.array([-2.0, 1.5, 0.0])
    assert_every_beam_kept(room_model(beam_skip_distance=0.1, beam_skip_error_threshold=0.5), particles)


@pytest.mark.parametrize("kind", MODELS)
def test_without_being_asked_the_model_scores_every_beam(kind):
    model = room_model(kind, beam_skip_distance=0.3)
    particles = cloud(np.random.default_rng(5))
    scan = true_scan(model)
    scan[7] = 0.8
    model.log_likelihood(particles, scan, skip_beams=True)
    assert model.skipped_beams == 1
    plain = room_model(kind).log_likelihood(particles, scan)
    np.testing.assert_allclose(model.log_likelihood(particles, scan), plain, rtol=1e-12)
    assert model.skipped_beams == 0


def test_the_filter_skips_beams_while_tracking_and_scores_every_beam_once_lost():
    pf = ParticleFilter(
        box_room(6.0),
        50,
        rng=np.random.default_rng(6),
        num_beams_per_particle=BEAMS,
        range_method="exact",
        beam_skip_distance=0.3,
    )
    pf.initialize(TRUE_POSE, std=[0.02, 0.02, 0.01])
    model = pf.sensor_model
    scan = true_scan(model)
    scan[7] = 0.8
    pf.update(scan, model.beam_angles)
    assert model.skipped_beams == 1
    pf._detector.flag_lost()
    pf.update(scan, model.beam_angles)
    assert model.skipped_beams == 0
