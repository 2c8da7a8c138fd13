"""Heat map of a sweep metric, averaged over seeds, across its first two grid keys.

With a third grid key (or more), one panel per value (combination) of the others, sharing one colour scale. Each
cell is annotated with its mean and the spread across seeds; cells without a value are grey and say ``n/a``.
"""

from __future__ import annotations

import itertools

import numpy as np

from experiments.figures.style import format_like, format_number, new_figure, styled
from experiments.figures.sweep_summary import metric_heading, metric_label, value_label

MAX_PANEL_COLUMNS = 3
LOG_SCALE_RATIO = 10.0
"""Above this ratio of the largest to the smallest cell, the colour scale is logarithmic."""
MISSING = "#d9d9d9"


def heatmap_means(summary, metric, panel=()):
    """The seed means of ``metric`` on the grid of the first two keys, for one panel.

    Parameters
    ----------
    summary : SweepSummary
        With at least two grid keys.
    metric : str
    panel : tuple of str
        Values (CSV text) of the keys after the first two.

    Returns
    -------
    means, stds : ndarray, shape (len(values of key 1), len(values of key 0))
        NaN where no run has a value; rows follow the second key, columns the first.
    counts : ndarray of int, same shape
    """
    x_key, y_key = summary.keys[:2]
    xs, ys = summary.values(x_key), summary.values(y_key)
    groups = summary.seed_values(metric)
    means = np.full((len(ys), len(xs)), np.nan)
    stds = np.full_like(means, np.nan)
    counts = np.zeros(means.shape, dtype=int)
    for (i, y), (j, x) in itertools.product(enumerate(ys), enumerate(xs)):
        values = groups.get((x, y, *panel), np.zeros(0))
        counts[i, j] = values.size
        if values.size:
            means[i, j] = values.mean()
            stds[i, j] = values.std(ddof=1) if values.size > 1 else 0.0
    return means, stds, counts


def _text_colour(image, value):
    """Black or white, whichever reads better on the cell's colour."""
    red, green, blue, _ = image.cmap(image.norm(value))
    return "black" if 0.299 * red + 0.587 * green + 0.114 * blue > 0.5 else "white"


@styled
def heatmap_figure(summary, metric):
    """The heat map figure of ``metric``, or None for a sweep with fewer than two grid keys.

    Parameters
    ----------
    summary : SweepSummary
    metric : str
        A metric column of ``summary.csv``.

    Returns
    -------
    matplotlib.figure.Figure or None
    """
    import matplotlib

    if len(summary.keys) < 2:
        return None
    x_key, y_key, *panel_keys = summary.keys
    xs, ys = summary.values(x_key), summary.values(y_key)
    panels = list(itertools.product(*(summary.values(k) for k in panel_keys)))
    grids = [heatmap_means(summary, metric, panel) for panel in panels]
    finite = np.concatenate([means[np.isfinite(means)] for means, _, _ in grids])
    low, high = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
    if high <= low:
        low, high = low - 0.5 * abs(low or 1.0), high + 0.5 * abs(high or 1.0)
    columns = min(len(panels), MAX_PANEL_COLUMNS)
    lines = -(-len(panels) // columns)
    cell_in = 0.9 if len(xs) * len(ys) > 1 else 1.4
    width = max(6.0, columns * max(2.6, cell_in * len(xs) + 1.2) + 1.3)
    height = lines * max(2.2, cell_in * len(ys) + 1.0) + 0.9
    figure = new_figure(width, height)
    axes_grid = np.atleast_1d(figure.subplots(lines, columns, squeeze=False).ravel())
    cmap = matplotlib.colormaps["viridis"].with_extremes(bad=MISSING)
    # Over more than a decade (a lost setting beside good ones) a linear scale paints every good cell alike.
    logarithmic = low > 0 and high / low > LOG_SCALE_RATIO
    norm = matplotlib.colors.LogNorm(vmin=low, vmax=high) if logarithmic else matplotlib.colors.Normalize(low, high)
    image = None
    for axes, panel, (means, stds, counts) in zip(axes_grid, panels, grids, strict=False):
        image = axes.imshow(np.ma.masked_invalid(means), origin="lower", cmap=cmap, norm=norm, aspect="auto")
        for (i, j), mean in np.ndenumerate(means):
            if np.isfinite(mean):
                spread = f"±{format_like(stds[i, j], mean)}" if counts[i, j] > 1 else "1 seed"
                text, colour = f"{format_number(mean)}\n{spread}", _text_colour(image, mean)
            else:
                text, colour = "n/a", "0.3"
            axes.text(j, i, text, ha="center", va="center", fontsize=8, color=colour, gid="cell")
        axes.set_xticks(range(len(xs)), [value_label(x) for x in xs])
        axes.set_yticks(range(len(ys)), [value_label(y) for y in ys])
        axes.set_xlabel(x_key)
        axes.set_ylabel(y_key)
        axes.grid(False)
        axes.spines[:].set_visible(False)
        if panel:
            axes.set_title(", ".join(f"{k} = {value_label(v)}" for k, v in zip(panel_keys, panel, strict=True)))
    for axes in axes_grid[len(panels) :]:
        axes.set_visible(False)
    colourbar = figure.colorbar(image, ax=list(axes_grid[: len(panels)]), shrink=0.9)
    colourbar.set_label(metric_label(metric) + (", log scale" if logarithmic else ""))
    note = summary.skipped_note(metric)
    figure.suptitle(f"{metric_heading(metric)}, mean ± std over seeds\n{summary.title}" + (f"\n{note}" if note else ""))
    return figure
