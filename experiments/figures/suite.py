"""The suite's figures, from its ``suite.json``: each case's error per seed, and every case at a glance.

:func:`case_figure` shows one case: the position RMSE and 95th-percentile error of each seed (a dot each), the
mean RMSE over seeds, the seeds that did not finish, and the lost threshold when the errors reach it.
:func:`summary_figure` has one row per case and one panel per metric (RMSE, % lost, the lost detector's recall and
false alarms and the relocalisation time when some run has them, the real-time factor), at most
:data:`MAX_PANEL_COLUMNS` panels a row: a dot per seed and a bar at the mean (with more than one seed), on a log
axis where the values span more than :data:`LOG_SPAN` times.
"""

from __future__ import annotations

import math

import numpy as np

from experiments.figures.style import (
    CYCLE,
    ESTIMATE,
    HIGHLIGHT,
    SERIES,
    format_number,
    new_figure,
    styled,
)
from experiments.metrics import LOST_ERROR_M

LOG_SPAN = 20.0
"""A panel whose positive values span more than this factor gets a log axis."""
LOST_LINE_SPAN = 20.0
"""The lost threshold is drawn when the y axis reaches it but not this many times further (where it would be a
line on the floor)."""
SCENARIO_COLOUR, LOG_COLOUR = CYCLE[0], CYCLE[3]
MAX_PANEL_COLUMNS = 3
SUMMARY_PANELS = (
    ("rmse_xy_m", "position RMSE (m)", True),
    ("lost_pct", "time lost, error > 0.5 m (%)", True),
    ("detection_recall_pct", "lost detector recall (%)", False),
    ("false_alarm_pct", "false alarms (% of tracking time)", False),
    ("relocalisation_s", "relocalisation after a kidnap (s)", False),
    ("realtime_factor", "real-time factor (x)", True),
)
"""``(metric, axis label, always drawn)``: the others are drawn when some run has a value."""


def _value(row, key):
    value = row.get(key)
    return float(value) if isinstance(value, (int, float)) and not isinstance(value, bool) else math.nan


def case_runs(suite, case):
    """The rows of ``case``'s runs, in seed order."""
    return sorted((row for row in suite["runs"] if row["case"] == case), key=lambda row: row["seed"])


def _use_log(values):
    positive = [v for v in values if math.isfinite(v) and v > 0]
    return len(positive) > 1 and max(positive) / min(positive) > LOG_SPAN


@styled
def case_figure(suite, case):
    """The position RMSE and p95 error of each seed of ``case``, with their mean.

    Parameters
    ----------
    suite : dict
        :func:`experiments.suite.read_suite`.
    case : str

    Returns
    -------
    matplotlib.figure.Figure
    """
    runs = case_runs(suite, case)
    entry = next(e for e in suite["cases"] if e["case"] == case)
    xs = np.arange(len(runs), dtype=float)
    rmse = np.array([_value(row, "rmse_xy_m") if row["status"] == "done" else math.nan for row in runs])
    p95 = np.array([_value(row, "p95_xy_m") if row["status"] == "done" else math.nan for row in runs])
    figure = new_figure(max(4.8, 2.4 + 0.55 * len(runs)), 3.6)
    axes = figure.add_subplot()
    axes.plot(xs, p95, "D", ms=6, mfc="none", mew=1.3, color=ESTIMATE, label="p95 position error", zorder=3)
    axes.plot(xs, rmse, "o", ms=7, color=SERIES, label="position RMSE", zorder=4)
    finite = rmse[np.isfinite(rmse)]
    if finite.size:
        mean = float(finite.mean())
        axes.axhline(mean, color=SERIES, lw=1.0, ls="--", label=f"mean RMSE {format_number(mean, 'm')}", zorder=2)
    known = np.concatenate([rmse, p95])
    known = known[np.isfinite(known)]
    top = 1.25 * float(known.max()) if known.size and known.max() > 0 else 1.0
    axes.set_ylim(0.0, top)
    if LOST_ERROR_M < top < LOST_LINE_SPAN * LOST_ERROR_M:
        axes.axhline(LOST_ERROR_M, color="0.35", lw=0.8, ls=":", label=f"lost: error above {LOST_ERROR_M:g} m")
    for x, row in zip(xs, runs, strict=True):
        if row["status"] != "done":
            axes.text(x, 0.04 * top, row["status"], ha="center", va="bottom", color=HIGHLIGHT, fontsize=8)
    axes.set_xticks(xs, [f"seed {row['seed']}" for row in runs])
    axes.set_xlim(-0.6, len(runs) - 0.4)
    axes.set_ylabel("position error (m)")
    kind = "robot log" if entry["kind"] == "log" else "scenario"
    figure.suptitle(f"{case} ({kind}): position error per seed")
    figure.legend(*axes.get_legend_handles_labels(), loc="outside lower center", ncol=2, frameon=False)
    return figure


