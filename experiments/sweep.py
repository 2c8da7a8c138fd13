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
traceback and retried by the next invocation; the sweep goes on. A run whose worker process dies (the out-of-memory
killer) is run once more on a new worker; one that loses a second worker is recorded failed. ``summary.csv`` has one
row per run: its grid values, seed, status, lost workers (how many and why) and scalar metrics; ``sweep.json`` names
the sweep, its base scenario and its grid keys, and says where the runs ran and on how many numba threads each.

With KLD sampling on (``filter.kld_sampling``, the default), a grid value of ``filter.num_particles`` outside
``min_particles`` and ``max_particles`` is an error before anything runs too: the filter would not run it as given.
"""

from __future__ import annotations

import copy
import csv
import io
import itertools
import json
import math
import os
from dataclasses import dataclass
from pathlib import Path

from experiments.pool import DONE, execute_task, lost_workers, numba_threads, run_status, run_tasks
from experiments.results import METRICS_FILE, dumps_json, write_atomically
from experiments.runner import run_episode
from experiments.scenario import scenario_from_table
from experiments.tables import ScenarioError, TableReader, flatten, read_toml

SWEEP_FILE = "sweep.json"
"""Next to ``summary.csv``: the sweep's name, file, base scenario, grid keys, workers and numba threads per run."""
MAX_SEEDS = 10_000
"""The largest seed count a sweep file may ask for (``seeds = N``): more is a typo, not a sweep."""
MAX_RUNS = 100_000
"""The most runs (grid points x seeds) a sweep file may make: more is a typo, and expanding it would hang the loader
(each grid point is read through the strict loader, about 7 ms)."""
MAX_RUN_NAME = 250
"""Bytes of a run's folder name at most: file systems take 255, and the temporary ``.<name>.tmp`` adds 5."""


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
    """Set ``value`` at the dotted ``key`` of a nested table (numbers after dots index lists); in place.

    The table gets a copy of ``value``, so that a later key into it changes this table only.
    """
    value = copy.deepcopy(value)
    parts = key.split(".")
    node = table
    for depth, part in enumerate(parts):
        last = depth == len(parts) - 1
        if isinstance(node, list):
            if not (part.isascii() and part.isdigit()) or int(part) >= len(node):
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


def _base_table(path, base):
    """The path and the table (list defaults filled in, so that a grid key can index them) of a sweep's base.

    Raises
    ------
    ScenarioError
        Naming the sweep file, its ``base`` key and the path looked for (or the base's own problem).
    """
    candidate = Path(os.path.abspath(path.parent / base))
    looked_for = f"{candidate} ({base!r} from the sweep file's folder)"
    if not candidate.is_file():
        problem = "is a folder" if candidate.is_dir() else "does not exist"
        raise ScenarioError(f"{path}: base: expected a scenario file, but {looked_for} {problem}")
    base_path = candidate.resolve()
    try:
        table = read_toml(base_path)
        scenario = scenario_from_table(table, str(base_path), base_path.parent, base_path.stem)
    except ScenarioError as exc:
        raise ScenarioError(f"{path}: base: {exc}") from None
    except OSError as exc:
        raise ScenarioError(f"{path}: base: cannot read {looked_for}: {exc.strerror}") from None
    return base_path, copy.deepcopy(scenario.table)


def _value_label(value):
    """A grid value in a run's folder name: compact JSON without quotes, ``/`` as ``_`` (a TOML date as text)."""
    text = json.dumps(value, separators=(",", ":"), default=str)
    return text.replace("/", "_").replace('"', "")


PARTICLE_COUNT_KEY = "filter.num_particles"
"""The grid key of the filter's particle count, which KLD sampling overrides outside its bounds."""


def _check_particle_count(path, values, config):
    """Refuse a grid point whose ``filter.num_particles`` KLD sampling would not run.

    With ``kld_sampling`` on, the filter starts with ``num_particles`` clamped to ``min_particles`` and
    ``max_particles`` and then sets the count itself, so values outside those bounds would all run alike.

    Raises
    ------
    ScenarioError
        Naming the sweep file, the key, the value and the bounds, and what to set instead.
    """
    count = config.value("num_particles")
    low, high = config.value("min_particles"), config.value("max_particles")
    if not config.value("kld_sampling") or low <= count <= high:
        return
    clamped = min(max(count, low), high)
    raise ScenarioError(
        f"{path}: grid.{PARTICLE_COUNT_KEY}: expected a count within min_particles and max_particles ({low} to "
        f"{high}) with KLD sampling on, got {count} at the grid point {values}: the filter would start at {clamped} "
        "and let KLD sampling set the count; to sweep a fixed count set filter.kld_sampling = false in the sweep's "
        "[set] (or its base scenario), or sweep filter.min_particles"
    )


