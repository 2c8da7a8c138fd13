"""The time axis of a run's figures: the run's span, and its disturbances marked on it.

Each disturbance is a shaded span from its start to its end (with a line at the start, so that a short one stays
visible), or a dashed line for an instantaneous one (a kidnap, a reinitialisation). Labels (the disturbance's
kind, on a patch of the kind's colour) sit above the axes, staggered over up to :data:`LABEL_LEVELS` rows (and
moved sideways beyond that) when neighbours would overlap. :func:`held_intervals` turns a per-sample flag into the
time spans it holds, each sample until the next one, as the metrics count time.
"""

from __future__ import annotations

import numpy as np

from experiments.figures.style import disturbance_colour

LABEL_LEVELS = 3
LABEL_FONT_PT = 7.0
LABEL_ROW_PT = 11.0
"""Height of one row of labels, points."""


def time_range(run):
    """``(0, end)`` s: the run's span, including disturbances that end after the last scan."""
    t = run.timeseries["t"]
    end = max([float(t[-1]) if t.size else 0.0] + [d["end_s"] for d in run.events.get("disturbances", [])])
    return 0.0, max(end, 1e-3)


def label_layout(disturbances, seconds_per_point):
    """Where each disturbance's label goes so that labels do not overlap.

    A label is centred on its disturbance, on the lowest row where it fits; when no row has room, it goes on the
    row that ends first, moved just right of that row's last label.

    Parameters
    ----------
    disturbances : list of dict
        ``{"kind", "start_s", "end_s"}``, in time order.
    seconds_per_point : float
        How much time one typographic point of the axes' width covers.

    Returns
    -------
    list of (float, int)
        Per disturbance: the label's centre (s) and its row (0 = lowest, below :data:`LABEL_LEVELS`).
    """
    row_ends = [float("-inf")] * LABEL_LEVELS
    layout = []
    for item in disturbances:
        half_width = 0.5 * (0.62 * LABEL_FONT_PT * len(item["kind"]) + 4.0) * seconds_per_point
        centre = 0.5 * (item["start_s"] + item["end_s"])
        free = [i for i, end in enumerate(row_ends) if end < centre - half_width]
        if free:
            level = free[0]
        else:
            level = min(range(LABEL_LEVELS), key=row_ends.__getitem__)
            centre = row_ends[level] + half_width
        row_ends[level] = centre + half_width
        layout.append((centre, level))
    return layout


def mark_disturbances(axes, disturbances, t_range, labels=True):
    """Shade (or draw a line at) each disturbance on ``axes``; label them above it when ``labels``.

    Parameters
    ----------
    axes : matplotlib Axes
        Its x axis is time, s.
    disturbances : list of dict
        ``{"kind", "start_s", "end_s"}``.
    t_range : tuple of 2 float
        The time span the x axis shows, s.
    labels : bool

    Returns
    -------
    int
        Rows of labels drawn above the axes (0 without labels), to pad a title by.
    """
    from matplotlib.transforms import blended_transform_factory, offset_copy

    if not disturbances:
        return 0
    width_pt = axes.figure.get_figwidth() * 72.0 * 0.8  # about the axes' width: the layout has not run yet
    layout = label_layout(disturbances, (t_range[1] - t_range[0]) / width_pt)
    above = blended_transform_factory(axes.transData, axes.transAxes)
    for item, (centre, level) in zip(disturbances, layout, strict=True):
        colour = disturbance_colour(item["kind"])
        start, end = item["start_s"], item["end_s"]
        if end > start:
            axes.axvspan(start, end, color=colour, alpha=0.3, lw=0, zorder=0.5)
            axes.axvline(start, color=colour, lw=0.8, zorder=0.5)  # a short span stays visible
        else:
            axes.axvline(start, color=colour, lw=1.2, ls="--", zorder=0.5)
        if labels:
            axes.text(
                centre,
                1.0,
                item["kind"],
                transform=offset_copy(above, fig=axes.figure, y=3.0 + level * LABEL_ROW_PT, units="points"),
                ha="center",
                va="bottom",
                fontsize=LABEL_FONT_PT,
                color="0.15",
                bbox={"boxstyle": "round,pad=0.2", "facecolor": colour, "alpha": 0.35, "edgecolor": "none"},
                clip_on=False,
            )
    return max(level for _, level in layout) + 1 if labels else 0


def held_intervals(t, mask):
    """The time intervals over which ``mask`` holds, each sample holding until the next one.

    As in :func:`experiments.metrics.time_above_pct`: a stretch of consecutive true samples ``first..last`` covers
    ``[t[first], t[last + 1]]``, or ends at ``t[last]`` when it reaches the last sample (which holds for 0 s).

    Parameters
    ----------
    t : array_like, shape (T,)
        Sample times, s, increasing.
    mask : array_like of bool, shape (T,)

    Returns
    -------
    list of (float, float)
        ``(start, end)`` of each interval, s, in time order.
    """
    t = np.asarray(t, dtype=float)
    mask = np.asarray(mask, dtype=bool)
    if mask.shape != t.shape:
        raise ValueError(f"t and mask differ in shape: {t.shape}, {mask.shape}")
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(np.int8), [0]])))
    return [
        (float(t[first]), float(t[min(end, t.size - 1)])) for first, end in zip(edges[::2], edges[1::2], strict=True)
    ]


def title_pad(label_rows):
    """Title padding (points) that clears ``label_rows`` rows of disturbance labels."""
    return 6.0 + label_rows * LABEL_ROW_PT
