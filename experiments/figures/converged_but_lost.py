"""Convergence is not correctness: the seed report's convergence percentage next to the true error and the health.

The seed report's convergence percentage (particles within 0.1 m of their mean) measures how tight the particle
cloud is, not whether it is in the right place: a cloud that follows wrong odometry stays tight while it drifts away
from the car. :func:`converged_but_lost_figure` puts three panels on one time axis, the convergence percentage, the
true position error and the health score with the lost detector's spans
(:func:`experiments.figures.health.draw_health_panel`), and shades the spans where the convergence percentage is at
least :data:`CONVERGED_PCT` while the error is above :data:`experiments.metrics.LOST_ERROR_M`: converged by the
seed report's reading, lost by the truth's. :func:`worst_converged_but_lost` finds the instant of that kind with the
largest error, which the figure marks.

The figure is not one of :func:`experiments.figures.draw_run_figures`' (most runs never show the case, and the
convergence and error figures already hold the same curves); ``docs/figures/converged_but_lost.py`` draws it for
the README.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from experiments.figures.convergence import convergence_radius_m
from experiments.figures.health import draw_health_panel, has_health
from experiments.figures.style import (
    HIGHLIGHT,
    SERIES,
    figure_legend,
    format_number,
    new_figure,
    run_label,
    styled,
)
from experiments.figures.time_axis import held_intervals, mark_disturbances, time_range, title_pad
from experiments.metrics import LOST_ERROR_M

CONVERGED_PCT = 90.0
"""A convergence percentage at or above this reads as converged."""
CONVERGED_BUT_LOST = "#F0E442"
"""Shade of the converged-but-lost spans: Okabe-Ito yellow."""


@dataclass(frozen=True)
class ConvergedButLost:
    """The instant the filter is farthest from the truth while its convergence percentage calls it converged.

    Attributes
    ----------
    t : float
        Time of the sample, s.
    convergence_pct : float
        Particles within the convergence radius of their mean at ``t``, %.
    error_m : float
        Position error at ``t``, m.
    health : float
        Health score at ``t``, in [0, 1] (NaN when the run has no ``health`` column).
    lost_detected : bool
        Whether the lost detector flags the pose at ``t`` (False without a ``lost_detected`` column).
    duration_s : float
        Total time of the run that is converged but lost, s (each sample holding until the next one).
    """

    t: float
    convergence_pct: float
    error_m: float
    health: float
    lost_detected: bool
    duration_s: float


def converged_but_lost_mask(timeseries, converged_pct=CONVERGED_PCT, lost_error=LOST_ERROR_M):
    """Per sample, whether the convergence percentage is at least ``converged_pct`` (%) while the error is above
    ``lost_error`` (m); False where the error is unknown (NaN)."""
    error = np.asarray(timeseries["error_xy_m"], dtype=float)
    convergence = np.asarray(timeseries["convergence_pct"], dtype=float)
    with np.errstate(invalid="ignore"):
        return (convergence >= converged_pct) & np.isfinite(error) & (error > lost_error)


def converged_but_lost_intervals(run, converged_pct=CONVERGED_PCT, lost_error=LOST_ERROR_M):
    """``(start, end)`` (s) of each span of :func:`converged_but_lost_mask`."""
    return held_intervals(run.timeseries["t"], converged_but_lost_mask(run.timeseries, converged_pct, lost_error))


def worst_converged_but_lost(run, converged_pct=CONVERGED_PCT, lost_error=LOST_ERROR_M):
    """The converged-but-lost sample with the largest position error.

    Parameters
    ----------
    run : experiments.results.RunResult
    converged_pct : float
        Convergence percentage that reads as converged, %.
    lost_error : float
        Position error above which the filter is lost, m.

    Returns
    -------
    ConvergedButLost or None
        None when no sample is converged and lost.
    """
    ts = run.timeseries
    mask = converged_but_lost_mask(ts, converged_pct, lost_error)
    if not mask.any():
        return None
    candidates = np.flatnonzero(mask)
    i = int(candidates[np.argmax(ts["error_xy_m"][candidates])])
    intervals = held_intervals(ts["t"], mask)
    flags = ts.get("lost_detected")
    return ConvergedButLost(
        t=float(ts["t"][i]),
        convergence_pct=float(ts["convergence_pct"][i]),
        error_m=float(ts["error_xy_m"][i]),
        health=float(ts["health"][i]) if "health" in ts else float("nan"),
        lost_detected=bool(flags is not None and flags[i] > 0.5),
        duration_s=float(sum(end - start for start, end in intervals)),
    )


def _shade(axes, intervals, label=None):
    axes.broken_barh(
        [(start, end - start) for start, end in intervals],
        (0.0, 1.0),
        transform=axes.get_xaxis_transform(),
        facecolor=CONVERGED_BUT_LOST,
        alpha=0.45,
        lw=0,
        zorder=0.4,
        gid="converged-but-lost",
        label=label,
    )


@styled
def converged_but_lost_figure(run, converged_pct=CONVERGED_PCT):
    """Convergence percentage, true position error and health of a run on one time axis, the spans where the
    convergence percentage calls the filter converged while it is lost shaded, the worst instant marked.

    Parameters
    ----------
    run : experiments.results.RunResult
        The health panel is left out when the run has no ``health`` column.
    converged_pct : float
        Convergence percentage that reads as converged, %.

    Returns
    -------
    matplotlib.figure.Figure
    """
    ts = run.timeseries
    t = ts["t"]
    t_range = time_range(run)
    radius = convergence_radius_m(run)
    disturbances = run.events.get("disturbances", [])
    health_panel = has_health(run)
    figure = new_figure(9.0, 8.4 if health_panel else 6.0)
    panels = figure.subplots(
        3 if health_panel else 2, 1, sharex=True, height_ratios=(1.0, 1.0, 0.9)[: 2 + health_panel]
    )
    convergence, error = panels[:2]
    intervals = converged_but_lost_intervals(run, converged_pct)
    worst = worst_converged_but_lost(run, converged_pct)

    convergence.plot(t, ts["convergence_pct"], color=SERIES, lw=1.0, gid="convergence")
    convergence.axhline(
        converged_pct,
        color="0.3",
        lw=0.8,
        ls="--",
        gid="converged-pct",
        label=f"{converged_pct:g} %: converged, by the seed report's reading",
    )
    rows = mark_disturbances(convergence, disturbances, t_range)
    convergence.set_ylim(0.0, 104.0)
    convergence.set_ylabel(f"within {radius:g} m of the mean (%)")

    error.plot(t, ts["error_xy_m"], color=SERIES, lw=1.0, gid="error")
    error.axhline(
        LOST_ERROR_M, color="0.3", lw=0.8, ls=":", gid="lost-error", label=f"{LOST_ERROR_M:g} m: lost above it"
    )
    finite = ts["error_xy_m"][np.isfinite(ts["error_xy_m"])]
    # Room above the curve for the label of the worst instant.
    error.set_ylim(0.0, 1.45 * max(float(finite.max()) if finite.size else 0.0, 2.0 * LOST_ERROR_M))
    error.set_ylabel("position error (m)")

    seconds = format_number(sum(end - start for start, end in intervals), "s")
    label = (
        f"converged (≥ {converged_pct:g} %) but lost (> {LOST_ERROR_M:g} m): {seconds}"
        if intervals
        else f"never converged (≥ {converged_pct:g} %) while lost (> {LOST_ERROR_M:g} m)"
    )
    _shade(error, intervals, label)
    legend_axes = [convergence, error]
    if health_panel:
        legend_axes += draw_health_panel(panels[2], run, t_range)
    panels[-1].set_xlim(t_range)
    panels[-1].set_xlabel("time (s)")

    if worst is not None:
        for axes in panels:
            axes.axvline(worst.t, color=HIGHLIGHT, lw=0.9, ls="--", zorder=3.0, gid="worst")
        convergence.plot(worst.t, worst.convergence_pct, "o", color=HIGHLIGHT, ms=5, zorder=3.5)
        error.plot(worst.t, worst.error_m, "o", color=HIGHLIGHT, ms=5, zorder=3.5)
        left = worst.t > 0.5 * (t_range[0] + t_range[1])
        error.annotate(
            f"t = {format_number(worst.t, 's')}: {format_number(worst.convergence_pct, '%')} of the particles within "
            f"{radius:g} m of their mean, the estimate {format_number(worst.error_m, 'm')} from the car",
            xy=(worst.t, worst.error_m),
            xytext=(worst.t + (-0.006 if left else 0.006) * (t_range[1] - t_range[0]), 0.96),
            textcoords=error.get_xaxis_transform(),
            ha="right" if left else "left",
            va="top",
            fontsize=8,
            color="0.1",
            gid="worst-label",
            bbox={"boxstyle": "round,pad=0.25", "facecolor": "white", "alpha": 0.9, "edgecolor": HIGHLIGHT},
        )
    headline = (
        "the convergence % never calls a lost filter converged"
        if worst is None
        else f"{format_number(worst.convergence_pct, '%')} converged, {format_number(worst.error_m, 'm')} off"
    )
    convergence.set_title(f"Convergence is not correctness: {run_label(run)}, {headline}", pad=title_pad(rows))
    figure_legend(figure, *legend_axes, ncol=2)
    return figure