def load_sweep(path):
    """Read and expand a sweep file; raises ScenarioError naming the file and key of any problem."""
    path = Path(path)
    reader = TableReader(read_toml(path), str(path))
    name = reader.string("name", path.stem)
    if name in ("", ".", "..") or any(c in name for c in "/\\\0"):
        reader.fail("name", "a folder name (not empty, . or .., without / or \\)", name)
    base = reader.string("base")
    if isinstance(reader.table.get("seeds"), list):
        seeds = reader.integers("seeds", minimum=0)
    else:
        count = reader.integer("seeds", 1, minimum=1)
        if count > MAX_SEEDS:
            reader.fail("seeds", f"a count of at most {MAX_SEEDS} seeds", count)
        seeds = list(range(count))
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
    count = math.prod(len(values) for values in grid.values()) * len(seeds)
    if count > MAX_RUNS:
        sizes = " x ".join([*(str(len(values)) for values in grid.values()), f"{len(seeds)} seeds"])
        raise ScenarioError(f"{path}: grid: expected at most {MAX_RUNS} runs, got {sizes} = {count}")
    base_path, base = _base_table(path, base)
    for key, value in fixed.items():
        apply_dotted(base, key, value, f"{path}: set")
    keys = tuple(grid)
    runs = []
    labels = {}
    for combination in itertools.product(*(grid[k] for k in keys)):
        values = dict(zip(keys, combination, strict=True))
        label = "__".join(f"{k}={_value_label(v)}" for k, v in values.items())
        if label in labels:
            raise ScenarioError(
                f"{path}: grid: the grid points {labels[label]} and {values} would share the run folder name {label}"
            )
        labels[label] = values
        longest = f"{label}__seed={max(seeds)}" if label else f"seed={max(seeds)}"
        if len(longest.encode()) > MAX_RUN_NAME:
            raise ScenarioError(
                f"{path}: grid: the grid point {values} makes a run folder name of {len(longest.encode())} bytes, "
                f"more than the {MAX_RUN_NAME} a file system takes; use shorter values"
            )
        table = copy.deepcopy(base)
        for key, value in values.items():
            apply_dotted(table, key, value, f"{path}: grid")
        scenario = scenario_from_table(table, f"{path} (grid point {values})", base_path.parent, base_path.stem)
        if PARTICLE_COUNT_KEY in values:
            _check_particle_count(path, values, scenario.filter)
        for seed in seeds:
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
    where = {"scheduler": scheduler} if scheduler is not None else {"workers": workers or 1}
    threads = numba_threads(workers, scheduler)
    write_atomically(
        out_dir / SWEEP_FILE, dumps_json({**about, "runs": len(sweep.runs), **where, "numba_threads_per_run": threads})
    )
    try:
        run_tasks(sweep.runs, runs_dir, workers, scheduler, progress, command)
    finally:
        rows = summary_rows(sweep, runs_dir)
        write_atomically(out_dir / "summary.csv", summary_csv(sweep, rows))
    return rows


def summary_rows(sweep, runs_dir):
    """One dict per run of the sweep: name, grid values, seed, status, lost workers and the scalar metrics.

    ``lost_workers`` counts the attempts at the run whose worker process died (a run is run again once after a lost
    worker, then recorded failed); ``lost_reason`` says why the last of them was lost.
    """
    rows = []
    for spec in sweep.runs:
        row = {"run": spec.name, **spec.values, "seed": spec.seed, "status": run_status(runs_dir / spec.name)}
        lost = lost_workers(runs_dir / spec.name)
        row.update(lost_workers=len(lost), lost_reason=lost[-1].get("reason") if lost else None)
        if row["status"] == DONE:
            metrics = json.loads((runs_dir / spec.name / METRICS_FILE).read_text())
            row.update({k: v for k, v in metrics.items() if isinstance(v, (int, float, bool)) or v is None})
        rows.append(row)
    return rows


def summary_csv(sweep, rows):
    """The rows as CSV text; columns in a stable order (run, grid keys, seed, status, lost workers, then metrics)."""
    columns = ["run", *sweep.keys, "seed", "status", "lost_workers", "lost_reason"]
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
