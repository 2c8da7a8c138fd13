"""The whole benchmark in one command: every scenario and every robot log, over seeds, one table.

``racelab suite`` runs each scenario file that ``--scenarios`` matches (``scenarios/*.toml`` by default: a file
added there joins the next run) with each seed, and replays each CARMEN log of ``--real-data`` (imported once with
:func:`experiments.real_benchmark.prepare_log`, replayed with the filter's defaults) with each seed of the filter's
generator. A scenario or a log is a *case*; a case with one seed is a *run*.

Runs go through :func:`experiments.pool.run_tasks`, the sweeps' engine (local processes or a Dask cluster), into
``OUT/runs/<case>__seed=<n>/``, written atomically. Running the same command again skips every finished run whose
settings (its ``scenario.resolved.toml``) are still those the case resolves to now, so a killed suite resumes where
it stopped and a scenario or a filter default that changed is run again. A run that raises is kept as
``failed.json`` with its traceback and retried next time; a scenario file that does not read or a log that does
not import fails its runs the same way. A run whose worker process dies (the out-of-memory killer) is run once more
on a new worker, and recorded failed if it loses that one too. The suite always goes on.

The outputs, rewritten from the run folders at the end (also after Ctrl-C):

- ``suite.csv``: one row per case and seed (``status`` done, failed, pending or stale), then a ``mean`` and a
  ``worst`` row per case (``seed`` says which), each with every scalar metric;
- ``suite.md``: the table of :data:`COLUMNS`, one row per case, each cell the mean over the finished seeds and the
  worst seed in brackets, ready to paste into the README;
- ``suite.json``: the seeds, the cases' rows and the runs' rows;
- ``figures/``: each case's RMSE per seed (``case_<case>``) and the suite's summary (``summary``).
"""

from __future__ import annotations

import csv
import glob
import io
import json
import math
import time
import traceback
from dataclasses import dataclass
from pathlib import Path

from experiments.pool import DONE, FAILED, FAILED_FILE, PENDING, lost_workers, numba_threads, run_status, run_tasks
from experiments.real_benchmark import LogReplay, find_logs, log_name, prepare_log
from experiments.results import (
    METRICS_FILE,
    PROJECT_ROOT,
    RunFileError,
    dumps_json,
    git_state,
    read_run_file,
    utc_stamp,
    write_atomically,
)
from experiments.scenario import scenario_from_table
from experiments.sweep import RunSpec, csv_cell
from experiments.tables import ScenarioError, read_toml

DEFAULT_SEEDS = (0, 1, 2, 3, 4)
DEFAULT_SCENARIOS = str(PROJECT_ROOT / "scenarios" / "*.toml")
DEFAULT_REAL_DATA = PROJECT_ROOT.parent / "shared" / "data" / "carmen"
"""The course's robot logs, next to the checkout (``../shared/data/carmen``), used when the folder exists."""
SUITE_FILE = "suite.json"
RUNS_DIR = "runs"
DATASETS_DIR = "datasets"
STALE = "stale"
"""A finished run made with other settings than the case's now (shown until it is run again; not averaged)."""
SCENARIO, LOG = "scenario", "log"


@dataclass(frozen=True)
class Column:
    """A column of the suite's table: the run metric, its header, which seed is the worst, and its decimals."""

    key: str
    header: str
    worst: str
    """``"max"`` or ``"min"``: the seed with the largest (smallest) value is the worst."""
    decimals: int


COLUMNS = (
    Column("rmse_xy_m", "RMSE xy m", "max", 3),
    Column("p95_xy_m", "p95 xy m", "max", 3),
    Column("lost_pct", "% lost", "max", 1),
    Column("detection_recall_pct", "recall %", "min", 0),
    Column("false_alarm_pct", "false alarm %", "max", 1),
    Column("detection_delay_s", "delay s", "max", 2),
    Column("relocalisation_s", "reloc s", "max", 2),
    Column("mean_num_particles", "particles", "max", 0),
    Column("realtime_factor", "x real time", "min", 1),
)
"""The table's metrics (see experiments.metrics): each cell is the mean over seeds and the worst seed."""
LEGEND = (
    "Each cell: the mean over the finished seeds (the worst seed). % lost: time with the position error above "
    "0.5 m; recall: % of the lost time the lost detector flags; false alarm: % of the tracking time it flags; "
    "delay: s from losing the pose to the first flag; reloc: s from a kidnap until the error stays under 0.2 m "
    "for 1 s (runs with a kidnap); particles: mean particle count; x real time: sim time / wall time of the "
    "closed loop (log time / replay time for a log); n/a: no value (no detector column, never lost, no kidnap)."
)


