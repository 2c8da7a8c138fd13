"""Resamplers: pure functions from particle weights to the indices of the particles that survive.

Every resampler has the signature ``fn(weights, rng, count=None) -> ndarray of int64, shape (count,)``: weights
``(N,)`` are non-negative (normalised inside), ``rng`` is the ``numpy.random.Generator`` of every draw and
``count`` defaults to ``N``. Each places ``count`` positions in ``[0, 1)`` and returns, for each, the index of the
particle whose slice of the cumulative weight contains it (``np.searchsorted``), so a zero-weight particle is
never chosen.

- :func:`systematic`: one uniform offset, ``count`` evenly spaced positions (lowest variance; each particle is
  drawn ``floor(count w)`` or ``ceil(count w)`` times).
- :func:`stratified`: one uniform position in each of ``count`` equal strata.
- :func:`multinomial`: ``count`` independent draws, the lab's "sample with replacement".
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
import numpy.typing as npt

from localization.settings import check_settings, setting


def scaled_weights(weights: npt.ArrayLike) -> np.ndarray:
    """The weights as float64 divided by the largest, after checking them.

    Raises
    ------
    ValueError
        If the weights are not a non-empty 1-D array of finite non-negative numbers with a positive sum.
    """
    w = np.asarray(weights, dtype=float)
    if w.ndim != 1 or w.size == 0:
        raise ValueError(f"weights must be a non-empty 1-D array, got shape {w.shape}")
    peak, lowest = w.max(), w.min()  # NaN or inf in w shows in one of the two
    if not (np.isfinite(peak) and np.isfinite(lowest)):
        raise ValueError("weights must be finite: they contain NaN or inf")
    if lowest < 0.0:
        raise ValueError(f"weights must be non-negative: the smallest is {lowest!r}")
    if peak <= 0.0:
        raise ValueError("weights sum to zero: no particle can be drawn")
    # Scaling by the largest weight keeps the sum finite for huge weights and exact for subnormal ones.
    return w / peak


def _cumulative(weights: npt.ArrayLike) -> tuple[np.ndarray, int]:
    """Normalised cumulative weights (exactly 1 from the last positive weight on) and that last index."""
    w = scaled_weights(weights)
    cumulative = np.cumsum(w)
    last = int(np.flatnonzero(w)[-1])
    # x / x == 1 exactly, so every entry from the last positive weight on is exactly 1.
    cumulative /= cumulative[-1]
    return cumulative, last


def _count(weights: np.ndarray, count: int | None) -> int:
    n = len(weights) if count is None else count
    if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 0:
        raise ValueError(f"count must be a non-negative integer or None, got {count!r}")
    return int(n)


@numba.njit(cache=True)
def _select_sorted(weights: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """Indices for non-decreasing positions in ``[0, 1)`` of the weights' total, by one merge pass.

    Walks the cumulative weight alongside the positions (what ``searchsorted`` does, in O(N) and without the
    cumulative array); a position at or past the total, by rounding, goes to the last positive weight.
    """
    total = 0.0
    last = 0
    for i in range(weights.shape[0]):
        total += weights[i]
        if weights[i] > 0.0:
            last = i
    indices = np.empty(positions.shape[0], dtype=np.int64)
    i = 0
    upper = weights[0]
    for k in range(positions.shape[0]):
        target = positions[k] * total
        while upper <= target and i < last:
            i += 1
            upper += weights[i]
        indices[k] = i
    return indices


def _select(cumulative: np.ndarray, last: int, positions: np.ndarray) -> np.ndarray:
    """Index of the slice of ``cumulative`` holding each position in ``[0, 1)``."""
    indices = np.searchsorted(cumulative, positions, side="right")
    # A position that rounded up to 1.0 belongs to the last particle with weight, not past the end.
    return np.minimum(indices, last).astype(np.int64)


def systematic(weights: npt.ArrayLike, rng: np.random.Generator, count: int | None = None) -> np.ndarray:
    """Systematic resampling: positions ``(u + k) / count`` for one uniform ``u`` in ``[0, 1)``.

    Parameters
    ----------
    weights : array_like, shape (N,)
        Non-negative finite weights with a positive sum; need not be normalised.
    rng : numpy.random.Generator
        Draws the one offset ``u``.
    count : int, optional
        Number of indices to return; ``N`` by default.

    Returns
    -------
    ndarray of int64, shape (count,)
        Indices into ``weights``, non-decreasing.

    Raises
    ------
    ValueError
        On empty, negative, NaN or infinite weights, weights summing to zero, or a bad ``count``.
    """
    scaled = scaled_weights(weights)
    n = _count(scaled, count)
    positions = (rng.random() + np.arange(n)) / n
    return _select_sorted(scaled, positions)


def stratified(weights: npt.ArrayLike, rng: np.random.Generator, count: int | None = None) -> np.ndarray:
    """Stratified resampling: one uniform position in each stratum ``[k / count, (k + 1) / count)``.

    Parameters
    ----------
    weights : array_like, shape (N,)
        Non-negative finite weights with a positive sum; need not be normalised.
    rng : numpy.random.Generator
        Draws one uniform per stratum.
    count : int, optional
        Number of indices to return; ``N`` by default.

    Returns
    -------
    ndarray of int64, shape (count,)
        Indices into ``weights``, non-decreasing.

    Raises
    ------
    ValueError
        On empty, negative, NaN or infinite weights, weights summing to zero, or a bad ``count``.
    """
    scaled = scaled_weights(weights)
    n = _count(scaled, count)
    positions = (rng.random(n) + np.arange(n)) / n
    return _select_sorted(scaled, positions)


def multinomial(weights: npt.ArrayLike, rng: np.random.Generator, count: int | None = None) -> np.ndarray:
    """Multinomial resampling: ``count`` independent draws with replacement, index ``i`` with probability ``w_i``.

    Parameters
    ----------
    weights : array_like, shape (N,)
        Non-negative finite weights with a positive sum; need not be normalised.
    rng : numpy.random.Generator
        Draws one uniform per index.
    count : int, optional
        Number of indices to return; ``N`` by default.

    Returns
    -------
    ndarray of int64, shape (count,)
        Indices into ``weights``, in draw order.

    Raises
    ------
    ValueError
        On empty, negative, NaN or infinite weights, weights summing to zero, or a bad ``count``.
    """
    cumulative, last = _cumulative(weights)
    n = _count(cumulative, count)
    return _select(cumulative, last, rng.random(n))


RESAMPLERS = {"systematic": systematic, "stratified": stratified, "multinomial": multinomial}
RESAMPLE_POLICIES = ("always", "ess")
"""When the filter resamples: after every scan (the lab's), or when the effective sample size is low."""


@dataclass(frozen=True)
class ResamplingConfig:
    """How and when the particle filter resamples."""

    resampler: str = setting("systematic", f"resampler: {', '.join(RESAMPLERS)}", choices=tuple(RESAMPLERS))
    resample_when: str = setting(
        "always", "resample on every scan (always) or when the ESS is low (ess)", choices=RESAMPLE_POLICIES
    )
    ess_threshold: float = setting(
        0.5, "with resample_when=ess: resample below this fraction of num_particles", above=0.0, maximum=1.0
    )

    def __post_init__(self) -> None:
        check_settings(self)


def effective_sample_size(weights: npt.ArrayLike) -> float:
    """Effective sample size ``1 / sum(w_i^2)`` of the normalised weights.

    Parameters
    ----------
    weights : array_like, shape (N,)
        Non-negative finite weights with a positive sum; need not be normalised.

    Returns
    -------
    float
        In ``[1, N]``: ``N`` for uniform weights, 1 when one particle holds all the weight.

    Raises
    ------
    ValueError
        On empty, negative, NaN or infinite weights, or weights summing to zero.
    """
    w = scaled_weights(weights)
    w /= w.sum()
    return float(1.0 / np.sum(w * w))
