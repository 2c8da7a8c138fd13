"""Run metrics from a time series: error against the ground truth, convergence, and recovery from disturbances.

All functions are pure: arrays in, numbers out. :func:`episode_metrics` gathers them into the dictionary written as
``metrics.json``.

The convergence rate is the seed report's: the convergence percentage (particles within 0.1 m of their mean) dips
when a disturbance scatters the cloud; for each dip, the slope from its lowest point to its first return to 100 %
is a rate in %/s, and the rate of the run is their average. Dips shallower than :data:`DIP_MIN_DEPTH_PCT` are the
filter's everyday jitter, not a scattering, and are not counted.
"""

from __future__ import annotations

import math

import numpy as np

LOST_ERROR_M = 0.5
"""The filter is lost when its position error stays above this ..."""
LOST_DURATION_S = 1.0
"""... for longer than this."""
RECONVERGED_ERROR_M = 0.2
"""After a disturbance, the filter has reconverged when its position error is below this ..."""
RECONVERGED_HOLD_S = 1.0
"""... and stays below it for this long (or until the run ends)."""
DIP_MIN_DEPTH_PCT = 10.0
"""Convergence dips shallower than this many percentage points are not counted in the convergence rate."""
FULL_PCT = 100.0 - 1e-9


def rmse(values):
    """Root mean square of ``values`` ``(T,)``; NaN for none."""
    values = np.asarray(values, dtype=float)
    return float(np.sqrt(np.mean(values**2))) if values.size else math.nan


def convergence_dips(t, convergence_pct, min_depth=DIP_MIN_DEPTH_PCT):
    """The dips of the convergence percentage that return to 100 %.

    A dip is a maximal stretch of samples below 100 %, preceded by a sample at 100 % (so the start of a run,
    before the filter first converges, is not a dip) and ended by one.

    Parameters
    ----------
    t, convergence_pct : ndarray, shape (T,)
        Times (s) and convergence percentages.
    min_depth : float
        Dips whose lowest point is less than this many points below 100 are ignored.

    Returns
    -------
    list of tuple
        ``(t_lowest, lowest_pct, t_return)`` per dip, in time order; the lowest point is the last sample at the
        minimum, the return the first sample back at 100 %.
    """
    t = np.asarray(t, dtype=float)
    c = np.asarray(convergence_pct, dtype=float)
    full = c >= FULL_PCT
    dips = []
    i = int(np.argmax(full)) if full.any() else len(c)
    while i < len(c):
        start = i + int(np.argmax(~full[i:])) if (~full[i:]).any() else len(c)
        if start >= len(c):
            break
        end = start + int(np.argmax(full[start:])) if full[start:].any() else len(c)
        if end >= len(c):
            break  # still down when the run ends: no return to measure
        segment = c[start:end]
        lowest = start + len(segment) - 1 - int(np.argmin(segment[::-1]))
        if 100.0 - c[lowest] >= min_depth:
            dips.append((float(t[lowest]), float(c[lowest]), float(t[end])))
        i = end
    return dips


def convergence_slopes(t, convergence_pct, min_depth=DIP_MIN_DEPTH_PCT):
    """The slope, %/s, from the lowest point of each dip to its return to 100 %, in the order of the dips."""
    return [(100.0 - low) / (back - t_low) for t_low, low, back in convergence_dips(t, convergence_pct, min_depth)]


def convergence_rate(t, convergence_pct, min_depth=DIP_MIN_DEPTH_PCT):
    """Average of :func:`convergence_slopes`, %/s (NaN without dips)."""
    slopes = convergence_slopes(t, convergence_pct, min_depth)
    return float(np.mean(slopes)) if slopes else math.nan


def longest_run_above(t, values, threshold):
    """Longest time (s) that ``values`` stays above ``threshold``, measured between samples."""
    t = np.asarray(t, dtype=float)
    above = np.asarray(values, dtype=float) > threshold
    longest, start = 0.0, None
    for i, flag in enumerate(above):
        if flag and start is None:
            start = t[i]
        elif not flag and start is not None:
            longest = max(longest, t[i] - start)
            start = None
    if start is not None:
        longest = max(longest, t[-1] - start)
    return float(longest)


