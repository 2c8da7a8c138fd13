"""Run metrics from a time series: error against the ground truth, convergence, and recovery from disturbances.

All functions are pure: arrays in, numbers out. :func:`episode_metrics` gathers them into the dictionary written as
``metrics.json``.

The convergence rate is the seed report's: the convergence percentage (particles within 0.1 m of their mean) dips
when a disturbance scatters the cloud; for each dip, the slope from its lowest point to its first return to 100 %
is a rate in %/s, and the rate of the run is their average. Dips shallower than :data:`DIP_MIN_DEPTH_PCT` are the
filter's everyday jitter, not a scattering, and are not counted.

The lost detector is scored against the truth: the filter *is* lost while its position error is above
:data:`LOST_ERROR_M`, and *says* it is lost while the time series' ``lost_detected`` column is 1. The detection
recall is the share of the lost time it says so, the false alarm rate the share of the tracking time it says so,
and the detection delay the time from losing the pose to the first flag. Every share is of time, each sample
holding until the next one (as in :func:`time_above_pct`); samples without a ground truth are left out. A run
whose time series has no ``lost_detected`` column gets NaN for all three.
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
FLAG_THRESHOLD = 0.5
"""A ``lost_detected`` value above this is a flag (the column holds 0 or 1)."""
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


def _held_durations(t):
    """How long each sample holds, s: until the next sample (the last one holds for 0 s)."""
    t = np.asarray(t, dtype=float)
    return np.append(np.diff(t), 0.0) if t.size else np.zeros(0)


def _lost_and_flagged(t, error_xy, lost_detected, lost_error):
    """``(t, durations, lost, flagged)`` over the samples with a ground truth; None without a detector column."""
    if lost_detected is None:
        return None
    t = np.asarray(t, dtype=float)
    error = np.asarray(error_xy, dtype=float)
    flags = np.asarray(lost_detected, dtype=float)
    if flags.shape != t.shape or error.shape != t.shape:
        raise ValueError(f"t, error_xy and lost_detected differ in shape: {t.shape}, {error.shape}, {flags.shape}")
    durations = _held_durations(t)
    known = np.isfinite(error)
    return t[known], durations[known], error[known] > lost_error, flags[known] > FLAG_THRESHOLD


def detection_recall(t, error_xy, lost_detected, lost_error=LOST_ERROR_M):
    """Percentage of the time the filter is lost during which its lost detector says so.

    Parameters
    ----------
    t : array_like, shape (T,)
        Sample times, s, increasing. Each sample holds until the next one.
    error_xy : array_like, shape (T,)
        Position error of the estimate, m (NaN where there is no ground truth: left out).
    lost_detected : array_like of 0 or 1, shape (T,), or None
        The lost detector's flag at each sample; None when the run has no such column.
    lost_error : float
        The filter is lost while ``error_xy`` is above this, m.

    Returns
    -------
    float
        %, in ``[0, 100]``; NaN without a detector column or when the filter is never lost.
    """
    split = _lost_and_flagged(t, error_xy, lost_detected, lost_error)
    if split is None:
        return math.nan
    _, durations, lost, flagged = split
    lost_time = float(np.sum(durations[lost]))
    return 100.0 * float(np.sum(durations[lost & flagged])) / lost_time if lost_time > 0 else math.nan


def false_alarm_pct(t, error_xy, lost_detected, lost_error=LOST_ERROR_M):
    """Percentage of the time the filter is tracking (error at or below ``lost_error``) that it says it is lost.

    Parameters are those of :func:`detection_recall`.

    Returns
    -------
    float
        %, in ``[0, 100]``; NaN without a detector column or when the filter never tracks.
    """
    split = _lost_and_flagged(t, error_xy, lost_detected, lost_error)
    if split is None:
        return math.nan
    _, durations, lost, flagged = split
    tracking_time = float(np.sum(durations[~lost]))
    return 100.0 * float(np.sum(durations[~lost & flagged])) / tracking_time if tracking_time > 0 else math.nan


def _stretches(flags):
    """``(first, last)`` indices, inclusive, of each run of consecutive true values of ``flags``, in order."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], np.asarray(flags, dtype=np.int8), [0]])))
    return [(int(first), int(end) - 1) for first, end in zip(edges[::2], edges[1::2], strict=True)]


def detection_delays(t, error_xy, lost_detected, lost_error=LOST_ERROR_M):
    """Per lost episode, the time from its first lost sample to the first flag in it, s (0 if already flagged).

    Parameters are those of :func:`detection_recall`.

    Returns
    -------
    list of float or None
        One per lost episode (a stretch of consecutive samples above ``lost_error``; samples without a ground
        truth are skipped), in time order; None for an episode the detector never flags (a flag after the filter
        has recovered is a false alarm, not a late detection). Empty without a detector column.
    """
    split = _lost_and_flagged(t, error_xy, lost_detected, lost_error)
    if split is None:
        return []
    times, _, lost, flagged = split
    delays = []
    for first, last in _stretches(lost):
        hits = np.flatnonzero(flagged[first : last + 1])
        delays.append(float(times[first + hits[0]] - times[first]) if hits.size else None)
    return delays