def _case_label(entry):
    missing = entry["seeds"] - entry["done"]
    return entry["case"] + (f"\n({missing} of {entry['seeds']} not done)" if missing else "")


def _has_values(suite, key):
    return any(math.isfinite(_value(row, key)) for row in suite["runs"] if row["status"] == "done")


@styled
def summary_figure(suite):
    """Every case of the suite: one row per case, one panel per metric, a dot per seed and a bar at the mean.

    Parameters
    ----------
    suite : dict
        :func:`experiments.suite.read_suite`.

    Returns
    -------
    matplotlib.figure.Figure
    """
    from matplotlib.lines import Line2D

    entries = suite["cases"]
    panels = [(key, label) for key, label, always in SUMMARY_PANELS if always or _has_values(suite, key)]
    columns = min(len(panels), MAX_PANEL_COLUMNS)
    rows = -(-len(panels) // columns)
    figure = new_figure(1.8 + 2.9 * columns, 0.9 + rows * (0.8 + 0.3 * max(len(entries), 2)))
    axes_grid = figure.subplots(rows, columns, sharey=True, squeeze=False)
    for axes in axes_grid.ravel()[len(panels) :]:
        axes.set_visible(False)
    ys = np.arange(len(entries), dtype=float)
    single = max((entry["done"] for entry in entries), default=0) <= 1
    for axes, (key, label) in zip(axes_grid.ravel(), panels, strict=False):
        drawn = []
        for y, entry in zip(ys, entries, strict=True):
            runs = [row for row in case_runs(suite, entry["case"]) if row["status"] == "done"]
            values = np.array([_value(row, key) for row in runs])
            values = values[np.isfinite(values)]
            colour = SCENARIO_COLOUR if entry["kind"] == "scenario" else LOG_COLOUR
            if values.size:
                jitter = np.linspace(-0.15, 0.15, values.size) if values.size > 1 else np.zeros(1)
                axes.plot(values, y + jitter, "o", ms=6 if single else 4, color=colour, alpha=0.9 if single else 0.6)
                if values.size > 1:
                    axes.plot([values.mean()] * 2, [y - 0.32, y + 0.32], color="black", lw=1.6, zorder=4)
                drawn += values.tolist()
            else:
                axes.text(0.5, y, "n/a", transform=axes.get_yaxis_transform(), ha="center", va="center", color="0.5")
        if key.endswith("_pct"):
            axes.set_xlim(-4.0, 104.0)  # the whole range, so that 0 % and 100 % read as such
        elif _use_log(drawn):
            axes.set_xscale("log")
        elif drawn and min(drawn) >= 0:
            axes.set_xlim(left=0.0, right=max(max(drawn) * 1.1, 1e-9))
        axes.set_xlabel(label)
        axes.grid(axis="y", visible=False)
    axes_grid[0, 0].set_yticks(ys, [_case_label(entry) for entry in entries])
    axes_grid[0, 0].set_ylim(len(entries) - 0.5, -0.5)
    for axes in axes_grid[:, 0]:
        axes.tick_params(axis="y", labelleft=True)
    figure.suptitle(f"The benchmark suite, {seeds_text(suite.get('seeds') or [])}: every case at a glance")
    legend = [
        Line2D([], [], ls="none", marker="o", ms=5, color=SCENARIO_COLOUR, label="a scenario's seed"),
        Line2D([], [], ls="none", marker="o", ms=5, color=LOG_COLOUR, label="a robot log's seed"),
    ]
    if not single:
        legend.append(Line2D([], [], ls="none", marker="|", ms=10, mew=1.6, color="black", label="mean over seeds"))
    figure.legend(handles=legend, loc="outside lower center", ncol=3, frameon=False)
    return figure


def seeds_text(seeds):
    """``"seeds 0-4"``, ``"seeds 0, 3"``, ``"seed 0"``."""
    if len(seeds) > 2 and list(seeds) == list(range(seeds[0], seeds[-1] + 1)):
        return f"seeds {seeds[0]}-{seeds[-1]}"
    return ("seed " if len(seeds) == 1 else "seeds ") + ", ".join(map(str, seeds))
