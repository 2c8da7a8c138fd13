"""Motion models: move every particle by one odometry step and spread them with noise.

Both models answer :meth:`evaluate(particles, odometry) <MotionModel.evaluate>`: particles ``(N, 3)`` in the map
frame and one odometry step ``[dx, dy, dtheta]`` in the body frame of the previous pose (metres, radians), and
return new particles ``(N, 3)``. The input is never modified.

- :class:`MotionModel` is the RSS lab's model: each component of the displacement gets its own Gaussian noise
  whose standard deviation is proportional to that component (plus an optional floor), then the noisy
  displacement is composed onto each particle.
- :class:`OdometryMotionModel` is ``sample_motion_model_odometry`` of Probabilistic Robotics (Thrun, Burgard and
  Fox, table 5.6): the step is decomposed into a rotation, a translation and a second rotation, each perturbed
  with noise whose *variance* mixes the squared rotations and translation through ``alphas``.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

import numba
import numpy as np
import numpy.typing as npt

from localization.geometry import wrap_angle
from localization.settings import check_settings, setting

MOTION_MODEL_NAMES = ("proportional", "odometry")
#: Below this translation (metres) the direction of motion is undefined: rot1 is 0 and the step is a pure turn.
MIN_TRANSLATION_M = 1e-6
_NO_NORMALS = np.zeros((1, 3))  # stands in for the draws when a model runs deterministic


@numba.njit(cache=True)
def _sigma(odometry: np.ndarray, noise: np.ndarray, floor: np.ndarray) -> np.ndarray:
    """:meth:`MotionModel.sigma`: ``|odometry| * noise + floor``, per dimension."""
    return np.abs(odometry) * noise + floor


@numba.njit(cache=True, parallel=True)
def _move(
    particles: np.ndarray,
    odometry: np.ndarray,
    noise: np.ndarray,
    floor: np.ndarray,
    normals: np.ndarray,
    noisy: bool,
    out: np.ndarray,
) -> None:
    """``out[i] = particles[i] (+) (odometry + sigma * normals[i])`` (no noise unless ``noisy``), heading wrapped,
    with ``sigma = _sigma(odometry, noise, floor)``: computed here, it costs less than a call from Python."""
    sigma = _sigma(odometry, noise, floor)
    for i in numba.prange(particles.shape[0]):
        dx, dy, dtheta = odometry[0], odometry[1], odometry[2]
        if noisy:
            dx += sigma[0] * normals[i, 0]
            dy += sigma[1] * normals[i, 1]
            dtheta += sigma[2] * normals[i, 2]
        c = math.cos(particles[i, 2])
        s = math.sin(particles[i, 2])
        out[i, 0] = particles[i, 0] + c * dx - s * dy
        out[i, 1] = particles[i, 1] + s * dx + c * dy
        theta = particles[i, 2] + dtheta
        out[i, 2] = theta - 2.0 * math.pi * math.floor((theta + math.pi) / (2.0 * math.pi))


def _non_negative_numbers(value: Iterable[float], name: str, length: int) -> tuple[float, ...]:
    """``value`` as a tuple of ``length`` non-negative finite floats, or a ValueError naming ``name``."""
    try:
        numbers = tuple(float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be {length} non-negative finite numbers, got {value!r}") from None
    if len(numbers) != length or not all(math.isfinite(v) and v >= 0.0 for v in numbers):
        raise ValueError(f"{name} must be {length} non-negative finite numbers, got {value!r}")
    return numbers


def _check_generator(rng: object) -> np.random.Generator:
    if rng is None:
        return np.random.default_rng()
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"rng must be a numpy.random.Generator or None, got {type(rng).__name__}")
    return rng


def _check_particles(particles: npt.ArrayLike) -> np.ndarray:
    particles = np.asarray(particles, dtype=float)
    if particles.ndim != 2 or particles.shape[1] != 3:
        raise ValueError(f"particles must have shape (N, 3) [x, y, theta], got shape {particles.shape}")
    return particles


def _check_odometry(odometry: npt.ArrayLike) -> np.ndarray:
    odometry = np.asarray(odometry, dtype=float)
    if odometry.shape != (3,):
        raise ValueError(f"odometry must have shape (3,) [dx, dy, dtheta], got shape {odometry.shape}")
    dx, dy, dtheta = odometry.tolist()  # three floats: cheaper to test one by one than through numpy
    if not (math.isfinite(dx) and math.isfinite(dy) and math.isfinite(dtheta)):
        raise ValueError(f"odometry must be finite, got {odometry.tolist()}")
    return odometry


@dataclass(frozen=True)
class MotionConfig:
    """Which motion model moves the particles, and its noise: one source for every default."""

    motion_model: str = setting(
        "proportional",
        "proportional (the lab's MotionModel) or odometry (Probabilistic Robotics' OdometryMotionModel)",
        choices=MOTION_MODEL_NAMES,
    )
    motion_noise: tuple = setting(
        (0.1, 0.1, 0.1),
        "proportional model: noise std per unit of displacement in x, y, theta",
        "m/m, m/m, rad/rad",
        minimum=0.0,
    )
    motion_noise_floor: tuple = setting(
        (0.002, 0.002, 0.002),
        "proportional model: noise std added at every odometry step in x, y, theta",
        "m, m, rad",
        minimum=0.0,
    )
    odometry_alphas: tuple = setting(
        (0.05, 0.005, 0.05, 0.005),
        "odometry model: alpha1..alpha4, variance coefficients (rotation from rotation, rotation from "
        "translation, translation from translation, translation from rotation)",
        "rad^2/rad^2, rad^2/m^2, m^2/m^2, m^2/rad^2",
        minimum=0.0,
    )
    deterministic: bool = setting(False, "if true, the motion model adds no noise")
    # The real logs' twists reach 123 m/s and 216 rad/s: their stamps, moved onto a monotonic clock, turn small
    # displacements over tiny intervals into high rates. The limits catch a broken message, not a fast car.
    max_odometry_speed: float = setting(
        1000.0, "odometry twists faster than this are ignored with a warning", "m/s", above=0.0
    )
    max_odometry_yaw_rate: float = setting(
        1000.0, "odometry twists turning faster than this are ignored with a warning", "rad/s", above=0.0
    )

    def __post_init__(self) -> None:
        check_settings(self)


DEFAULTS = MotionConfig()


class MotionModel:
    """The RSS lab motion model: compose a per-particle noisy body-frame displacement onto each particle.

    For odometry ``d = [dx, dy, dtheta]`` each particle draws, independently per dimension ``i``,
    ``d'_i = d_i + N(0, sigma_i)`` with **standard deviation** ``sigma_i = |d_i| k_i + floor_i``, and moves as

    ``x' = x + cos(t) dx' - sin(t) dy'``, ``y' = y + sin(t) dx' + cos(t) dy'``, ``t' = wrap(t + dtheta')``.

    Parameters
    ----------
    noise : sequence of 3 float, optional
        ``(kx, ky, ktheta)``, dimensionless: the noise standard deviation per unit of displacement in that
        dimension (metres per metre, radians per radian); ``MotionConfig.motion_noise`` when omitted.
    deterministic : bool, optional
        If True, no noise is drawn and the particles move by exactly the odometry.
    rng : numpy.random.Generator, optional
        Source of every draw; ``None`` means ``np.random.default_rng()`` (unseeded).
    noise_floor : sequence of 3 float, optional
        ``(x_m, y_m, theta_rad)``: standard deviation added in every step whatever the displacement, so that a
        car at rest still diffuses. Metres, metres, radians per step; ``MotionConfig.motion_noise_floor`` when
        omitted.

    Attributes
    ----------
    noise : tuple of 3 float
    noise_floor : tuple of 3 float
    deterministic : bool
        May be set by the filter.
    rng : numpy.random.Generator
        May be replaced by the filter (for example with a spawned stream).

    Raises
    ------
    ValueError
        If ``noise`` or ``noise_floor`` is not three non-negative finite numbers.
    """

    def __init__(
        self,
        noise: tuple | None = None,
        deterministic: bool = DEFAULTS.deterministic,
        rng: np.random.Generator | None = None,
        noise_floor: tuple | None = None,
    ) -> None:
        self.noise = DEFAULTS.motion_noise if noise is None else noise
        self.noise_floor = DEFAULTS.motion_noise_floor if noise_floor is None else noise_floor
        self.deterministic = deterministic
        self.rng = _check_generator(rng)

    @property
    def noise(self) -> tuple[float, ...]:
        """``(kx, ky, ktheta)``: noise standard deviation per unit of displacement, dimensionless."""
        return self._noise

    @noise.setter
    def noise(self, value: Iterable[float]) -> None:
        self._noise = _non_negative_numbers(value, "noise", 3)
        self._noise_array = np.array(self._noise)

    @property
    def noise_floor(self) -> tuple[float, ...]:
        """``(x_m, y_m, theta_rad)``: noise standard deviation added in every step."""
        return self._noise_floor

    @noise_floor.setter
    def noise_floor(self, value: Iterable[float]) -> None:
        self._noise_floor = _non_negative_numbers(value, "noise_floor", 3)
        self._floor_array = np.array(self._noise_floor)

    def sigma(self, odometry: npt.ArrayLike) -> np.ndarray:
        """Standard deviation of the noise for one odometry step.

        Parameters
        ----------
        odometry : ndarray, shape (3,)
            ``[dx, dy, dtheta]``, metres and radians.

        Returns
        -------
        ndarray, shape (3,)
            ``|d_i| k_i + floor_i``: metres, metres, radians.
        """
        return _sigma(_check_odometry(odometry), self._noise_array, self._floor_array)

    def evaluate(self, particles: npt.ArrayLike, odometry: npt.ArrayLike) -> np.ndarray:
        """Move the particles by one odometry step, with noise unless ``deterministic``.

        Parameters
        ----------
        particles : ndarray, shape (N, 3)
            Poses ``[x, y, theta]`` in the map frame, metres and radians. Not modified.
        odometry : ndarray, shape (3,)
            ``[dx, dy, dtheta]`` in the body frame of the previous pose, metres and radians.

        Returns
        -------
        ndarray, shape (N, 3)
            New float64 particles, headings wrapped to ``[-pi, pi)``.

        Raises
        ------
        ValueError
            If ``particles`` is not ``(N, 3)`` or ``odometry`` is not a finite ``(3,)`` vector.
        """
        particles = _check_particles(particles)
        odometry = _check_odometry(odometry)
        noisy = not self.deterministic
        normals = self.rng.standard_normal(particles.shape) if noisy else _NO_NORMALS
        moved = np.empty_like(particles)
        _move(particles, odometry, self._noise_array, self._floor_array, normals, noisy, moved)
        return moved


class OdometryMotionModel:
    """``sample_motion_model_odometry`` of Probabilistic Robotics (table 5.6), on body-frame odometry.

    The step ``[dx, dy, dtheta]`` is decomposed into a first rotation towards the direction of travel, a
    translation and a second rotation::

        rot1  = atan2(dy, dx)              (0 when the translation is below MIN_TRANSLATION_M)
        trans = sqrt(dx^2 + dy^2)
        rot2  = wrap(dtheta - rot1)

    Driving backwards (``dx < 0``) is a reverse translation rather than a half turn: ``rot1 = atan2(-dy, -dx)``
    and ``trans`` is negative, so ``rot1`` always lies in ``[-pi/2, pi/2]``. Each part is perturbed as in the book,
    with the book's arguments taken as **variances** (the standard deviations are their square roots)::

        rot1'  = rot1  - N(0, var = a1 rot1^2 + a2 trans^2)
        trans' = trans - N(0, var = a3 trans^2 + a4 rot1^2 + a4 rot2^2)
        rot2'  = rot2  - N(0, var = a1 rot2^2 + a2 trans^2)

    and recomposed: ``x' = x + trans' cos(t + rot1')``, ``y' = y + trans' sin(t + rot1')``,
    ``t' = wrap(t + rot1' + rot2')``. Without noise this is exactly the lab's composition of the odometry.

    Parameters
    ----------
    alphas : sequence of 4 float, optional
        ``(a1, a2, a3, a4)``: a1 rad^2/rad^2 (rotation from rotation), a2 rad^2/m^2 (rotation from
        translation), a3 m^2/m^2 (translation from translation), a4 m^2/rad^2 (translation from rotation);
        ``MotionConfig.odometry_alphas`` when omitted.
    deterministic : bool, optional
        If True, no noise is drawn.
    rng : numpy.random.Generator, optional
        Source of every draw; ``None`` means ``np.random.default_rng()`` (unseeded).

    Attributes
    ----------
    alphas : tuple of 4 float
    deterministic : bool
        May be set by the filter.
    rng : numpy.random.Generator
        May be replaced by the filter.

    Raises
    ------
    ValueError
        If ``alphas`` is not four non-negative finite numbers.
    """

    def __init__(
        self,
        alphas: tuple | None = None,
        deterministic: bool = DEFAULTS.deterministic,
        rng: np.random.Generator | None = None,
    ) -> None:
        self.alphas = DEFAULTS.odometry_alphas if alphas is None else alphas
        self.deterministic = deterministic
        self.rng = _check_generator(rng)

    @property
    def alphas(self) -> tuple[float, ...]:
        """``(a1, a2, a3, a4)``, the book's noise parameters (variance coefficients)."""
        return self._alphas

    @alphas.setter
    def alphas(self, value: Iterable[float]) -> None:
        self._alphas = _non_negative_numbers(value, "alphas", 4)

    @staticmethod
    def decompose(odometry: npt.ArrayLike) -> tuple[float, float, float]:
        """Split body-frame odometry into ``(rot1, trans, rot2)``.

        Parameters
        ----------
        odometry : ndarray, shape (3,)
            ``[dx, dy, dtheta]``, metres and radians.

        Returns
        -------
        tuple of 3 float
            ``rot1`` in ``[-pi/2, pi/2]`` (rad), ``trans`` (m, negative when reversing), ``rot2`` wrapped (rad).
        """
        dx, dy, dtheta = (float(v) for v in _check_odometry(odometry))
        trans = math.hypot(dx, dy)
        if trans < MIN_TRANSLATION_M:
            rot1, trans = 0.0, 0.0
        elif dx < 0.0:
            rot1, trans = math.atan2(-dy, -dx), -trans
        else:
            rot1 = math.atan2(dy, dx)
        return rot1, trans, wrap_angle(dtheta - rot1)

    def _part_stds(self, rot1: float, trans: float, rot2: float) -> np.ndarray:
        """The standard deviations of the noise on ``(rot1, trans, rot2)``: rad, m, rad."""
        a1, a2, a3, a4 = self._alphas
        return np.sqrt(
            [
                a1 * rot1**2 + a2 * trans**2,
                a3 * trans**2 + a4 * rot1**2 + a4 * rot2**2,
                a1 * rot2**2 + a2 * trans**2,
            ]
        )

    def sigma(self, odometry: npt.ArrayLike) -> np.ndarray:
        """Standard deviation of the noise for one odometry step on the body frame's axes: the translation's along
        the direction of travel, the first rotation's times the noisy distance across it, and the two rotations'
        together on the heading (to first order in the first rotation).

        Parameters
        ----------
        odometry : ndarray, shape (3,)
            ``[dx, dy, dtheta]``, metres and radians.

        Returns
        -------
        ndarray, shape (3,)
            ``[std_trans, std_rot1 hypot(trans, std_trans), hypot(std_rot1, std_rot2)]``: metres, metres, radians.
        """
        rot1, trans, rot2 = self.decompose(odometry)
        std_rot1, std_trans, std_rot2 = self._part_stds(rot1, trans, rot2)
        return np.array([std_trans, std_rot1 * math.hypot(trans, std_trans), math.hypot(std_rot1, std_rot2)])

    def evaluate(self, particles: npt.ArrayLike, odometry: npt.ArrayLike) -> np.ndarray:
        """Move the particles by one odometry step; the contract of :meth:`MotionModel.evaluate`."""
        particles = _check_particles(particles)
        rot1, trans, rot2 = self.decompose(odometry)
        n = particles.shape[0]
        if self.deterministic:
            rot1_hat = np.full(n, rot1)
            trans_hat = np.full(n, trans)
            rot2_hat = np.full(n, rot2)
        else:
            noise = self.rng.standard_normal((n, 3)) * self._part_stds(rot1, trans, rot2)
            rot1_hat = rot1 - noise[:, 0]
            trans_hat = trans - noise[:, 1]
            rot2_hat = rot2 - noise[:, 2]
        heading = particles[:, 2] + rot1_hat
        moved = np.empty_like(particles)
        moved[:, 0] = particles[:, 0] + trans_hat * np.cos(heading)
        moved[:, 1] = particles[:, 1] + trans_hat * np.sin(heading)
        moved[:, 2] = wrap_angle(heading + rot2_hat)
        return moved


AnyMotionModel = MotionModel | OdometryMotionModel


def motion_model_from_config(config: MotionConfig, rng: np.random.Generator | None = None) -> AnyMotionModel:
    """The motion model ``config.motion_model`` names, with the config's noise and ``rng``."""
    if config.motion_model == "odometry":
        return OdometryMotionModel(config.odometry_alphas, deterministic=config.deterministic, rng=rng)
    return MotionModel(
        config.motion_noise, deterministic=config.deterministic, rng=rng, noise_floor=config.motion_noise_floor
    )