def detection_delay(t, error_xy, lost_detected, lost_error=LOST_ERROR_M):
    """Mean of :func:`detection_delays` over the episodes that were flagged, s; NaN if none was."""
    found = [d for d in detection_delays(t, error_xy, lost_detected, lost_error) if d is not None]
    return float(np.mean(found)) if found else math.nan


def relocalisation_time(t, error_xy, end_s, threshold=RECONVERGED_ERROR_M, hold=RECONVERGED_HOLD_S):
    """Seconds from the end of a kidnap until the error is below ``threshold`` and stays there for ``hold``.

    Parameters
    ----------
    t, error_xy : array_like, shape (T,)
        s and m.
    end_s : float
        When the kidnap ended (the car was put down), s.
    threshold : float
        m.
    hold : float
        s; a run that ends below the threshold sooner than ``hold`` after it got there counts as relocalised.

    Returns
    -------
    float
        s, 0.0 if the error never rose above the threshold; NaN if it never came back below it for ``hold``.
    """
    seconds = reconvergence_time(t, error_xy, end_s, threshold, hold)
    return math.nan if seconds is None else seconds


def time_weighted_mean(t, values, mask=None):
    """Mean of ``values`` over time, each sample holding until the next, over the samples where ``mask`` is true.

    Parameters
    ----------
    t, values : array_like, shape (T,)
        s, and the quantity (NaN samples are left out).
    mask : array_like of bool, shape (T,), optional
        Which samples count (all by default).

    Returns
    -------
    float
        In the unit of ``values``; NaN when no time counts. A single sample is its own mean.
    """
    t = np.asarray(t, dtype=float)
    values = np.asarray(values, dtype=float)
    keep = np.isfinite(values) if mask is None else np.isfinite(values) & np.asarray(mask, dtype=bool)
    if t.size == 1:
        return float(values[0]) if keep[0] else math.nan
    weights = _held_durations(t)[keep]
    if not weights.sum() > 0:
        return math.nan
    return float(np.sum(weights * values[keep]) / weights.sum())


def detection_metrics(timeseries):
    """The lost detector's metrics of a run, from its time-series columns (NaN where a column is missing).

    Parameters
    ----------
    timeseries : mapping of str to ndarray, shape (T,)
        ``t`` and ``error_xy_m``; the detector's ``health`` (in ``[0, 1]``) and ``lost_detected`` (0 or 1) and the
        filter's ``num_particles`` when the run recorded them.

    Returns
    -------
    dict
        ``detection_recall_pct``, ``false_alarm_pct`` (%), ``detection_delay_s`` (s), ``lost_episodes`` and
        ``missed_episodes`` (counts, None without a detector column), ``health_tracking`` and ``health_lost``
        (time-weighted mean health while tracking and while lost) and ``mean_num_particles``.
    """
    t = np.asarray(timeseries["t"], dtype=float)
    error = np.asarray(timeseries["error_xy_m"], dtype=float)
    flags = timeseries.get("lost_detected")
    delays = detection_delays(t, error, flags)
    health = timeseries.get("health")
    particles = timeseries.get("num_particles")
    if health is None:
        health_tracking = health_lost = math.nan
    else:
        health_tracking = time_weighted_mean(t, health, np.isfinite(error) & (error <= LOST_ERROR_M))
        health_lost = time_weighted_mean(t, health, np.isfinite(error) & (error > LOST_ERROR_M))
    return {
        "detection_recall_pct": detection_recall(t, error, flags),
        "false_alarm_pct": false_alarm_pct(t, error, flags),
        "detection_delay_s": detection_delay(t, error, flags),
        "lost_episodes": None if flags is None else len(delays),
        "missed_episodes": None if flags is None else sum(d is None for d in delays),
        "health_tracking": health_tracking,
        "health_lost": health_lost,
        "mean_num_particles": math.nan if particles is None else time_weighted_mean(t, particles),
    }


def episode_metrics(timeseries, disturbances, collisions, sim_s, wall_s):
    """The ``metrics.json`` dictionary of a run.

    The error metrics use the scans with a ground truth (all of a simulated run's; those of a bag that has a
    reference pose topic) and are None without any.

    Parameters
    ----------
    timeseries : mapping of str to ndarray, shape (T,)
        The runner's columns (``t``, ``error_xy_m``, ``error_theta_deg``, ``convergence_pct``, ...; the lost
        detector's ``health`` and ``lost_detected`` and ``num_particles`` when present, see
        :func:`detection_metrics`).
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
            **detection_metrics(timeseries),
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
    kidnaps = [d for d in disturbances if d["kind"] == "kidnap"]
    if not known.any():
        return {**dict.fromkeys(names), "longest_lost_s": None, "kidnaps": len(kidnaps), "relocalisation_s": None}
    t, error, heading = t[known], error[known], heading[known]
    lost_for = longest_run_above(t, error, LOST_ERROR_M)
    relocalisations = [relocalisation_time(t, error, d["end_s"]) for d in kidnaps]
    slowest = max(relocalisations) if relocalisations and not np.isnan(relocalisations).any() else math.nan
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
        "kidnaps": len(kidnaps),
        "relocalisation_s": slowest,  # the slowest; NaN if one never happened, or without a kidnap (see kidnaps)
    }
