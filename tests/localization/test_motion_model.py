"""Motion models: hand-computed moves, the lab's formula, the +-pi seam and seeded noise statistics."""

from __future__ import annotations

import numpy as np
import pytest

from localization.geometry import compose, relative, wrap_angle
from localization.motion_model import MotionConfig, MotionModel, OdometryMotionModel

N_SAMPLES = 200_000


def lab_formula(particles, odometry):
    """The lab's compatibility formula, written out: body-frame odometry rotated by each particle's heading."""
    x, y, t = particles[:, 0], particles[:, 1], particles[:, 2]
    dx, dy, dtheta = odometry
    return np.column_stack(
        [x + np.cos(t) * dx - np.sin(t) * dy, y + np.sin(t) * dx + np.cos(t) * dy, wrap_angle(t + dtheta)]
    )


def random_particles(rng, n):
    return np.column_stack([rng.uniform(-20, 20, (n, 2)), rng.uniform(-np.pi, np.pi, n)])


def assert_mean_and_std(samples, mean, std):
    """Sample mean and std within 4 standard errors (sigma / sqrt(n) and sigma / sqrt(2 n))."""
    n = samples.shape[0]
    assert abs(np.mean(samples) - mean) < 4 * std / np.sqrt(n), (np.mean(samples), mean)
    assert abs(np.std(samples, ddof=1) - std) < 4 * std / np.sqrt(2 * n), (np.std(samples, ddof=1), std)


# --- MotionModel (the lab's model) -------------------------------------------------------------------------------


def test_deterministic_move_by_hand():
    model = MotionModel(deterministic=True)
    particles = np.array([[1.0, 2.0, np.pi / 2], [0.0, 0.0, 0.0], [-1.0, 0.0, -np.pi]])
    moved = model.evaluate(particles, np.array([1.0, 0.5, 0.1]))
    # Heading pi/2: body x is world +y and body y is world -x.
    expected = np.array([[0.5, 3.0, np.pi / 2 + 0.1], [1.0, 0.5, 0.1], [-2.0, -0.5, -np.pi + 0.1]])
    np.testing.assert_allclose(moved, expected, atol=1e-12)


def test_heading_wraps_across_pi():
    model = MotionModel(deterministic=True)
    particles = np.array([[0.0, 0.0, np.pi - 0.05], [0.0, 0.0, -np.pi + 0.05]])
    forward = model.evaluate(particles[:1], [0.0, 0.0, 0.1])
    backward = model.evaluate(particles[1:], [0.0, 0.0, -0.1])
    np.testing.assert_allclose(forward[0, 2], -np.pi + 0.05, atol=1e-12)
    np.testing.assert_allclose(backward[0, 2], np.pi - 0.05, atol=1e-12)
    # A full extra turn still lands in [-pi, pi).
    spun = model.evaluate(particles, [0.0, 0.0, 4 * np.pi + 0.1])
    assert np.all(spun[:, 2] >= -np.pi) and np.all(spun[:, 2] < np.pi)
    np.testing.assert_allclose(wrap_angle(spun[:, 2] - particles[:, 2] - 0.1), 0.0, atol=1e-12)


def test_deterministic_batch_matches_the_lab_formula():
    rng = np.random.default_rng(3)
    particles = random_particles(rng, 1000)
    for odometry in ([0.3, -0.2, 0.7], [-0.5, 0.0, 0.0], [0.0, 0.0, -3.0], [0.02, 0.0005, 0.01]):
        moved = MotionModel(deterministic=True).evaluate(particles, odometry)
        expected = lab_formula(particles, odometry)
        np.testing.assert_allclose(moved[:, :2], expected[:, :2], atol=1e-12)
        np.testing.assert_allclose(wrap_angle(moved[:, 2] - expected[:, 2]), 0.0, atol=1e-12)
        assert moved.dtype == np.float64 and moved.shape == (1000, 3)


@pytest.mark.parametrize("model", [MotionModel(noise=(0.3, 0.3, 0.3)), OdometryMotionModel(alphas=(0.1,) * 4)])
def test_input_is_not_modified_and_output_is_new(model):
    model.rng = np.random.default_rng(0)
    particles = random_particles(np.random.default_rng(1), 50)
    before = particles.copy()
    odometry = np.array([0.4, 0.1, 0.2])
    moved = model.evaluate(particles, odometry)
    np.testing.assert_array_equal(particles, before)
    np.testing.assert_array_equal(odometry, [0.4, 0.1, 0.2])
    assert not np.shares_memory(moved, particles)
    assert not np.allclose(moved, particles)


