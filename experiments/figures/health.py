"""The health panel of a run's time figures: does the scan agree with the map, and is the lost detector right?

The panel draws the time series' ``health`` (the share of the scan's returns within ``health_tolerance`` of the
range the map predicts from the estimate, in [0, 1]) with the lost detector's threshold, shades the spans where the
detector flags the pose (``lost_detected``), and marks in a strip under the curve the spans where the pose is truly
lost (``error_xy_m`` above :data:`experiments.metrics.LOST_ERROR_M`), so that the two can be compared at a glance.
When the particle count (``num_particles``) varies over the run it goes on a twin axis at the right.

Each span is held from its first sample to the sample after its last
(:func:`~experiments.figures.time_axis.held_intervals`), as the detection metrics count time. The shaded spans are
one collection with ``gid="lost-detected"``, the strip one with ``gid="truly-lost"``; the health curve has
``gid="health"``.
"""

from __future__ import annotations

import numpy as np

from experiments.figures.style import (
    LOST_FLAGGED,
    PARTICLES,
    SERIES,
    TRULY_LOST,
    format_number,
)
from experiments.figures.time_axis import held_intervals
from experiments.metrics import FLAG_THRESHOLD, LOST_ERROR_M, detection_recall, false_alarm_pct

HEALTH_LIMITS = (-0.2, 1.05)
"""y limits of the panel: the health in [0, 1], and below 0 the strip of the truly lost spans."""
TRUTH_STRIP = (-0.15, -0.06)
"""Bottom and top of the truly-lost strip, in the panel's y units."""


def has_health(run):
    """Whether the run's time series has the ``health`` column (result folders from before it do not)."""
    return "health" in run.timeseries


def flagged_intervals(run):
    """``(start, end)`` (s) of each span the lost detector flags the pose; empty without a ``lost_detected`` column."""
    flags = run.timeseries.get("lost_detected")
    if flags is None:
        return []
    return held_intervals(run.timeseries["t"], np.asarray(flags, dtype=float) > FLAG_THRESHOLD)


def lost_intervals(run, lost_error=LOST_ERROR_M):
    """``(start, end)`` (s) of each span the position error is above ``lost_error`` (m): truly lost.

    Samples without a ground truth (NaN error) are not lost.
    """
    error = np.asarray(run.timeseries["error_xy_m"], dtype=float)
    with np.errstate(invalid="ignore"):
        return held_intervals(run.timeseries["t"], np.isfinite(error) & (error > lost_error))


def _seconds(intervals):
    return sum(end - start for start, end in intervals)


def _span_label(text, intervals):
    if not intervals:
        return f"{text} (never)"
    return f"{text} ({format_number(_seconds(intervals), 's')})"


def detector_summary(run):
    """One line on how the detector did: time truly lost, recall and false alarms (from the time series)."""
    ts = run.timeseries
    t = np.asarray(ts["t"], dtype=float)
    error = np.asarray(ts["error_xy_m"], dtype=float)
    if not np.isfinite(error).any():
        return "no ground truth: the truly lost spans are unknown"
    lost_s = _seconds(lost_intervals(run))
    span = format_number(float(t[-1] - t[0]), "s")
    text = f"truly lost {format_number(lost_s, 's')} of {span}" if lost_s > 0 else f"never truly lost in {span}"
    flags = ts.get("lost_detected")
    if flags is None:
        return f"{text}; no lost detector recorded"
    recall = detection_recall(t, error, flags)
    alarms = false_alarm_pct(t, error, flags)
    if lost_s > 0:
        text += f", the detector flagged {format_number(recall, '%')} of it"
    return f"{text}; false alarms {format_number(alarms, '%')} of the tracking time"


