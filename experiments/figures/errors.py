"""Error against the ground truth over time, with the filter's own 2-sigma band: is the filter honest?

Two stacked panels: the position error (m) with ``2 sqrt(cov_xx + cov_yy)``, and the heading error (deg) with
``2 sqrt(cov_tt)``. Where the error leaves the band, the filter is more confident than it should be.
"""

from __future__ import annotations

import numpy as np

from experiments.figures.style import BAND, SERIES, format_number, new_figure, run_label, styled
from experiments.figures.time_axis import mark_disturbances, time_range, title_pad
from experiments.metrics import LOST_DURATION_S, LOST_ERROR_M, rmse


def _y_top(error, band):
    """Upper y limit: all of the error, and the band unless a few huge values (a global start) would flatten it."""
    if not error.size:
        return 1.0
    top = max(float(np.nanmax(error)), float(np.nanpercentile(band, 95)))
    return 1.08 * top if top > 0 else 1.0


@styled
def errors_figure(run):
    """Position and heading error over time with the filter's 2-sigma band, disturbances marked.

    Parameters
    ----------
    run : experiments.results.RunResult

    Returns
    -------
    matplotlib.figure.Figure
    """
    ts = run.timeseries
    t = ts["t"]
    t_range = time_range(run)
    disturbances = run.events.get("disturbances", [])
    figure = new_figure(10.0, 5.6)
    position, heading = figure.subplots(2, 1, sharex=True)
    panels = (
        (
            position,
            ts["error_xy_m"],
            2.0 * np.sqrt(np.maximum(ts["cov_xx"] + ts["cov_yy"], 0.0)),
            "position error",
            "m",
            "filter's 2σ: 2√(cov_xx + cov_yy)",
        ),
        (
            heading,
            ts["error_theta_deg"],
            np.degrees(2.0 * np.sqrt(np.maximum(ts["cov_tt"], 0.0))),
            "heading error",
            "deg",
            "filter's 2σ: 2√cov_θθ",
        ),
    )
    rows = 0
    for axes, error, band, name, unit, band_label in panels:
        axes.fill_between(t, 0.0, band, color=BAND, alpha=0.35, lw=0, label=band_label)
        axes.plot(t, error, color=SERIES, lw=1.0, label=f"error, RMSE {format_number(rmse(error), unit)}")
        label_rows = mark_disturbances(axes, disturbances, t_range, labels=axes is position)
        rows = max(rows, label_rows)
        axes.set_ylim(0.0, _y_top(error, band))
        axes.set_ylabel(f"{name} ({unit})")
    if position.get_ylim()[1] > LOST_ERROR_M:
        lost = f"lost: above {LOST_ERROR_M:g} m for {LOST_DURATION_S:g} s"
        position.axhline(LOST_ERROR_M, color="0.35", lw=0.8, ls=":", label=lost)
    heading.set_xlim(t_range)
    heading.set_xlabel("time (s)")
    position.set_title(f"Estimation error: {run_label(run)}", pad=title_pad(rows))
    for axes in (position, heading):
        axes.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0))
    return figure