def test_noise_statistics_in_the_body_frame():
    noise, floor = (0.2, 0.5, 0.3), (0.01, 0.02, 0.005)
    odometry = np.array([0.4, -0.1, 0.3])
    model = MotionModel(noise=noise, noise_floor=floor, rng=np.random.default_rng(42))
    start = np.array([1.0, -2.0, 2.5])
    moved = model.evaluate(np.tile(start, (N_SAMPLES, 1)), odometry)
    body = relative(start, moved)  # the noisy displacement d' each particle was moved by
    sigma = np.abs(odometry) * noise + floor
    np.testing.assert_allclose(model.sigma(odometry), sigma)
    np.testing.assert_allclose(sigma, [0.09, 0.07, 0.095])
    for i in range(3):
        assert_mean_and_std(body[:, i], odometry[i], sigma[i])
    # Independent dimensions: sample correlations within 4 standard errors (1 / sqrt(n)) of 0.
    correlation = np.corrcoef(body.T)
    assert np.all(np.abs(correlation[np.triu_indices(3, 1)]) < 4 / np.sqrt(N_SAMPLES))


def test_noisy_move_composes_the_generator_draws_scaled_by_sigma():
    noise, floor = (0.2, 0.5, 0.3), (0.01, 0.02, 0.005)
    particles = random_particles(np.random.default_rng(4), 500)
    for odometry in ([0.4, -0.1, 0.3], [-0.02, 0.0, 0.0], [0.0, 0.0, 0.0]):
        odometry = np.array(odometry)
        model = MotionModel(noise=noise, noise_floor=floor, rng=np.random.default_rng(9))
        sigma = model.sigma(odometry)
        np.testing.assert_array_equal(sigma, np.abs(odometry) * noise + floor)  # the same bits as numpy's
        noisy = odometry + sigma * np.random.default_rng(9).standard_normal((500, 3))  # each particle's d'
        expected = lab_formula(particles, noisy.T)
        moved = model.evaluate(particles, odometry)
        np.testing.assert_allclose(moved[:, :2], expected[:, :2], rtol=0, atol=1e-12)
        np.testing.assert_allclose(wrap_angle(moved[:, 2] - expected[:, 2]), 0.0, atol=1e-12)


def test_a_car_at_rest_diffuses_by_the_floor_alone():
    floor = (0.01, 0.02, 0.005)
    model = MotionModel(noise=(0.5, 0.5, 0.5), noise_floor=floor, rng=np.random.default_rng(7))
    start = np.array([3.0, 4.0, -1.0])
    body = relative(start, model.evaluate(np.tile(start, (N_SAMPLES, 1)), np.zeros(3)))
    for i in range(3):
        assert_mean_and_std(body[:, i], 0.0, floor[i])
    # Without a floor a car at rest stays exactly where it is.
    still_model = MotionModel(noise=(0.5, 0.5, 0.5), noise_floor=(0.0, 0.0, 0.0), rng=np.random.default_rng(7))
    still = still_model.evaluate(np.tile(start, (5, 1)), [0, 0, 0])
    np.testing.assert_allclose(still, np.tile(start, (5, 1)), atol=1e-15)


@pytest.mark.parametrize(
    "make", [lambda rng: MotionModel(noise=(0.2, 0.2, 0.2), rng=rng), lambda rng: OdometryMotionModel(rng=rng)]
)
def test_same_seed_same_particles_different_seed_different(make):
    particles = random_particles(np.random.default_rng(0), 100)
    odometry = [0.3, 0.05, 0.1]
    a = make(np.random.default_rng(11)).evaluate(particles, odometry)
    b = make(np.random.default_rng(11)).evaluate(particles, odometry)
    c = make(np.random.default_rng(12)).evaluate(particles, odometry)
    np.testing.assert_array_equal(a, b)
    assert np.all(np.any(a != c, axis=1))


def test_filter_can_switch_off_noise_and_swap_the_generator():
    model = MotionModel(noise=(0.3, 0.3, 0.3))
    particles = random_particles(np.random.default_rng(2), 20)
    model.deterministic = True
    np.testing.assert_allclose(model.evaluate(particles, [0.5, 0.0, 0.1]), compose(particles, [0.5, 0.0, 0.1]))
    model.deterministic = False
    model.rng = np.random.default_rng(5)
    first = model.evaluate(particles, [0.5, 0.0, 0.1])
    model.rng = np.random.default_rng(5)
    np.testing.assert_array_equal(model.evaluate(particles, [0.5, 0.0, 0.1]), first)
    assert model.noise == (0.3, 0.3, 0.3) and model.noise_floor == MotionConfig().motion_noise_floor


