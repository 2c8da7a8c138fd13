"""The seed report's Figures 1 and 2: the convergence percentage over time, and the slopes of its recoveries.

Figure 1 (:func:`convergence_figure`) is the percentage of particles within the convergence radius (0.1 m) of their
mean, with each disturbance marked. That percentage measures how tight the cloud is, not whether it is in the right
place, so when the run recorded a health score the figure has a second panel on the same time axis
(:func:`experiments.figures.health.draw_health_panel`): the health, the spans the lost detector flags and the spans
the pose is truly lost. Figure 2 (:func:`slopes_figure`) adds, for each dip of
:func:`experiments.metrics.convergence_dips`, the segment from its lowest point to its return to 100 % and its
slope, whose average is the run's convergence rate.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from experiments.figures.health import draw_health_panel, has_health
from experiments.figures.style import HIGHLIGHT, SERIES, figure_legend, format_number, new_figure, run_label, styled
from experiments.figures.time_axis import mark_disturbances, time_range, title_pad
from experiments.metrics import DIP_MIN_DEPTH_PCT, convergence_dips, convergence_slopes

DEFAULT_RADIUS_M = 0.1


@dataclass(frozen=True)
class DipSlope:
    """One recovery of the convergence percentage: from the dip's lowest point to its return to 100 %.

    Attributes
    ----------
    t_lowest, lowest_pct, t_return : float
        s, %, s.
    slope_pct_per_s : float
        ``(100 - lowest_pct) / (t_return - t_lowest)``.
    """

    t_lowest: float
    lowest_pct: float
    t_return: float
    slope_pct_per_s: float


def dip_slopes(t, convergence_pct, min_depth=DIP_MIN_DEPTH_PCT):
    """The slope of each dip of :func:`~experiments.metrics.convergence_dips`, in time order."""
    dips = convergence_dips(t, convergence_pct, min_depth)
    slopes = convergence_slopes(t, convergence_pct, min_depth)
    return [DipSlope(*dip, slope) for dip, slope in zip(dips, slopes, strict=True)]


def convergence_radius_m(run):
    """The filter's convergence radius (m) from the run's ``scenario.resolved.toml`` (0.1 m if unreadable)."""
    return float(run.settings.get("filter", {}).get("convergence_radius", DEFAULT_RADIUS_M))


def _convergence_axes(run, axes, curve_alpha=1.0, xlabel=True):
    """Draw the convergence curve and the disturbances on ``axes``; returns ``(axes, label_rows, radius_m)``."""
    radius = convergence_radius_m(run)
    t_range = time_range(run)
    axes.plot(
        run.timeseries["t"],
        run.timeseries["convergence_pct"],
        color=SERIES,
        lw=1.1,
        alpha=curve_alpha,
        label=f"particles within {radius:g} m of their mean",
    )
    rows = mark_disturbances(axes, run.events.get("disturbances", []), t_range)
    axes.set_xlim(t_range)
    axes.set_ylim(0.0, 104.0)
    if xlabel:
        axes.set_xlabel("time (s)")
    axes.set_ylabel(f"particles within {radius:g} m of their mean (%)")
    return axes, rows, radius


@styled
def convergence_figure(run):
    """The seed report's Figure 1 for a run: convergence percentage over time, disturbances marked.

    When the run's time series has a ``health`` column, a second panel under it, sharing the time axis, has the
    health score (0 to 1), the spans the lost detector flags the pose (shaded) and the spans the position error is
    above :data:`experiments.metrics.LOST_ERROR_M` (a strip under the curve), with the legend below the figure;
    without one (an older result folder) the figure is the convergence panel alone.

    Parameters
    ----------
    run : experiments.results.RunResult

    Returns
    -------
    matplotlib.figure.Figure
    """
    if has_health(run):
        figure = new_figure(9.0, 6.6)
        axes, health = figure.subplots(2, 1, sharex=True, height_ratios=(3.0, 2.0))
        axes, rows, radius = _convergence_axes(run, axes, xlabel=False)
        panels = draw_health_panel(health, run, time_range(run))
        health.set_xlabel("time (s)")
        figure_legend(figure, *panels, ncol=2)
    else:
        figure = new_figure(9.0, 3.8)
        axes, rows, radius = _convergence_axes(run, figure.add_subplot())
    mean = float(np.mean(run.timeseries["convergence_pct"])) if run.timeseries["t"].size else float("nan")
    axes.set_title(
        f"Convergence within {radius:g} m under disturbances: {run_label(run)} (mean {format_number(mean)} %)",
        pad=title_pad(rows),
    )
    return figure


@styled
def slopes_figure(run):
    """The seed report's Figure 2 for a run: each dip's recovery slope and their average, the convergence rate.

    Each segment is drawn with ``gid="dip-slope"`` and annotated with its slope in %/s.

    Parameters
    ----------
    run : experiments.results.RunResult

    Returns
    -------
    matplotlib.figure.Figure
    """
    figure = new_figure(9.0, 3.8)
    axes, rows, _ = _convergence_axes(run, figure.add_subplot(), curve_alpha=0.55)
    slopes = dip_slopes(run.timeseries["t"], run.timeseries["convergence_pct"])
    for i, dip in enumerate(slopes):
        axes.plot(
            [dip.t_lowest, dip.t_return],
            [dip.lowest_pct, 100.0],
            color=HIGHLIGHT,
            lw=2.0,
            marker="o",
            ms=3.5,
            gid="dip-slope",
            label="lowest point to the return to 100 %" if i == 0 else None,
        )
        axes.annotate(
            f"{format_number(dip.slope_pct_per_s)} %/s",
            xy=(0.5 * (dip.t_lowest + dip.t_return), 0.5 * (dip.lowest_pct + 100.0)),
            xytext=(6, -4),
            textcoords="offset points",
            ha="left",
            va="top",
            fontsize=7.5,
            color=HIGHLIGHT,
            gid="dip-slope-label",
            bbox={"boxstyle": "round,pad=0.15", "facecolor": "white", "alpha": 0.8, "edgecolor": "none"},
        )
    if slopes:
        average = float(np.mean([dip.slope_pct_per_s for dip in slopes]))
        rate = f"average convergence rate {format_number(average)} %/s over {len(slopes)} dip{'s' * (len(slopes) > 1)}"
    else:
        rate = "no convergence rate"
        axes.text(
            0.5,
            0.45,
            f"no dip of at least {format_number(DIP_MIN_DEPTH_PCT)} points that returned to 100 %",
            transform=axes.transAxes,
            ha="center",
            va="center",
            fontsize=9,
            color="0.3",
            gid="no-dips",
        )
    axes.set_title(f"Convergence rate: {run_label(run)}, {rate}", pad=title_pad(rows))
    figure_legend(figure, axes)
    return figure
