"""A run's files: written atomically, read back for the figures.

A run directory holds

- ``scenario.resolved.toml``: the scenario with every default filled in (it reruns the run);
- ``manifest.json``: the command, the seed, the versions, the machine and the git state;
- ``timeseries.csv``: one row per scan, the columns of :data:`experiments.timeseries.TIMESERIES_COLUMNS`;
- ``events.json``: the disturbances, the collisions and the odometry warnings;
- ``particles.npz``: particle snapshots (``times`` ``(K,)`` s, ``particles`` ``(K, M, 3)``);
- ``metrics.json``: :func:`experiments.metrics.episode_metrics`, written last: a directory with it is complete.

Every file is written to a temporary name and renamed into place, so a crash never leaves half a file.
"""

from __future__ import annotations

import datetime
import importlib.metadata
import json
import math
import os
import platform
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from experiments.drive import seed_streams
from experiments.tables import read_toml
from experiments.timeseries import TIMESERIES_COLUMNS

PROJECT_ROOT = Path(__file__).resolve().parent.parent
DEFAULT_RESULTS_DIR = PROJECT_ROOT / "results"
METRICS_FILE = "metrics.json"
VERSIONED_PACKAGES = ("racelab", "numpy", "scipy", "numba", "pymunk", "gymnasium", "matplotlib", "dask")


def write_atomically(path, data):
    """Write ``data`` (str or bytes) to ``path`` through a temporary file in the same folder and a rename."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    mode = "w" if isinstance(data, str) else "wb"
    descriptor, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(descriptor, mode) as stream:
            stream.write(data)
        os.replace(temporary, path)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise


def json_ready(value):
    """``value`` with NaN and infinities as None and numpy scalars as Python numbers, for strict JSON."""
    if isinstance(value, dict):
        return {str(k): json_ready(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_ready(v) for v in value]
    if isinstance(value, (np.floating, float)):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    return value


def dumps_json(value):
    return json.dumps(json_ready(value), indent=2, allow_nan=False) + "\n"


def git_state(root=PROJECT_ROOT):
    """``{"sha", "dirty"}`` of the checkout at ``root``; sha ``"nogit"`` outside a git repository."""
    try:
        sha = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True, text=True, check=True
        ).stdout.strip()
        status = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"], cwd=root, capture_output=True, text=True
        ).stdout
        return {"sha": sha, "dirty": bool(status.strip())}
    except (OSError, subprocess.CalledProcessError):
        return {"sha": "nogit", "dirty": False}


def manifest(record, command=None, git=None):
    """The ``manifest.json`` dictionary of a run."""
    versions = {"python": platform.python_version()}
    for name in VERSIONED_PACKAGES:
        try:
            versions[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            versions[name] = None
    return {
        "command": list(sys.argv) if command is None else list(command),
        "scenario": record.scenario.name,
        "scenario_source": record.scenario.source,
        "map": str(record.scenario.map_path),
        "map_name": Path(record.scenario.map_path).stem,
        "seed": record.seed,
        "filter_seed": seed_streams(record.seed)[1],
        "finished_utc": utc_stamp(iso=True),
        "versions": versions,
        "machine": {"platform": platform.platform(), "machine": platform.machine(), "cpus": os.cpu_count()},
        "git": git_state() if git is None else git,
    }


def utc_stamp(iso=False):
    """Now in UTC: ``20261213T214501Z`` (for folder names) or ISO 8601."""
    now = datetime.datetime.now(datetime.timezone.utc)
    return now.isoformat(timespec="seconds") if iso else now.strftime("%Y%m%dT%H%M%SZ")


def new_run_dir(results_dir, scenario_name, git=None):
    """``results_dir/<scenario>/<UTC stamp>_<git sha>/`` (not created)."""
    sha = (git or git_state())["sha"]
    return Path(results_dir) / scenario_name / f"{utc_stamp()}_{sha}"


def timeseries_csv(timeseries):
    """The time series as CSV text with a header row (full float precision)."""
    table = np.column_stack([timeseries[name] for name in TIMESERIES_COLUMNS])
    lines = [",".join(TIMESERIES_COLUMNS)]
    lines += [",".join(repr(float(v)) for v in row) for row in table]
    return "\n".join(lines) + "\n"


def write_run(record, metrics, out_dir, command=None):
    """Write a run's files into ``out_dir`` (created if needed), ``metrics.json`` last; returns the folder."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    write_atomically(out_dir / "scenario.resolved.toml", record.scenario.resolved_toml())
    write_atomically(out_dir / "manifest.json", dumps_json(manifest(record, command)))
    write_atomically(out_dir / "timeseries.csv", timeseries_csv(record.timeseries))
    events = {"disturbances": record.disturbances, "collisions": record.collisions, "warnings": record.warnings}
    write_atomically(out_dir / "events.json", dumps_json(events))
    with tempfile.TemporaryFile() as buffer:
        np.savez_compressed(buffer, times=record.particle_times, particles=record.particles)
        buffer.seek(0)
        write_atomically(out_dir / "particles.npz", buffer.read())
    write_atomically(out_dir / METRICS_FILE, dumps_json(metrics))
    return out_dir


@dataclass(frozen=True)
class RunResult:
    """A finished run read back from its folder."""

    path: Path
    timeseries: dict
    metrics: dict
    events: dict
    particle_times: np.ndarray
    particles: np.ndarray
    manifest: dict
    settings: dict
    """The run's ``scenario.resolved.toml`` as a table (empty if the file is missing)."""


def is_run_dir(path):
    return (Path(path) / METRICS_FILE).is_file() and (Path(path) / "timeseries.csv").is_file()


def load_run(path):
    """Read a run folder written by :func:`write_run`; raises FileNotFoundError naming what is missing."""
    path = Path(path)
    for name in ("timeseries.csv", METRICS_FILE, "events.json", "manifest.json"):
        if not (path / name).is_file():
            raise FileNotFoundError(f"{path}: not a finished run: {name} is missing")
    table = np.loadtxt(path / "timeseries.csv", delimiter=",", skiprows=1, ndmin=2)
    header = (path / "timeseries.csv").read_text().split("\n", 1)[0].split(",")
    timeseries = {name: table[:, i] for i, name in enumerate(header)}
    particles_file = path / "particles.npz"
    if particles_file.is_file():
        with np.load(particles_file) as data:
            times, particles = data["times"], data["particles"]
    else:
        times, particles = np.zeros(0), np.zeros((0, 0, 3), dtype=np.float32)
    return RunResult(
        path=path,
        timeseries=timeseries,
        metrics=json.loads((path / METRICS_FILE).read_text()),
        events=json.loads((path / "events.json").read_text()),
        particle_times=times,
        particles=particles,
        manifest=json.loads((path / "manifest.json").read_text()),
        settings=read_toml(path / "scenario.resolved.toml") if (path / "scenario.resolved.toml").is_file() else {},
    )
