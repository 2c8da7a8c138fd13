"""A sweep's ``summary.csv`` read for the figures: grid keys, finished runs, and statistics over seeds.

The grid keys are the columns between ``run`` and ``seed`` (:func:`experiments.sweep.summary_csv` writes them in
that order). Only runs with status ``done`` count; failed and pending ones are counted as skipped. A grid value is
kept as its CSV text (so that lists stay hashable) and parsed for ordering and labels: numbers sort numerically,
anything else keeps the order of the file. A metric's empty cell (NaN, or missing) reads as NaN and is left out of
the statistics.
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from experiments.results import RunFileError
from experiments.tables import is_number

METRIC_LABELS = {
    "rmse_xy_m": ("position RMSE", "m"),
    "p95_xy_m": ("95th-percentile position error", "m"),
    "max_xy_m": ("maximum position error", "m"),
    "final_xy_m": ("final position error", "m"),
    "rmse_theta_deg": ("heading RMSE", "deg"),
    "mean_convergence_pct": ("mean convergence", "%"),
    "convergence_rate_pct_per_s": ("convergence rate", "%/s"),
    "convergence_dips": ("convergence dips", "count"),
    "lost": ("lost", "fraction of runs"),
    "longest_lost_s": ("longest time lost", "s"),
    "collisions": ("collisions", "count"),
    "realtime_factor": ("real-time factor", "x"),
}
"""Metric column -> (name, unit) for axis labels."""
UNIT_SUFFIXES = (("_pct_per_s", "%/s"), ("_deg", "deg"), ("_pct", "%"), ("_m", "m"), ("_s", "s"))


@dataclass(frozen=True)
class SweepSummary:
    """The finished runs of a sweep.

    Attributes
    ----------
    name : str
        The sweep's folder name.
    scenario : str or None
        The scenario its runs ran (from the first finished run's manifest), if known.
    keys : tuple of str
        The grid keys, in the file's order.
    rows : list of dict
        One per finished run: the CSV cells as text, by column.
    skipped : dict of str to int
        How many runs were left out, by status (``failed``, ``pending``, ...).
    """

    name: str
    scenario: object
    keys: tuple
    rows: list
    skipped: dict

    @property
    def title(self):
        """``"sweep <name> (scenario <scenario>)"`` for figure titles."""
        return f"sweep {self.name}" + (f" (scenario {self.scenario})" if self.scenario else "")

    def values(self, key):
        """The distinct values (CSV text) of a grid key among the finished runs, in plotting order."""
        seen = list(dict.fromkeys(row[key] for row in self.rows))
        parsed = [parse_cell(v) for v in seen]
        if all(is_number(v) for v in parsed):
            return [text for _, text in sorted(zip(parsed, seen, strict=True))]
        return seen

    def metric(self, row, metric):
        """A run's metric as a float (NaN if empty or not a number; booleans as 0 or 1)."""
        value = parse_cell(row.get(metric, ""))
        if isinstance(value, bool):
            return float(value)
        return float(value) if is_number(value) else math.nan

    def seed_values(self, metric, keys=None):
        """The finite values of ``metric`` grouped by the values of ``keys`` (all grid keys by default).

        Returns
        -------
        dict of tuple to ndarray
            ``(value text, ...)`` in ``keys`` order -> the finite metric values of its runs.
        """
        keys = self.keys if keys is None else tuple(keys)
        groups = {}
        for row in self.rows:
            value = self.metric(row, metric)
            group = groups.setdefault(tuple(row[k] for k in keys), [])
            if math.isfinite(value):
                group.append(value)
        return {point: np.array(values, dtype=float) for point, values in groups.items()}

    def missing_values(self, metric):
        """How many finished runs have no value of ``metric``."""
        return sum(not math.isfinite(self.metric(row, metric)) for row in self.rows)

    def skipped_note(self, metric):
        """``"(3 of 8 runs skipped: 2 failed, 1 pending)"`` and runs without a value; ``""`` if none."""
        total = len(self.rows) + sum(self.skipped.values())
        parts = []
        if self.skipped:
            statuses = ", ".join(f"{count} {status}" for status, count in sorted(self.skipped.items()))
            parts.append(f"{sum(self.skipped.values())} of {total} runs skipped: {statuses}")
        missing = self.missing_values(metric)
        if missing:
            parts.append(f"{missing} finished run{'s' * (missing > 1)} without a value")
        return f"({'; '.join(parts)})" if parts else ""


def parse_cell(text):
    """A CSV cell as the JSON value it holds (number, bool, list, string); ``"True"``/``"False"`` as bools."""
    if text in ("True", "False"):
        return text == "True"
    try:
        return json.loads(text)
    except (json.JSONDecodeError, TypeError):
        return text


def value_label(text):
    """A grid value for a tick label: ``0.05``, ``true``, ``[0.1, 0.2]``, ``pure_pursuit``."""
    value = parse_cell(text)
    if is_number(value):
        return f"{value:g}"
    return json.dumps(value) if isinstance(value, (list, dict, bool)) else str(value)


def metric_name_unit(metric):
    """``("position RMSE", "m")`` for a metric column; other columns get a unit guessed from their suffix."""
    if metric in METRIC_LABELS:
        return METRIC_LABELS[metric]
    for suffix, unit in UNIT_SUFFIXES:
        if metric.endswith(suffix):
            return metric[: -len(suffix)].replace("_", " "), unit
    return metric.replace("_", " "), ""


def metric_heading(metric):
    """``"Position RMSE"``: a metric's name starting with a capital, for titles."""
    name = metric_name_unit(metric)[0]
    return name[:1].upper() + name[1:]


def metric_label(metric):
    """``"position RMSE (m)"``: an axis label for a metric column."""
    name, unit = metric_name_unit(metric)
    return f"{name} ({unit})" if unit else name


def read_summary(sweep_dir):
    """Read ``sweep_dir/summary.csv``; raises FileNotFoundError or RunFileError naming the file and the problem."""
    path = Path(sweep_dir) / "summary.csv"
    with path.open(newline="") as stream:
        reader = csv.DictReader(stream)
        header = reader.fieldnames or []
        rows = list(reader)
    for required in ("run", "seed", "status"):
        if required not in header:
            raise RunFileError(f"{path}: not a sweep summary: no {required!r} column (columns: {header})")
    keys = tuple(header[header.index("run") + 1 : header.index("seed")])
    skipped = {}
    for row in rows:
        if row["status"] != "done":
            skipped[row["status"] or "unknown"] = skipped.get(row["status"] or "unknown", 0) + 1
    done = [row for row in rows if row["status"] == "done"]
    name = Path(sweep_dir).resolve().name
    return SweepSummary(
        name=name, scenario=_scenario_name(Path(sweep_dir), done), keys=keys, rows=done, skipped=skipped
    )


def _scenario_name(sweep_dir, rows):
    """The scenario recorded in the first finished run's manifest (None if there is none to read)."""
    for row in rows:
        try:
            return json.loads((sweep_dir / "runs" / row["run"] / "manifest.json").read_text()).get("scenario")
        except (OSError, json.JSONDecodeError):
            continue
    return None