@dataclass(frozen=True)
class ScenarioRun(RunSpec):
    """One seed of a scenario case: a sweep run without grid values, with what the suite needs besides."""

    case: str = ""
    settings: str = ""
    """The resolved scenario (TOML) a finished run's ``scenario.resolved.toml`` must hold to be skipped."""
    cost: float = 0.0
    """A guess of the run's work (s x particles x beams), to start the longest runs first."""

    def about(self):
        """For its ``failed.json``: the case, the scenario file and the seed."""
        return {"case": self.case, "scenario": self.source, "seed": self.seed}


@dataclass(frozen=True)
class ReplayRun:
    """One seed of a robot log case: the imported log replayed with the filter's defaults."""

    name: str
    case: str
    seed: int
    log: LogReplay
    cost: float = 0.0

    @property
    def settings(self):
        """The replay's settings (TOML) a finished run's ``scenario.resolved.toml`` must hold to be skipped."""
        return self.log.source(self.seed).resolved_toml()

    def run(self):
        """Replay the log: the EpisodeRecord."""
        return self.log.replay(self.seed)

    def about(self):
        """For its ``failed.json``: the case, the log and the seed."""
        return {"case": self.case, "log": self.log.log, "seed": self.seed}


@dataclass(frozen=True)
class BrokenRun:
    """A run of a case that cannot be set up (a scenario that does not read, a log that does not import)."""

    name: str
    case: str
    seed: int
    source: str
    reason: str
    settings: str | None = None
    """None: a broken case's old run folder never counts as finished."""
    cost: float = 0.0

    def run(self):
        """Fail with the reason, so that the run is recorded as failed (and tried again next time)."""
        raise RuntimeError(self.reason)

    def about(self):
        """For its ``failed.json``: the case, the file and the seed."""
        return {"case": self.case, "source": self.source, "seed": self.seed}


@dataclass(frozen=True)
class Case:
    """A scenario or a log and its runs, one per seed (in seed order)."""

    name: str
    kind: str
    source: str
    description: str
    runs: tuple


def parse_seeds(text):
    """``"0-4"``, ``"0,2,7"``, ``"3"`` or a mix (``"0-2,5"``) as a tuple of distinct non-negative seeds.

    Raises
    ------
    ValueError
        Naming what is wrong.
    """
    seeds = []
    for item in text.split(","):
        first, dash, last = item.strip().partition("-")
        if not (first.isdigit() and (not dash or last.isdigit())):
            raise ValueError(f"expected seeds like 0-4 or 0,1,2 (non-negative integers), got {text!r}")
        low, high = int(first), int(last) if dash else int(first)
        if high < low:
            raise ValueError(f"{item.strip()!r}: a range runs from low to high")
        seeds += range(low, high + 1)
    repeated = sorted({seed for seed in seeds if seeds.count(seed) > 1})
    if repeated:
        raise ValueError(f"expected distinct seeds, got {', '.join(map(str, repeated))} twice in {text!r}")
    return tuple(seeds)


def run_name(case, seed):
    """A run's folder name: ``<case>__seed=<n>``."""
    return f"{case.replace('/', '_')}__seed={seed}"


def scenario_files(pattern=DEFAULT_SCENARIOS):
    """The scenario files ``pattern`` (a glob, ``**`` allowed) matches, as absolute paths sorted by path."""
    return sorted(Path(path).resolve() for path in glob.glob(str(pattern), recursive=True) if Path(path).is_file())


def scenario_case(path, seeds):
    """The case of a scenario file; one that does not read becomes a case whose runs fail with the reason."""
    path = Path(path)
    try:
        table = read_toml(path)
        scenario = scenario_from_table(table, str(path), path.parent, path.stem)
    except Exception as exc:  # a file being written as the suite starts, say: its runs fail, the others go on
        reason = str(exc) if isinstance(exc, ScenarioError) else f"{path}:\n{traceback.format_exc()}"
        runs = tuple(BrokenRun(run_name(path.stem, s), path.stem, s, str(path), reason) for s in seeds)
        return Case(path.stem, SCENARIO, str(path), "the scenario file does not read", runs)
    work = scenario.duration * scenario.filter.num_particles * scenario.filter.sensor.num_beams_per_particle
    runs = tuple(
        ScenarioRun(
            name=run_name(scenario.name, seed),
            values={},
            seed=seed,
            table=table,
            source=str(path),
            base_dir=str(path.parent),
            default_name=path.stem,
            case=scenario.name,
            settings=scenario.resolved_toml(),
            cost=work,
        )
        for seed in seeds
    )
    return Case(scenario.name, SCENARIO, str(path), scenario.description, runs)