def time_above_pct(t, values, threshold):
    """Percentage of the time from the first to the last sample that ``values`` is above ``threshold``.

    Each sample holds until the next one, so the interval after a sample above the threshold counts as above.
    """
    t = np.asarray(t, dtype=float)
    if t.size < 2 or t[-1] <= t[0]:
        return 100.0 * float(np.mean(np.asarray(values, dtype=float) > threshold))
    above = np.asarray(values, dtype=float)[:-1] > threshold
    return float(100.0 * np.sum(np.diff(t)[above]) / (t[-1] - t[0]))


def path_length(x, y):
    """Length of the polyline through the finite ``(x, y)`` points, m."""
    points = np.column_stack([np.asarray(x, dtype=float), np.asarray(y, dtype=float)])
    points = points[np.all(np.isfinite(points), axis=1)]
    return float(np.sum(np.hypot(*np.diff(points, axis=0).T))) if len(points) > 1 else 0.0


def reconvergence_time(t, error_xy, start, threshold=RECONVERGED_ERROR_M, hold=RECONVERGED_HOLD_S):
    """Seconds from ``start`` until the error is below ``threshold`` and stays there ``hold`` s (or to the end).

    Returns 0.0 if the error never left the threshold, and None if it never came back.
    """
    t = np.asarray(t, dtype=float)
    below = np.asarray(error_xy, dtype=float) < threshold
    after = np.flatnonzero(t >= start)
    for i in after:
        if not below[i]:
            continue
        window = (t >= t[i]) & (t <= t[i] + hold)
        if below[window].all() and (t[i] + hold <= t[-1] or below[i:].all()):
            return float(max(t[i] - start, 0.0))
    return None


def episode_metrics(timeseries, disturbances, collisions, sim_s, wall_s):
    """The ``metrics.json`` dictionary of a run.

    The error metrics use the scans with a ground truth (all of a simulated run's; those of a bag that has a
    reference pose topic) and are None without any.

    Parameters
    ----------
    timeseries : mapping of str to ndarray, shape (T,)
        The runner's columns (``t``, ``error_xy_m``, ``error_theta_deg``, ``convergence_pct``, ...).
    disturbances : list of dict
        ``{"kind", "start_s", "end_s"}``.
    collisions : list of dict
    sim_s, wall_s : float
        Simulated and wall time of the closed loop, s.
    """
    t = np.asarray(timeseries["t"], dtype=float)
    error = np.asarray(timeseries["error_xy_m"], dtype=float)
    heading = np.asarray(timeseries["error_theta_deg"], dtype=float)
    convergence = np.asarray(timeseries["convergence_pct"], dtype=float)
    if t.size == 0:
        raise ValueError("the run has no scans: nothing to measure")
    metrics = _error_metrics(t, error, heading, disturbances)
    metrics.update(
        {
            "true_path_m": path_length(timeseries["true_x"], timeseries["true_y"]),
            "mean_convergence_pct": float(convergence.mean()),
            "convergence_rate_pct_per_s": convergence_rate(t, convergence),
            "convergence_dips": len(convergence_dips(t, convergence)),
        }
    )
    return {
        **metrics,
        "collisions": len(collisions),
        "sim_s": float(sim_s),
        "wall_s": float(wall_s),
        "realtime_factor": float(sim_s / wall_s) if wall_s > 0 else math.inf,
    }


def _error_metrics(t, error, heading, disturbances):
    """The metrics against the ground truth, over the scans that have one (all None when none has: a bag)."""
    known = np.isfinite(error)
    names = ("rmse_xy_m", "rmse_theta_deg", "p95_xy_m", "max_xy_m", "final_xy_m", "reconvergence_s", "lost", "lost_pct")
    if not known.any():
        return {**dict.fromkeys(names), "longest_lost_s": None}
    t, error, heading = t[known], error[known], heading[known]
    lost_for = longest_run_above(t, error, LOST_ERROR_M)
    return {
        "rmse_xy_m": rmse(error),
        "rmse_theta_deg": rmse(heading),
        "p95_xy_m": float(np.percentile(error, 95)),
        "max_xy_m": float(error.max()),
        "final_xy_m": float(error[-1]),
        "reconvergence_s": [
            {"kind": d["kind"], "start_s": d["start_s"], "seconds": reconvergence_time(t, error, d["start_s"])}
            for d in disturbances
        ],
        "lost": bool(lost_for > LOST_DURATION_S),
        "longest_lost_s": lost_for,
        "lost_pct": time_above_pct(t, error, LOST_ERROR_M),
    }
