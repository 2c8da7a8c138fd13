"""A sweep metric against each grid key: mean ± std across seeds, one panel per key.

In the panel of one key, each combination of the other keys' values is a line of its own (shifted sideways a
little so that error bars do not hide each other), and each seed's value is a faint dot. With more than
:data:`MAX_LINES` combinations the others are pooled into one line. A sweep without grid keys gets one panel of
all its runs.
"""

from __future__ import annotations

import itertools

import numpy as np

from experiments.figures.style import CYCLE, new_figure, styled
from experiments.figures.sweep_summary import metric_heading, metric_label, parse_cell, value_label
from experiments.tables import is_number

MAX_LINES = 6
MAX_PANEL_COLUMNS = 3
DODGE = 0.03
"""Sideways shift between neighbouring lines, as a fraction of the x span (of one category on a category axis)."""


def seed_series(summary, metric, key):
    """The lines of ``key``'s panel (``key`` None: all runs as one point).

    Returns
    -------
    list of (label, dict of value text -> ndarray of finite seed values)
        One entry per combination of the other keys' values; the label is None when there is only one line.
    """
    if key is None:
        return [(None, {"": np.concatenate([np.zeros(0), *summary.seed_values(metric, ()).values()])})]
    others = [k for k in summary.keys if k != key]
    combinations = list(itertools.product(*(summary.values(k) for k in others)))
    if len(combinations) > MAX_LINES:
        pooled = summary.seed_values(metric, (key,))
        return [("other grid values pooled", {point[0]: values for point, values in pooled.items()})]
    groups = summary.seed_values(metric, (key, *others))
    lines = []
    for combination in combinations:
        label = ", ".join(f"{k} = {value_label(v)}" for k, v in zip(others, combination, strict=True)) or None
        series = {v: groups[(v, *combination)] for v in summary.values(key) if (v, *combination) in groups}
        if series:
            lines.append((label, series))
    return lines


def _x_axis(summary, key):
    """``(values, x positions, scale)``: numbers where all values are numbers, else 0, 1, ... ("category")."""
    if key is None:
        return [""], np.zeros(1), "category"
    values = summary.values(key)
    parsed = [parse_cell(v) for v in values]
    if not all(is_number(v) for v in parsed):
        return values, np.arange(len(values), dtype=float), "category"
    xs = np.array(parsed, dtype=float)
    wide = len(xs) > 1 and xs.min() > 0 and xs.max() / xs.min() >= 20
    return values, xs, "log" if wide else "linear"


def _dodged(xs, scale, shift):
    """``xs`` moved ``shift`` steps of :data:`DODGE` sideways on an axis of ``scale``."""
    if scale == "log":
        return xs * (xs.max() / xs.min()) ** (DODGE * shift)
    span = 1.0 if scale == "category" or xs.max() == xs.min() else xs.max() - xs.min()
    return xs + DODGE * shift * span * (3.0 if scale == "category" else 1.0)


def _draw_panel(axes, summary, metric, key):
    values, xs, scale = _x_axis(summary, key)
    lines = seed_series(summary, metric, key)
    for n, (label, series) in enumerate(lines):
        colour = CYCLE[n % len(CYCLE)]
        shifted = _dodged(xs, scale, n - (len(lines) - 1) / 2)
        points = [(x, series[v]) for v, x in zip(values, shifted, strict=True) if v in series and series[v].size]
        for x, seeds in points:
            axes.plot(np.full(seeds.size, x), seeds, "o", ms=3, color=colour, alpha=0.35, zorder=2)
        if points:
            axes.errorbar(
                np.array([x for x, _ in points]),
                np.array([seeds.mean() for _, seeds in points]),
                yerr=np.array([seeds.std(ddof=1) if seeds.size > 1 else 0.0 for _, seeds in points]),
                fmt="o-",
                ms=5,
                lw=1.2,
                capsize=3,
                color=colour,
                label=label,
                zorder=3,
                gid="seed-mean",
            )
    if scale == "log":
        axes.set_xscale("log")
        axes.minorticks_off()
    if key is None:
        runs = sum(seeds.size for seeds in lines[0][1].values())
        axes.set_xticks(xs, [f"all runs ({runs})"])
    else:
        axes.set_xticks(xs, [value_label(v) for v in values])
        axes.set_xlabel(key)
    axes.margins(x=0.15)
    axes.set_ylabel(metric_label(metric))
    if any(label for label, _ in lines):
        axes.legend(loc="upper center", bbox_to_anchor=(0.5, -0.22), fontsize=7, frameon=False)


@styled
def seeds_figure(summary, metric):
    """The mean ± std figure of ``metric`` against each grid key.

    Parameters
    ----------
    summary : SweepSummary
    metric : str

    Returns
    -------
    matplotlib.figure.Figure
    """
    keys = summary.keys or (None,)
    columns = min(len(keys), MAX_PANEL_COLUMNS)
    rows = -(-len(keys) // columns)
    figure = new_figure(max(6.5, 0.6 + 3.8 * columns), 1.4 + 3.4 * rows)
    axes_grid = figure.subplots(rows, columns, squeeze=False, sharey=True).ravel()
    for axes, key in zip(axes_grid, keys, strict=False):
        _draw_panel(axes, summary, metric, key)
    for axes in axes_grid[len(keys) :]:
        axes.set_visible(False)
    note = summary.skipped_note(metric)
    figure.suptitle(
        f"{metric_heading(metric)} across seeds: mean ± std (dots: single seeds)\n"
        f"{summary.title}" + (f"\n{note}" if note else "")
    )
    return figure