@pytest.mark.parametrize("bad", [(0.1, 0.1), (0.1, -0.1, 0.1), (0.1, np.nan, 0.1), (0.1, np.inf, 0.1), "abc", 0.1])
def test_bad_noise_parameters_name_the_parameter(bad):
    with pytest.raises(ValueError, match=r"^noise must be"):
        MotionModel(noise=bad)
    with pytest.raises(ValueError, match=r"^noise_floor must be"):
        MotionModel(noise_floor=bad)
    with pytest.raises(ValueError, match=r"^alphas must be"):
        OdometryMotionModel(alphas=(*bad, 0.1) if isinstance(bad, tuple) else bad)


@pytest.mark.parametrize("model", [MotionModel(), OdometryMotionModel()])
def test_bad_odometry_and_particles_are_rejected(model):
    particles = np.zeros((4, 3))
    for odometry in ([0.1, 0.2], [[0.1, 0.2, 0.3]], [0.1, np.nan, 0.0], [np.inf, 0.0, 0.0]):
        with pytest.raises(ValueError, match="odometry"):
            model.evaluate(particles, odometry)
    with pytest.raises(ValueError, match="particles"):
        model.evaluate(np.zeros(3), [0.1, 0.0, 0.0])
    with pytest.raises(TypeError, match="rng"):
        type(model)(rng=np.random.RandomState(0))
    assert model.evaluate(np.zeros((0, 3)), [0.1, 0.0, 0.0]).shape == (0, 3)


# --- OdometryMotionModel (Probabilistic Robotics, table 5.6) -----------------------------------------------------


ODOMETRY_CASES = [
    [0.3, 0.1, 0.2],  # forward, turning left
    [0.02, -0.001, -0.05],  # one VESC message
    [-0.5, 0.0, 0.0],  # straight back
    [-0.3, 0.2, -0.4],  # reversing while turning
    [0.0, 0.4, 0.0],  # pure lateral
    [0.0, 0.0, 1.2],  # turning on the spot
    [1e-9, 0.0, 0.3],  # translation below the threshold
    [0.0, 0.0, 0.0],
]


@pytest.mark.parametrize("odometry", ODOMETRY_CASES)
def test_odometry_model_deterministic_reproduces_the_odometry(odometry):
    particles = random_particles(np.random.default_rng(4), 500)
    moved = OdometryMotionModel(deterministic=True).evaluate(particles, odometry)
    expected = lab_formula(particles, odometry)
    np.testing.assert_allclose(moved[:, :2], expected[:, :2], atol=1e-12)
    np.testing.assert_allclose(wrap_angle(moved[:, 2] - expected[:, 2]), 0.0, atol=1e-12)
    assert np.all(moved[:, 2] >= -np.pi) and np.all(moved[:, 2] < np.pi)


@pytest.mark.parametrize("odometry", ODOMETRY_CASES)
def test_zero_alphas_equal_deterministic(odometry):
    particles = random_particles(np.random.default_rng(5), 200)
    noisy = OdometryMotionModel(alphas=(0.0, 0.0, 0.0, 0.0), rng=np.random.default_rng(1))
    np.testing.assert_array_equal(
        noisy.evaluate(particles, odometry), OdometryMotionModel(deterministic=True).evaluate(particles, odometry)
    )


def test_decompose_by_hand():
    rot1, trans, rot2 = OdometryMotionModel.decompose([0.3, 0.3, 1.0])
    assert (rot1, trans, rot2) == pytest.approx((np.pi / 4, np.sqrt(0.18), 1.0 - np.pi / 4))
    # Reversing is a negative translation, not a half turn.
    assert OdometryMotionModel.decompose([-0.5, 0.0, 0.0]) == pytest.approx((0.0, -0.5, 0.0))
    rot1, trans, rot2 = OdometryMotionModel.decompose([-0.3, 0.3, 0.0])
    assert (rot1, trans, rot2) == pytest.approx((-np.pi / 4, -np.sqrt(0.18), np.pi / 4))
    assert OdometryMotionModel.decompose([0.0, 0.0, 0.7]) == pytest.approx((0.0, 0.0, 0.7))
    assert OdometryMotionModel.decompose([0.0, -0.2, 0.0]) == pytest.approx((-np.pi / 2, 0.2, np.pi / 2))