def log_case(log, seeds, datasets_dir, say=print):
    """The case of a robot log, imported once into ``datasets_dir/<log>``; a log that does not import fails its
    runs with the reason."""
    name = log_name(Path(log))
    try:
        say(f"{name}: importing {log} (reused while the log is unchanged)")
        replay = prepare_log(Path(log), Path(datasets_dir) / name)
    except Exception:
        reason = f"{log} could not be imported:\n{traceback.format_exc()}"
        runs = tuple(BrokenRun(run_name(name, s), name, s, str(log), reason) for s in seeds)
        return Case(name, LOG, str(log), "the log does not import", runs)
    runs = tuple(ReplayRun(run_name(name, seed), name, seed, replay) for seed in seeds)
    return Case(name, LOG, str(log), f"robot log, lidar max range {replay.lidar_max_range:g} m", runs)


def is_current(task, runs_dir):
    """Whether ``runs_dir/<name>`` holds a finished run of ``task`` made with the task's settings."""
    folder = Path(runs_dir) / task.name
    if run_status(folder) != DONE or task.settings is None:
        return False
    resolved = folder / "scenario.resolved.toml"
    return resolved.is_file() and resolved.read_text() == task.settings


def plan_suite(scenarios, logs, seeds, out_dir, say=print):
    """The cases of the suite: one per scenario file, then one per log (each log imported once).

    Raises
    ------
    ScenarioError
        When two cases would have the same name (two scenario files named alike, or a scenario named as a log).
    """
    cases = [scenario_case(path, seeds) for path in scenarios]
    cases += [log_case(log, seeds, Path(out_dir) / DATASETS_DIR, say) for log in logs]
    sources = {}
    for case in cases:
        sources.setdefault(case.name, []).append(case.source)
    clashes = {name: paths for name, paths in sources.items() if len(paths) > 1}
    if clashes:
        listing = "; ".join(f"{name}: {', '.join(paths)}" for name, paths in clashes.items())
        raise ScenarioError(f"cases with the same name (a scenario's name key renames it): {listing}")
    return cases


def run_suite(cases, out_dir, workers=None, scheduler=None, progress=None, say=print, command=None):
    """Run every run of ``cases`` that is not finished with its current settings; write the tables.

    Parameters
    ----------
    cases : list of Case
        From :func:`plan_suite`.
    out_dir : path
    workers : int, optional
        Local worker processes (default 1); ignored with ``scheduler``.
    scheduler : str, optional
        A Dask scheduler address, ``tcp://host:8786``.
    progress : callable, optional
        ``progress(done, total, name, status)``, as for :func:`experiments.pool.run_tasks`.
    say : callable
        Hears what is done, one line at a time.

    Returns
    -------
    dict
        The suite (what ``suite.json`` holds): ``cases`` (one row per case) and ``runs`` (one row per run).
    """
    out_dir = Path(out_dir)
    runs_dir = out_dir / RUNS_DIR
    tasks = [task for case in cases for task in case.runs]
    stale = [t.name for t in tasks if run_status(runs_dir / t.name) == DONE and not is_current(t, runs_dir)]
    if stale:
        listing = ", ".join(stale[:6]) + (f" and {len(stale) - 6} more" if len(stale) > 6 else "")
        say(f"{len(stale)} finished run(s) were made with other settings; running them again: {listing}")
    threads = numba_threads(workers, scheduler)
    started = time.perf_counter()
    try:
        ordered = sorted(tasks, key=lambda task: -task.cost)  # the longest first, so that no worker idles at the end
        run_tasks(ordered, runs_dir, workers, scheduler, progress, command, finished=is_current)
    finally:
        suite = write_suite(cases, out_dir, runs_wall_s=time.perf_counter() - started, numba_threads_per_run=threads)
    return suite


def _number(value):
    """A metric as a float: NaN for None, a missing value or a non-number; booleans as 0 or 1."""
    if isinstance(value, bool):
        return float(value)
    return float(value) if isinstance(value, (int, float)) else math.nan


