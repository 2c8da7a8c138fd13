"""Sweeps: a base scenario, a grid over dotted keys and a list of seeds, run in parallel and resumable.

A sweep file (``scenarios/sweeps/*.toml``):

.. code-block:: toml

    name = "motion_noise"                      # default: the file's stem
    base = "../stata_disturbances.toml"        # required, relative to this file
    seeds = [0, 1, 2]                          # or a count: seeds = 3 means 0, 1, 2

    [set]                                      # dotted keys applied to every run
    "duration_s" = 30.0

    [grid]                                     # every combination of these values is run with every seed
    "filter.motion_noise.0" = [0.1, 0.2, 0.4]  # a number after a dot indexes a list
    "filter.motion_noise.2" = [0.2, 0.5]

Each combination with each seed is one run, built by applying the values to the base scenario's table and reading
it through the same strict loader (so a bad key or value is an error before anything runs). Runs execute on a
local process pool (``workers``) or on a Dask cluster (``scheduler``, through ``dask.distributed``) with
:func:`experiments.pool.run_tasks`: each worker returns its record and the parent writes it at once into
``runs/<name>/`` (a temporary folder renamed into place), so a crash or Ctrl-C loses only the runs in flight and
re-running the sweep skips the finished ones. A run that raises is recorded in ``runs/<name>/failed.json`` with its
traceback and retried by the next invocation; the sweep goes on. ``summary.csv`` has one row per run: its grid
values, seed, status and scalar metrics; ``sweep.json`` names the sweep, its base scenario and its grid keys.
"""

from __future__ import annotations

import copy
import csv
import io
import itertools
import json
import math
from dataclasses import dataclass
from pathlib import Path

from experiments.pool import execute_task, run_status, run_tasks
from experiments.results import METRICS_FILE, dumps_json, write_atomically
from experiments.runner import run_episode
from experiments.scenario import scenario_from_table
from experiments.tables import ScenarioError, TableReader, flatten, read_toml

SWEEP_FILE = "sweep.json"
"""Next to ``summary.csv``: the sweep's name, file, base scenario and grid keys."""


@dataclass(frozen=True)
class RunSpec:
    """One run of a sweep: its folder name, grid values, seed and the scenario table to build."""

    name: str
    values: dict
    seed: int
    table: dict
    source: str
    base_dir: str
    default_name: str

    def scenario(self):
        """The run's :class:`~experiments.scenario.Scenario`, read through the strict loader."""
        return scenario_from_table(self.table, self.source, self.base_dir, self.default_name)

    def run(self):
        """Run it in closed loop: its :class:`~experiments.runner.EpisodeRecord`."""
        return run_episode(self.scenario(), self.seed)

    def about(self):
        """What the run is, for its ``failed.json``: grid values and seed."""
        return {"values": self.values, "seed": self.seed}


@dataclass(frozen=True)
class Sweep:
    """A sweep file, read and expanded."""

    name: str
    source: str
    keys: tuple
    runs: tuple


def apply_dotted(table, key, value, source):
    """Set ``value`` at the dotted ``key`` of a nested table (numbers after dots index lists); in place."""
    parts = key.split(".")
    node = table
    for depth, part in enumerate(parts):
        last = depth == len(parts) - 1
        if isinstance(node, list):
            if not part.isdigit() or int(part) >= len(node):
                raise ScenarioError(f"{source}: {key}: {part!r} is not an index of a list of {len(node)} items")
            if last:
                node[int(part)] = value
            else:
                node = node[int(part)]
        elif isinstance(node, dict):
            if last:
                node[part] = value
            else:
                node = node.setdefault(part, {})
        else:
            raise ScenarioError(f"{source}: {key}: {'.'.join(parts[:depth])} is a value, not a table or a list")
    return table


def _base_table_with_defaults(base_path, table):
    """The base scenario's table with list defaults filled in, so that a grid key can index them."""
    scenario = scenario_from_table(table, str(base_path), base_path.parent, base_path.stem)
    return copy.deepcopy(scenario.table)


def _value_label(value):
    text = json.dumps(value, separators=(",", ":"))
    return text.replace("/", "_").replace('"', "")


