"""A monotonic clock for message stamps that go backwards or repeat, keeping the messages in file order.

The Intel lab log's odometry stamps are not monotonic. Of the stamps of its 13,631 odometry lines (the resets
left out, see :mod:`experiments.carmen.odometry`), 2,459 repeat the previous one (they are printed with six
significant digits, so to 10 ms past 1000 s, and many come in bursts a millisecond apart) and 629 go backwards,
by 0.36 s (median) to 0.90 s (largest). Most are one or two stamps 0.5 to 1 s late among evenly spaced ones
(``... 25.3466 25.5466 26.5081 25.9068 26.1077 ...``, lines 135 to 139), some are early; a scan takes its last
odometry line's stamp, so four scans are stamped backwards too. The file order is the order in which the odometry
was integrated (each pose continues the one before), so it is kept, and the stamps are moved as little as
possible:

1. the stamps are replaced by their least-squares isotonic fit (the pool-adjacent-violators algorithm): the
   non-decreasing sequence closest to them, which averages a late stamp with the early ones after it;
2. each run of ``m`` equal fitted times is spread evenly over the interval to the next time, but over no more than
   ``m`` typical intervals (the median positive step between the stamps), so that every message gets its own
   time, at least one nanosecond after the one before.

On the Intel log this moves a stamp by 1.17 s at most, and leaves 794 intervals under 1 ms (the log's own bursts).
Moving each backward or repeated stamp to 1 ms after the previous one instead moves none by more than 0.90 s but
squeezes the messages after each late stamp into 4,633 intervals of 1 ms; carrying each backward jump forward as an
offset shifts the end of the log by 240 s.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

NANOSECONDS = 1_000_000_000
FALLBACK_STEP_NS = 1_000_000
"""The typical interval, ns, of stamps that never increase (1 ms)."""


@dataclass(frozen=True, eq=False)
class MonotonicClock:
    """Strictly increasing times for a sequence of stamps, and how far they are from the stamps.

    Attributes
    ----------
    times_ns : ndarray of int64, shape (N,)
        Strictly increasing times, integer nanoseconds.
    backward : ndarray of int64
        Indices ``k`` whose stamp is earlier than stamp ``k - 1``.
    repeated : int
        How many stamps equal the one before.
    step_ns : int
        The typical interval of rule 2, ns: the median positive step between the stamps, or
        :data:`FALLBACK_STEP_NS` when they never increase.
    max_shift_s : float
        Largest ``|time - stamp|``, seconds.
    max_shift_index : int
        Where it is (-1 for no stamps).
    """

    times_ns: np.ndarray
    backward: np.ndarray
    repeated: int
    step_ns: int
    max_shift_s: float
    max_shift_index: int


@numba.njit(cache=True)
def _isotonic_fit(values):
    """The non-decreasing sequence closest to ``values`` in least squares (pool adjacent violators), ``(N,)``."""
    n = values.size
    level = np.empty(n)
    weight = np.empty(n, dtype=np.int64)
    blocks = 0
    for value in values:
        level[blocks] = value
        weight[blocks] = 1
        blocks += 1
        while blocks > 1 and level[blocks - 2] > level[blocks - 1]:
            merged = weight[blocks - 2] + weight[blocks - 1]
            level[blocks - 2] = (
                level[blocks - 2] * weight[blocks - 2] + level[blocks - 1] * weight[blocks - 1]
            ) / merged
            weight[blocks - 2] = merged
            blocks -= 1
    fitted = np.empty(n)
    k = 0
    for b in range(blocks):
        for _ in range(weight[b]):
            fitted[k] = level[b]
            k += 1
    return fitted


def monotonic_clock(stamps_s):
    """Strictly increasing times closest to ``stamps_s``, in their order (the rule in the module docstring).

    Parameters
    ----------
    stamps_s : array_like, shape (N,)
        Finite stamps, seconds, in file order.

    Returns
    -------
    MonotonicClock
    """
    stamps = np.asarray(stamps_s, dtype=np.float64)
    n = stamps.size
    if n == 0:
        return MonotonicClock(np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64), 0, FALLBACK_STEP_NS, 0.0, -1)
    steps = np.diff(stamps)
    typical_ns = round(float(np.median(steps[steps > 0])) * NANOSECONDS) if np.any(steps > 0) else FALLBACK_STEP_NS
    fitted = np.round(_isotonic_fit(stamps) * NANOSECONDS).astype(np.int64)
    starts = np.flatnonzero(np.r_[True, fitted[1:] != fitted[:-1]])
    lengths = np.diff(np.r_[starts, n])
    gaps = np.r_[np.diff(fitted[starts]), lengths[-1] * typical_ns]
    spans = np.minimum(gaps, lengths * typical_ns)
    run = np.repeat(np.arange(starts.size), lengths)
    position = np.arange(n) - starts[run]
    times = fitted + position * spans[run] // lengths[run]
    # At least one nanosecond apart, even where a run has fewer nanoseconds than members.
    index = np.arange(n, dtype=np.int64)
    times = np.maximum.accumulate(times - index) + index
    shift = np.abs(times / NANOSECONDS - stamps)
    where = int(np.argmax(shift))
    backward = np.flatnonzero(steps < 0) + 1
    return MonotonicClock(times, backward, int(np.sum(steps == 0)), typical_ns, float(shift[where]), where)