def _failure_error(folder):
    """The last line of the traceback in a failed run's ``failed.json`` ("" if it has none).

    A ``failed.json`` that does not read (damaged since it was written: not JSON, not an object with a traceback
    string) gives the :class:`~experiments.results.RunFileError` naming it instead; the run stays
    failed, and is run again next time as every failed run is.
    """
    try:
        text = read_run_file(Path(folder) / FAILED_FILE, _read_traceback).strip()
    except RunFileError as exc:
        return str(exc)
    return text.splitlines()[-1] if text else ""


def _read_traceback(path):
    failure = json.loads(path.read_text())
    if not (isinstance(failure, dict) and isinstance(failure.get("traceback", ""), str)):
        raise ValueError(f"expected a JSON object with a traceback string, got {json.dumps(failure)[:80]}")
    return failure.get("traceback", "")


def run_rows(cases, runs_dir):
    """One row per run: case, kind, seed, status, folder, source, the error of a failed run, the workers it lost
    (``lost_workers``, ``lost_reason``: see :func:`experiments.pool.lost_workers`) and the scalar metrics."""
    rows = []
    for case in cases:
        for task in case.runs:
            folder = Path(runs_dir) / task.name
            status = run_status(folder)
            if status == DONE and not is_current(task, runs_dir):
                status = STALE
            row = {"case": case.name, "kind": case.kind, "seed": task.seed, "status": status, "run": task.name}
            row["source"] = case.source
            if status == FAILED:
                row["error"] = _failure_error(folder)
            lost = lost_workers(folder)
            row.update(lost_workers=len(lost), lost_reason=lost[-1].get("reason") if lost else None)
            if status in (DONE, STALE):
                metrics = json.loads((folder / METRICS_FILE).read_text())
                row.update({k: v for k, v in metrics.items() if isinstance(v, (int, float, bool)) or v is None})
            rows.append(row)
    return rows


def _aggregate(values, worst):
    """``(mean, worst)`` of the finite values (NaN, NaN for none)."""
    finite = [v for v in values if math.isfinite(v)]
    if not finite:
        return math.nan, math.nan
    return sum(finite) / len(finite), (max if worst == "max" else min)(finite)


def case_rows(cases, rows):
    """One row per case: counts of its runs by status and, over its finished runs, each column's mean and worst.

    The relocalisation time is averaged over the finished runs that had a kidnap and relocalised; its worst is
    NaN when one of them never relocalised (``relocalised_runs`` < ``kidnap_runs``).
    """
    table = []
    for case in cases:
        mine = [row for row in rows if row["case"] == case.name]
        done = [row for row in mine if row["status"] == DONE]
        entry = {"case": case.name, "kind": case.kind, "source": case.source, "description": case.description}
        entry["seeds"] = len(mine)
        for status in (DONE, FAILED, PENDING, STALE):
            entry[status] = sum(row["status"] == status for row in mine)
        for column in COLUMNS:
            if column.key == "relocalisation_s":
                continue
            values = [_number(row.get(column.key)) for row in done]
            entry[f"{column.key}_mean"], entry[f"{column.key}_worst"] = _aggregate(values, column.worst)
        kidnapped = [row for row in done if _number(row.get("kidnaps")) > 0]
        times = [_number(row.get("relocalisation_s")) for row in kidnapped]
        mean, slowest = _aggregate(times, "max")
        entry["kidnap_runs"] = len(kidnapped)
        entry["relocalised_runs"] = sum(math.isfinite(v) for v in times)
        entry["relocalisation_s_mean"] = mean
        entry["relocalisation_s_worst"] = slowest if entry["relocalised_runs"] == len(kidnapped) else math.nan
        table.append(entry)
    return table


def _format(value, decimals):
    """``value`` with ``decimals`` (none from 100 up), ``n/a`` for NaN."""
    if not math.isfinite(value):
        return "n/a"
    return f"{value:.{decimals if abs(value) < 100 else 0}f}"


def table_cell(entry, column):
    """A case's cell: ``mean (worst)``, the one value of a single finished run, or ``n/a``."""
    mean, worst = entry[f"{column.key}_mean"], entry[f"{column.key}_worst"]
    if column.key == "relocalisation_s":
        kidnapped, relocalised = entry["kidnap_runs"], entry["relocalised_runs"]
        if not kidnapped:
            return "n/a"
        if not relocalised:
            return "never"
        if relocalised < kidnapped:
            return f"{_format(mean, column.decimals)} ({kidnapped - relocalised} of {kidnapped} never)"
    if entry[DONE] == 1 or not math.isfinite(mean):
        return _format(mean, column.decimals)
    return f"{_format(mean, column.decimals)} ({_format(worst, column.decimals)})"