def load_sweep(path):
    """Read and expand a sweep file; raises ScenarioError naming the file and key of any problem."""
    path = Path(path)
    reader = TableReader(read_toml(path), str(path))
    name = reader.string("name", path.stem)
    base_path = (path.parent / reader.string("base")).resolve()
    if isinstance(reader.table.get("seeds"), list):
        seeds = reader.integers("seeds", minimum=0)
    else:
        seeds = list(range(reader.integer("seeds", 1, minimum=1)))
    fixed = flatten(reader.section("set").table)
    grid = flatten(reader.section("grid").table)
    reader.finish()
    for key, values in grid.items():
        if not (isinstance(values, list) and values):
            raise ScenarioError(f"{path}: grid.{key}: expected a non-empty list of values, got {values!r}")
        repeated = sorted({repr(v) for v in values if values.count(v) > 1})
        if repeated:
            raise ScenarioError(f"{path}: grid.{key}: expected distinct values, got {', '.join(repeated)} twice")
    if len(set(seeds)) != len(seeds):
        raise ScenarioError(f"{path}: seeds: expected distinct seeds, got {seeds}")
    base = read_toml(base_path)
    base = _base_table_with_defaults(base_path, base)
    for key, value in fixed.items():
        apply_dotted(base, key, value, f"{path}: set")
    keys = tuple(grid)
    runs = []
    for combination in itertools.product(*(grid[k] for k in keys)):
        values = dict(zip(keys, combination, strict=True))
        table = copy.deepcopy(base)
        for key, value in values.items():
            apply_dotted(table, key, value, f"{path}: grid")
        scenario_from_table(table, f"{path} (grid point {values})", base_path.parent, base_path.stem)
        for seed in seeds:
            label = "__".join(f"{k}={_value_label(v)}" for k, v in values.items())
            run_name = f"{label}__seed={seed}" if label else f"seed={seed}"
            runs.append(RunSpec(run_name, values, seed, table, str(base_path), str(base_path.parent), base_path.stem))
    return Sweep(name=name, source=str(path), keys=keys, runs=tuple(runs))


execute_run = execute_task
"""Run one sweep point in a worker: :func:`experiments.pool.execute_task`."""


def run_sweep(sweep, out_dir, workers=None, scheduler=None, progress=None, command=None):
    """Run every unfinished run of ``sweep`` into ``out_dir/runs``; write ``summary.csv``; return its rows.

    Parameters
    ----------
    sweep : Sweep
    out_dir : path
    workers : int, optional
        Local processes (default 1); ignored with ``scheduler``.
    scheduler : str, optional
        A Dask scheduler address, ``tcp://host:8786``.
    progress : callable, optional
        Called as ``progress(done, total, name, status)`` after each run (and once at the start with name None).
    """
    out_dir = Path(out_dir)
    runs_dir = out_dir / "runs"
    runs_dir.mkdir(parents=True, exist_ok=True)
    about = {"name": sweep.name, "source": sweep.source, "base": sweep.runs[0].source, "keys": list(sweep.keys)}
    write_atomically(out_dir / SWEEP_FILE, dumps_json({**about, "runs": len(sweep.runs)}))
    try:
        run_tasks(sweep.runs, runs_dir, workers, scheduler, progress, command)
    finally:
        rows = summary_rows(sweep, runs_dir)
        write_atomically(out_dir / "summary.csv", summary_csv(sweep, rows))
    return rows


def summary_rows(sweep, runs_dir):
    """One dict per run of the sweep: name, grid values, seed, status and the scalar metrics."""
    rows = []
    for spec in sweep.runs:
        row = {"run": spec.name, **spec.values, "seed": spec.seed, "status": run_status(runs_dir / spec.name)}
        if row["status"] == "done":
            metrics = json.loads((runs_dir / spec.name / METRICS_FILE).read_text())
            row.update({k: v for k, v in metrics.items() if isinstance(v, (int, float, bool)) or v is None})
        rows.append(row)
    return rows


def summary_csv(sweep, rows):
    """The rows as CSV text; columns in a stable order (run, grid keys, seed, status, then metrics)."""
    columns = ["run", *sweep.keys, "seed", "status"]
    for row in rows:
        columns += [k for k in row if k not in columns]
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=columns, lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({c: csv_cell(row.get(c)) for c in columns})
    return buffer.getvalue()


def csv_cell(value):
    """Lists as JSON, missing values and non-finite numbers as empty cells."""
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return ""
    return json.dumps(value) if isinstance(value, (list, dict)) else value