def draw_health_panel(axes, run, t_range, particles=True):
    """Draw the health, the lost detector's spans and the truly lost spans of ``run`` on ``axes``.

    Parameters
    ----------
    axes : matplotlib Axes
        Its x axis is time, s (limits set here to ``t_range``).
    run : experiments.results.RunResult
        With a ``health`` column; ``lost_detected`` and ``num_particles`` are drawn when present.
    t_range : tuple of 2 float
        The time span the x axis shows, s.
    particles : bool
        Draw the particle count on a twin axis when it varies over the run.

    Returns
    -------
    list of matplotlib Axes
        ``axes`` and, when drawn, the particle count's twin axis: the axes whose labels make the legend.
    """
    ts = run.timeseries
    t = ts["t"]
    filter_settings = run.settings.get("filter", {})
    tolerance = filter_settings.get("health_tolerance")
    within = f"within {tolerance:g} m of " if tolerance is not None else "agreeing with "
    flagged = flagged_intervals(run)
    lost = lost_intervals(run)
    axes.plot(
        t,
        ts["health"],
        color=SERIES,
        lw=1.0,
        zorder=2.5,
        gid="health",
        label=f"health: share of returns {within}the map's range",
    )
    lost_below = filter_settings.get("lost_below")
    if lost_below is not None:
        smoothing = filter_settings.get("health_time_constant")
        smoothed = f" smoothed over {smoothing:g} s" if smoothing else ""
        # The threshold follows the detector's own baseline, so it is a legend entry, not a line at one level.
        axes.plot(
            [],
            [],
            color=LOST_FLAGGED,
            lw=6.0,
            alpha=0.5,
            gid="lost-below",
            label=f"flagged: health{smoothed} < {lost_below:g} x its baseline",
        )
    if "lost_detected" in ts:
        axes.broken_barh(
            [(start, end - start) for start, end in flagged],
            (0.0, HEALTH_LIMITS[1]),
            facecolor=LOST_FLAGGED,
            alpha=0.22,
            lw=0,
            zorder=0.6,
            gid="lost-detected",
            label=_span_label("lost detector flags the pose", flagged),
        )
    if np.isfinite(ts["error_xy_m"]).any():
        axes.broken_barh(
            [(start, end - start) for start, end in lost],
            (TRUTH_STRIP[0], TRUTH_STRIP[1] - TRUTH_STRIP[0]),
            facecolor=TRULY_LOST,
            lw=0,
            zorder=2.0,
            gid="truly-lost",
            label=_span_label(f"truly lost: position error above {LOST_ERROR_M:g} m", lost),
        )
    axes.axhline(0.0, color="0.6", lw=0.6, zorder=1.0)
    axes.set_xlim(t_range)
    axes.set_ylim(HEALTH_LIMITS)
    axes.set_yticks([0.0, 0.25, 0.5, 0.75, 1.0])
    axes.set_ylabel("health (share of returns)")
    axes.set_title(detector_summary(run), loc="left", fontsize=8.5, color="0.2")
    from matplotlib.ticker import MaxNLocator

    panels = [axes]
    count = np.asarray(ts.get("num_particles", np.zeros(0)), dtype=float)
    count = count[np.isfinite(count)]
    if particles and count.size and np.ptp(count) > 0:
        twin = axes.twinx()
        twin.step(
            t,
            ts["num_particles"],
            where="post",
            color=PARTICLES,
            lw=0.9,
            alpha=0.8,
            gid="num-particles",
            label="particle count (right axis)",
        )
        # The count's scale puts 0 particles on the health's 0 (above the strip) and the most on its 1.
        scale = float(count.max())
        twin.set_ylim(HEALTH_LIMITS[0] * scale, HEALTH_LIMITS[1] * scale)
        twin.set_yticks([tick for tick in MaxNLocator(5).tick_values(0.0, scale) if 0.0 <= tick <= scale])
        twin.set_ylabel("particles", color=PARTICLES)
        twin.tick_params(axis="y", colors=PARTICLES)
        twin.spines["right"].set_visible(True)
        twin.grid(False)
        panels.append(twin)
    return panels