def test_reverse_driving_moves_back_without_flipping_the_heading():
    start = np.array([1.0, 2.0, 0.3])
    moved = OdometryMotionModel(deterministic=True).evaluate(start[None, :], [-0.5, 0.0, 0.0])
    np.testing.assert_allclose(moved[0], [1.0 - 0.5 * np.cos(0.3), 2.0 - 0.5 * np.sin(0.3), 0.3], atol=1e-12)
    alphas = (0.1, 0.05, 0.1, 0.1)
    noisy = OdometryMotionModel(alphas=alphas, rng=np.random.default_rng(9))
    moved = noisy.evaluate(np.tile(start, (N_SAMPLES, 1)), [-0.5, 0.0, 0.0])
    body = relative(start, moved)
    # rot1 = rot2 = 0 and trans = -0.5: the heading noise is two draws of variance a2 trans^2 each (0.158 rad),
    # where a half-turn decomposition (rot1 = pi) would add a1 pi^2 and throw headings around the circle.
    heading_change = wrap_angle(moved[:, 2] - start[2])
    assert_mean_and_std(heading_change, 0.0, np.sqrt(2 * alphas[1] * 0.25))
    assert np.max(np.abs(heading_change)) < 1.5
    # Backwards along the old heading: body x = trans' cos(rot1'), mean -0.5 E[cos rot1'] = -0.5 exp(-var / 2),
    # within 4 standard errors (its sd is about sqrt(a3) 0.5 = 0.16 m); trans' sd is 0.16 m, so > 99% go back.
    expected_x = -0.5 * np.exp(-alphas[1] * 0.25 / 2)
    assert abs(np.mean(body[:, 0]) - expected_x) < 4 * 0.2 / np.sqrt(N_SAMPLES)
    assert np.mean(body[:, 0] < 0) > 0.99


def test_odometry_model_noise_statistics_follow_the_book():
    alphas = a1, a2, a3, a4 = (0.05, 0.02, 0.01, 0.01)
    odometry = np.array([0.3, 0.1, 0.2])
    rot1, trans, rot2 = np.arctan2(0.1, 0.3), np.hypot(0.3, 0.1), 0.2 - np.arctan2(0.1, 0.3)
    model = OdometryMotionModel(alphas=alphas, rng=np.random.default_rng(2024))
    start = np.array([-4.0, 1.5, -2.9])
    moved = model.evaluate(np.tile(start, (N_SAMPLES, 1)), odometry)
    # Recover the noisy rot1', trans', rot2' of each particle from where it went (trans' stays > 0 here: 6.8 sd).
    delta = moved[:, :2] - start[:2]
    trans_hat = np.hypot(delta[:, 0], delta[:, 1])
    rot1_hat = wrap_angle(np.arctan2(delta[:, 1], delta[:, 0]) - start[2])
    rot2_hat = wrap_angle(moved[:, 2] - start[2] - rot1_hat)
    # The book's arguments are variances.
    assert_mean_and_std(rot1_hat, rot1, np.sqrt(a1 * rot1**2 + a2 * trans**2))
    assert_mean_and_std(trans_hat, trans, np.sqrt(a3 * trans**2 + a4 * rot1**2 + a4 * rot2**2))
    assert_mean_and_std(rot2_hat, rot2, np.sqrt(a1 * rot2**2 + a2 * trans**2))
    correlation = np.corrcoef(np.vstack([rot1_hat, trans_hat, rot2_hat]))
    assert np.all(np.abs(correlation[np.triu_indices(3, 1)]) < 4 / np.sqrt(N_SAMPLES))
    assert model.alphas == alphas


def test_odometry_model_sigma_by_hand_and_against_its_own_draws():
    # 0.3 m ahead and 0.1 rad: rot1 0, trans 0.3, rot2 0.1. With the default alphas (0.05, 0.005, 0.05, 0.005):
    # std_rot1 = sqrt(0.005 * 0.09) = 0.021213, std_trans = sqrt(0.05 * 0.09 + 0.005 * 0.01) = 0.067454,
    # std_rot2 = sqrt(0.05 * 0.01 + 0.005 * 0.09) = 0.030822; across the travel 0.021213 * hypot(0.3, 0.067454).
    model = OdometryMotionModel(rng=np.random.default_rng(3))
    odometry = np.array([0.3, 0.0, 0.1])
    sigma = model.sigma(odometry)
    np.testing.assert_allclose(sigma, [0.067454, 0.0065227, np.hypot(0.021213, 0.030822)], rtol=1e-4)
    # The spread of 200,000 moves from the origin: the standard error of a standard deviation is 0.16 % of it, and
    # the first order in the rotation costs less than 0.1 % at 0.02 rad.
    moved = model.evaluate(np.zeros((200_000, 3)), odometry)
    np.testing.assert_allclose(np.std(moved, axis=0), sigma, rtol=0.02)
