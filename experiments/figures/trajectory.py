"""The run on its map: ground truth, the filter's estimate, dead-reckoned odometry and a few particle clouds.

The view is the driven area plus a margin; odometry that drifts off the map is clipped at the map's edge (plus the
margin) rather than shrinking everything else. Disturbances are marked where the car was when each began, in the
kind's colour; collisions with a cross.
"""

from __future__ import annotations

import numpy as np

from experiments.figures.map_background import draw_map, load_run_map, map_bounds, view_around
from experiments.figures.style import (
    ESTIMATE,
    HIGHLIGHT,
    ODOMETRY,
    PARTICLES,
    TRUTH,
    disturbance_colour,
    figure_legend,
    format_number,
    new_figure,
    run_label,
    styled,
)

MARGIN_M = 2.5
SNAPSHOTS = 8


def snapshot_indices(count, wanted=SNAPSHOTS):
    """``wanted`` indices evenly spaced over ``count`` snapshots, first and last included (fewer if there are)."""
    return np.unique(np.linspace(0, count - 1, min(count, wanted)).round().astype(int)) if count else np.zeros(0, int)


def position_at(run, t):
    """The true ``(x, y)`` at time ``t`` (s), interpolated in the time series."""
    ts = run.timeseries
    return float(np.interp(t, ts["t"], ts["true_x"])), float(np.interp(t, ts["t"], ts["true_y"]))


@styled
def trajectory_figure(run, grid=None):
    """The trajectory figure of a run.

    Parameters
    ----------
    run : experiments.results.RunResult
    grid : OccupancyGrid, optional
        The run's map; loaded from the manifest when omitted (a blank background if it cannot be found).

    Returns
    -------
    matplotlib.figure.Figure
    """
    grid = load_run_map(run) if grid is None else grid
    ts = run.timeseries
    truth = np.column_stack([ts["true_x"], ts["true_y"]])
    estimate = np.column_stack([ts["est_x"], ts["est_y"]])
    odometry = np.column_stack([ts["odom_x"], ts["odom_y"]])
    limit = None
    if grid is not None:
        (x0, x1), (y0, y1) = map_bounds(grid)
        limit = ((x0 - MARGIN_M, x1 + MARGIN_M), (y0 - MARGIN_M, y1 + MARGIN_M))
    x_range, y_range = view_around(np.vstack([truth, estimate, odometry]), MARGIN_M, limit)
    truth_x, truth_y = view_around(truth, MARGIN_M)  # the truth always fits, even off a misplaced map
    x_range = (min(x_range[0], truth_x[0]), max(x_range[1], truth_x[1]))
    y_range = (min(y_range[0], truth_y[0]), max(y_range[1], truth_y[1]))
    aspect = (y_range[1] - y_range[0]) / (x_range[1] - x_range[0])
    plot_width = 8.0
    figure = new_figure(plot_width + 0.8, min(max(plot_width * aspect, 3.0), 9.0) + 2.0)
    axes = figure.add_subplot()
    draw_map(axes, grid, x_range, y_range)

    indices = snapshot_indices(len(run.particle_times))
    decimals = 0 if len(indices) < 2 or np.min(np.diff(run.particle_times[indices])) >= 1.0 else 1
    for n, k in enumerate(indices):
        cloud = np.asarray(run.particles[k], dtype=float)
        axes.scatter(
            cloud[:, 0],
            cloud[:, 1],
            s=2.5,
            color=PARTICLES,
            alpha=0.4,
            lw=0,
            zorder=6,
            label=f"particles at {len(indices)} instants" if n == 0 else None,
        )
        centre = cloud[:, :2].mean(axis=0)
        axes.annotate(
            f"{run.particle_times[k]:.{decimals}f} s",
            xy=centre,
            xytext=(4, 4),
            textcoords="offset points",
            fontsize=6.5,
            color=PARTICLES,
            fontweight="bold",
            zorder=8,
        )
    outside = not (
        np.all((odometry[:, 0] >= x_range[0]) & (odometry[:, 0] <= x_range[1]))
        and np.all((odometry[:, 1] >= y_range[0]) & (odometry[:, 1] <= y_range[1]))
    )
    drift = float(np.hypot(*(odometry[-1] - truth[-1]))) if len(truth) else float("nan")
    axes.plot(
        *odometry.T,
        color=ODOMETRY,
        lw=1.2,
        ls=(0, (1.5, 1.5)),
        zorder=3,
        label="odometry, dead-reckoned" + (" (leaves the view)" if outside else ""),
    )
    axes.plot(*truth.T, color=TRUTH, lw=1.5, zorder=4, label="ground truth")
    axes.plot(*estimate.T, color=ESTIMATE, lw=1.0, ls="--", zorder=5, label="estimate")
    if len(truth):
        axes.plot(*truth[0], marker="o", ms=8, color="white", mec="black", mew=1.5, ls="none", zorder=9, label="start")

    disturbances = run.events.get("disturbances", [])
    seen = set()
    for item in disturbances:
        x, y = position_at(run, item["start_s"])
        kind = item["kind"]
        axes.plot(
            x,
            y,
            marker="D",
            ms=6,
            color=disturbance_colour(kind),
            mec="black",
            mew=0.7,
            ls="none",
            zorder=10,
            label=f"{kind} began here" if kind not in seen else None,
        )
        seen.add(kind)
        axes.annotate(
            f"{item['start_s']:g} s",
            xy=(x, y),
            xytext=(5, -9),
            textcoords="offset points",
            fontsize=6.5,
            color="0.1",
            zorder=10,
        )
    collisions = run.events.get("collisions", [])
    if collisions:
        points = np.array([[c["x"], c["y"]] for c in collisions], dtype=float)
        axes.plot(
            *points.T,
            marker="X",
            ms=8,
            color=HIGHLIGHT,
            mec="black",
            mew=0.5,
            ls="none",
            zorder=11,
            label=f"collision ({len(collisions)})",
        )

    axes.set_xlabel("x (m)")
    axes.set_ylabel("y (m)")
    error = run.metrics.get("rmse_xy_m")
    note = "" if grid is not None else " (map not found)"
    axes.set_title(
        f"Trajectory: {run_label(run)}{note}\nposition RMSE {format_number(error, 'm')}, "
        f"odometry drift at the end {format_number(drift, 'm')}"
    )
    figure_legend(figure, axes)
    return figure