def seeds_cell(entry):
    """``5``, or ``3 of 5 (1 failed, 1 pending)`` when some runs are not finished."""
    if entry[DONE] == entry["seeds"]:
        return str(entry["seeds"])
    others = ", ".join(f"{entry[s]} {s}" for s in (FAILED, PENDING, STALE) if entry[s])
    return f"{entry[DONE]} of {entry['seeds']} ({others})"


def markdown_table(entries):
    """The suite's table in Markdown, its columns padded so that it reads as text too."""
    header = ["case", "seeds", *(column.header for column in COLUMNS)]
    lines = [[e["case"], seeds_cell(e), *(table_cell(e, column) for column in COLUMNS)] for e in entries]
    widths = [max(len(line[i]) for line in [header, *lines]) for i in range(len(header))]

    def row(cells):
        return "| " + " | ".join(cell.ljust(width) for cell, width in zip(cells, widths, strict=True)) + " |"

    rule = "| " + " | ".join("-" * width for width in widths) + " |"
    return "\n".join([row(header), rule, *(row(line) for line in lines)])


def suite_csv(rows, entries):
    """The runs' rows, then each case's ``mean`` and ``worst`` rows, as CSV text (empty cells for no value)."""
    summary = []
    for entry in entries:
        for which in ("mean", "worst"):
            status = f"{entry[DONE]} of {entry['seeds']} done"
            row = {"case": entry["case"], "kind": entry["kind"], "seed": which, "status": status}
            row.update({column.key: entry[f"{column.key}_{which}"] for column in COLUMNS})
            summary.append(row)
    columns = ["case", "kind", "seed", "status", "run", "source", "error", *(column.key for column in COLUMNS)]
    for row in rows:
        columns += [key for key in row if key not in columns]
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=columns, lineterminator="\n")
    writer.writeheader()
    for row in [*rows, *summary]:
        writer.writerow({c: csv_cell(row.get(c)) for c in columns})
    return buffer.getvalue()


def write_suite(cases, out_dir, runs_wall_s=None, numba_threads_per_run=None):
    """Write ``suite.csv``, ``suite.md`` and ``suite.json`` from the run folders; returns the suite dict.

    Parameters
    ----------
    cases : list of Case
    out_dir : path
    runs_wall_s : float, optional
        Wall time of the runs of this invocation, s (kept in ``suite.json``).
    numba_threads_per_run : int, optional
        The numba threads each run of this invocation computed on (kept in ``suite.json``).
    """
    out_dir = Path(out_dir)
    rows = run_rows(cases, out_dir / RUNS_DIR)
    entries = case_rows(cases, rows)
    seeds = sorted({task.seed for case in cases for task in case.runs})
    suite = {
        "seeds": seeds,
        "written_utc": utc_stamp(iso=True),
        "git": git_state(),
        "runs_wall_s": runs_wall_s,
        "numba_threads_per_run": numba_threads_per_run,
        "columns": [{"key": c.key, "header": c.header, "worst": c.worst} for c in COLUMNS],
        "cases": entries,
        "runs": rows,
    }
    write_atomically(out_dir / "suite.csv", suite_csv(rows, entries))
    write_atomically(out_dir / "suite.md", f"{markdown_table(entries)}\n\n{LEGEND}\n")
    write_atomically(out_dir / SUITE_FILE, dumps_json(suite))
    return suite


def read_suite(suite_dir):
    """Read ``suite_dir/suite.json`` (JSON nulls as NaN in the metric columns); FileNotFoundError if missing,
    :class:`~experiments.results.RunFileError` naming it if it does not read."""
    path = Path(suite_dir) / SUITE_FILE
    try:
        suite = json.loads(path.read_text())
    except ValueError as exc:
        raise RunFileError(f"{path}: does not read as the file a suite writes: {exc}") from None
    for entry in suite["cases"]:
        for key, value in entry.items():
            if key.endswith(("_mean", "_worst")) and value is None:
                entry[key] = math.nan
    return suite


def find_real_logs(folder, required):
    """The CARMEN logs of ``folder``; with ``required`` False, none (instead of an error) when it has none."""
    if folder is None:
        return []
    if not required and not Path(folder).is_dir():
        return []
    try:
        return find_logs(folder)
    except FileNotFoundError:
        if required:
            raise
        return []
