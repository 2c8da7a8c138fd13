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


@numba.njit(cache=True)
def _kld_count(
    draws: np.ndarray, bin_xy: float, bin_theta: float, err: float, z: float, min_count: int, max_count: int
) -> int:
    occupied = set()
    limit = min(max_count, draws.shape[0])
    for i in range(limit):
        # One int64 per bin: 21 bits for each of x and y (offset to be non-negative: 2^20 bins either way of the
        # origin, 500 km at 0.5 m) and the heading bin below them.
        ix = np.int64(math.floor(draws[i, 0] / bin_xy)) + _BIN_OFFSET
        iy = np.int64(math.floor(draws[i, 1] / bin_xy)) + _BIN_OFFSET
        it = np.int64(math.floor((draws[i, 2] + math.pi) / bin_theta))
        occupied.add((ix << 42) | (iy << 21) | it)
        n = i + 1
        if n >= min_count and n >= kld_bound(len(occupied), err, z):
            return n
    return limit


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
