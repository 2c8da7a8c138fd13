"""KLD sampling (Fox 2003): as many particles as the belief's spread needs, between a minimum and a maximum.

At each resampling the particles are drawn one at a time. Each draw falls in a bin of ``kld_bin_xy`` x
``kld_bin_xy`` m x ``kld_bin_theta`` rad; with ``k`` bins occupied so far, drawing stops at the first count ``n``
with

    n >= (k - 1) / (2 kld_err) * (1 - 2 / (9 (k - 1)) + sqrt(2 / (9 (k - 1))) kld_z) ** 3,

the Wilson-Hilferty approximation of the chi-square quantile that bounds, with probability given by ``kld_z``, the
Kullback-Leibler distance between the sample-based belief and the true one by ``kld_err``; never fewer than
``min_particles``, never more than ``max_particles``. A tight cloud on a tracked pose occupies a few bins and needs
few particles; a cloud spread over the map after a kidnapping occupies thousands and gets the maximum.

``kld_z`` enters the bound as nav2 amcl uses its ``pf_z``: the number itself (nav2's default 0.99), not converted
to a normal quantile; the names and defaults follow nav2 amcl (``min_particles``, ``max_particles``, ``pf_err``,
``pf_z``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from localization.resampling import scaled_weights
from localization.settings import check_settings, setting


@dataclass(frozen=True)
class KldConfig:
    """Whether the particle count adapts (KLD sampling), and its bounds and bins."""

    kld_sampling: bool = setting(True, "adapt the particle count to the belief's spread at each resampling (KLD)")
    min_particles: int = setting(200, "KLD sampling: fewest particles", "particles", minimum=1)
    max_particles: int = setting(5000, "KLD sampling: most particles", "particles", minimum=1)
    kld_err: float = setting(0.05, "KLD sampling: bound on the Kullback-Leibler distance (nav2's pf_err)", above=0.0)
    kld_z: float = setting(0.99, "KLD sampling: the bound's normal quantile, used as nav2 uses pf_z", above=0.0)
    kld_bin_xy: float = setting(0.5, "KLD sampling: bin side in x and y", "m", above=0.0)
    kld_bin_theta: float = setting(math.radians(10.0), "KLD sampling: bin width in heading", "rad", above=0.0)

    def __post_init__(self) -> None:
        check_settings(self)
        if not self.min_particles <= self.max_particles:
            raise ValueError(
                f"min_particles, max_particles: expected min_particles <= max_particles, got {self.min_particles}, "
                f"{self.max_particles}"
            )


@numba.njit(cache=True)
def kld_bound(bins: int, err: float, z: float) -> float:
    """Particles needed for ``bins`` occupied bins (the module's formula); 0 for fewer than 2 bins."""
    if bins < 2:
        return 0.0
    a = 2.0 / (9.0 * (bins - 1))
    return (bins - 1) / (2.0 * err) * (1.0 - a + math.sqrt(a) * z) ** 3


_BIN_OFFSET = 1 << 20


@numba.njit(cache=True, inline="always")
def _bin_key(x: float, y: float, theta: float, bin_xy: float, bin_theta: float) -> int:
    """One int64 per bin: 21 bits for each of x and y (offset to be non-negative: 2^20 bins either way of the
    origin, 500 km at 0.5 m) and the heading bin below them."""
    ix = np.int64(math.floor(x / bin_xy)) + _BIN_OFFSET
    iy = np.int64(math.floor(y / bin_xy)) + _BIN_OFFSET
    it = np.int64(math.floor((theta + math.pi) / bin_theta))
    return (ix << 42) | (iy << 21) | it


@numba.njit(cache=True)
def _kld_count(
    draws: np.ndarray, bin_xy: float, bin_theta: float, err: float, z: float, min_count: int, max_count: int
) -> int:
    occupied = set()
    limit = min(max_count, draws.shape[0])
    for i in range(limit):
        occupied.add(_bin_key(draws[i, 0], draws[i, 1], draws[i, 2], bin_xy, bin_theta))
        n = i + 1
        if n >= min_count and n >= kld_bound(len(occupied), err, z):
            return n
    return limit


@numba.njit(cache=True)
def _kld_systematic(
    weights: np.ndarray,
    offset: float,
    uniforms: np.ndarray,
    particles: np.ndarray,
    bin_xy: float,
    bin_theta: float,
    err: float,
    z: float,
    min_count: int,
    out: np.ndarray,
) -> int:
    count = out.shape[0]
    cumulative = np.empty(weights.shape[0])
    total = 0.0
    last = 0
    for i in range(weights.shape[0]):  # the running sum systematic resampling walks, so the same bits
        total += weights[i]
        cumulative[i] = total
        if weights[i] > 0.0:
            last = i
    positions = np.arange(count)
    occupied = set()
    for i in range(count):
        # A partial Fisher-Yates shuffle: position i of a uniformly random order of the count positions.
        j = i + min(int(uniforms[i] * (count - i)), count - i - 1)
        positions[i], positions[j] = positions[j], positions[i]
        target = (offset + positions[i]) / count * total
        k = min(np.searchsorted(cumulative, target, side="right"), last)
        out[i] = k
        occupied.add(_bin_key(particles[k, 0], particles[k, 1], particles[k, 2], bin_xy, bin_theta))
        n = i + 1
        if n >= min_count and n >= kld_bound(len(occupied), err, z):
            return n
    return count


def kld_systematic_resample(
    weights: np.ndarray, particles: np.ndarray, rng: np.random.Generator, config: KldConfig
) -> np.ndarray:
    """Systematic resampling with KLD sampling's count, at the cost of the particles kept.

    The draws are the ``max_particles`` positions of one systematic resampling, taken in a uniformly random
    order until the bound is met for the bins of the particles drawn so far: the same draws as
    :func:`~localization.resampling.systematic` of ``max_particles``, permuted, then cut by
    :func:`kld_sample_count`, without building the ``max_particles`` of them.

    Parameters
    ----------
    weights : ndarray, shape (N,)
        Non-negative finite weights with a positive sum.
    particles : ndarray, shape (N, 3)
        m, m, rad.
    rng : numpy.random.Generator
    config : KldConfig

    Returns
    -------
    ndarray of int64, shape (n,)
        Indices into ``particles``, in the order drawn; ``min_particles <= n <= max_particles``.
    """
    scaled = scaled_weights(weights)
    offset = rng.random()
    uniforms = rng.random(config.max_particles)
    out = np.empty(config.max_particles, dtype=np.int64)
    n = _kld_systematic(
        scaled,
        offset,
        uniforms,
        np.ascontiguousarray(particles, dtype=float),
        config.kld_bin_xy,
        config.kld_bin_theta,
        config.kld_err,
        config.kld_z,
        config.min_particles,
        out,
    )
    return out[:n]


def kld_sample_count(draws: np.ndarray, config: KldConfig) -> int:
    """How many of a sequence of draws KLD sampling keeps.

    Parameters
    ----------
    draws : ndarray, shape (M, 3)
        Particles in the order they were drawn (in random order: the count is decided on a prefix), m and rad.
    config : KldConfig

    Returns
    -------
    int
        The first count ``n`` that meets the bound for the bins of the first ``n`` draws, at least
        ``min_particles`` and at most ``min(max_particles, M)``.
    """
    draws = np.ascontiguousarray(draws, dtype=float)
    return int(
        _kld_count(
            draws,
            config.kld_bin_xy,
            config.kld_bin_theta,
            config.kld_err,
            config.kld_z,
            config.min_particles,
            config.max_particles,
        )
    )
