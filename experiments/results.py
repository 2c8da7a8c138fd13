"""A run's files: written atomically, read back for the figures.

A run directory holds

- ``scenario.resolved.toml``: the scenario with every default filled in (it reruns the run);
- ``manifest.json``: the command, the seed, the versions, the machine and the git state;
- ``timeseries.csv``: one row per scan, the columns of :data:`experiments.timeseries.TIMESERIES_COLUMNS`;
- ``events.json``: the disturbances, the collisions and the odometry warnings;
- ``particles.npz``: particle snapshots (``times`` ``(K,)`` s, ``particles`` ``(K, M, 3)``);
- ``metrics.json``: :func:`experiments.metrics.episode_metrics`, written last: a directory with it is complete.

Every file is written to a temporary name, synced to disk and renamed into place, so a crash never leaves half a
file, and gets the mode ``open()`` would give it (0o666 less the umask). A run whose other files could not all be
written gets no ``metrics.json``, and a ``metrics.json`` that does not read (empty, not JSON) does not count.
"""

from __future__ import annotations

import datetime
import errno
import importlib.metadata
import json
import math
import os
import platform
import secrets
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
    """Write ``data`` (str or bytes) to ``path`` through a temporary file in the same folder and a rename.

    The file is synced to disk before the rename and the folder after it, so that after a crash ``path`` holds
    either its old or its new contents, never an empty file. Its mode is 0o666 less the umask, as with ``open()``.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    mode = "w" if isinstance(data, str) else "wb"
    descriptor, temporary = _new_temporary_file(path)
    try:
        with os.fdopen(descriptor, mode) as stream:
            stream.write(data)
            stream.flush()
            os.fsync(stream.fileno())
        os.replace(temporary, path)
    except BaseException:
        temporary.unlink(missing_ok=True)
        raise
    fsync_folder(path.parent)


def _new_temporary_file(path):
    """``(descriptor, path)`` of a new hidden file next to ``path``.

    Created by ``os.open`` with mode 0o666 so that the system applies the umask (and a folder's default ACL), as
    ``open()`` does; ``tempfile.mkstemp`` would give 0o600 whatever the umask.
    """
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0)
    while True:
        temporary = path.parent / f".{path.name}.{secrets.token_hex(4)}.tmp"
        try:
            return os.open(temporary, flags, 0o666), temporary
        except FileExistsError:
            continue


def fsync_folder(folder):
    """Sync ``folder``'s entries (a rename into it) to disk; nothing where folders cannot be opened or synced."""
    try:
        descriptor = os.open(folder, os.O_RDONLY)
    except OSError:
        return  # Windows cannot open a folder
    try:
        os.fsync(descriptor)
    except OSError as exc:
        if exc.errno not in (errno.EINVAL, errno.ENOTSUP):  # file systems that cannot sync a folder
            raise
    finally:
        os.close(descriptor)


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
    """Create and return a new folder ``results_dir/<scenario>/<UTC stamp>_<git sha>/``.

    Each call gets a folder of its own, also when runs finish in the same second, in threads or processes: the
    folder is made with ``os.mkdir``, which fails if it exists, and a taken name gets the next free suffix
    ``_2``, ``_3``, ... (``20261213T214501Z_abc1234_2``).
    """
    sha = (git or git_state())["sha"]
    parent = Path(results_dir) / scenario_name
    parent.mkdir(parents=True, exist_ok=True)
    name = f"{utc_stamp()}_{sha}"
    candidate, number = parent / name, 1
    while True:
        try:
            os.mkdir(candidate)
            return candidate
        except FileExistsError:
            number += 1
            candidate = parent / f"{name}_{number}"


def timeseries_csv(timeseries):
    """The time series as CSV text with a header row (full float precision)."""
    table = np.column_stack([timeseries[name] for name in TIMESERIES_COLUMNS])
    lines = [",".join(TIMESERIES_COLUMNS)]
    lines += [",".join(repr(float(v)) for v in row) for row in table]
    return "\n".join(lines) + "\n"


class RunWriteError(OSError):
    """Files of a finished run that could not be written; the run then has no ``metrics.json``.

    ``failures`` maps each file's name to the exception that stopped it.
    """

    def __init__(self, message, failures=None):
        super().__init__(message)
        self.failures = dict(failures or {})


def particles_npz(record):
    """The particle snapshots of ``record`` as the bytes of ``particles.npz``."""
    with tempfile.TemporaryFile() as buffer:
        np.savez_compressed(buffer, times=record.particle_times, particles=record.particles)
        buffer.seek(0)
        return buffer.read()


def write_run(record, metrics, out_dir, command=None):
    """Write a run's files into ``out_dir`` (created if needed), ``metrics.json`` last; returns the folder.

    A file that cannot be written does not stop the others: every file that can be written is, then
    :class:`RunWriteError` names those that could not and why. ``metrics.json`` is written only when all the
    others were, so an incomplete folder never counts as a finished run (an older run's ``metrics.json`` in
    ``out_dir`` is removed first).

    Raises
    ------
    RunWriteError
        If ``out_dir`` cannot be made or some files could not be written.
    """
    out_dir = Path(out_dir)
    events = {"disturbances": record.disturbances, "collisions": record.collisions, "warnings": record.warnings}
    contents = {
        "scenario.resolved.toml": record.scenario.resolved_toml,
        "manifest.json": lambda: dumps_json(manifest(record, command)),
        "timeseries.csv": lambda: timeseries_csv(record.timeseries),
        "events.json": lambda: dumps_json(events),
        "particles.npz": lambda: particles_npz(record),
        METRICS_FILE: lambda: dumps_json(metrics),
    }
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        (out_dir / METRICS_FILE).unlink(missing_ok=True)
    except OSError as exc:
        message = f"{out_dir}: none of the run's files could be written: cannot use the folder ({exc})"
        raise RunWriteError(message, dict.fromkeys(contents, exc)) from exc
    failures = {}
    for name, content in contents.items():
        if name == METRICS_FILE and failures:
            break
        try:
            write_atomically(out_dir / name, content())
        except Exception as exc:  # whatever stops one file must not cost the others
            failures[name] = exc
    if failures:
        reasons = "; ".join(f"{name} ({type(exc).__name__}: {exc})" for name, exc in failures.items())
        raise RunWriteError(
            f"{out_dir}: the run finished but {len(failures)} of its files could not be written: {reasons}. "
            f"The folder has no {METRICS_FILE}, so it does not count as a finished run.",
            failures,
        ) from next(iter(failures.values()))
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


def read_metrics(run_dir):
    """The ``metrics.json`` of a run folder as a dict; None if it is missing or does not read (empty, not JSON).

    A folder counts as a finished run only when this is not None.
    """
    try:
        metrics = json.loads((Path(run_dir) / METRICS_FILE).read_text())
    except (OSError, ValueError):
        return None
    return metrics if isinstance(metrics, dict) else None


def is_run_dir(path):
    """Whether ``path`` holds a finished run: a ``metrics.json`` that reads and a ``timeseries.csv``."""
    return (Path(path) / "timeseries.csv").is_file() and read_metrics(path) is not None


class RunFileError(ValueError):
    """A result file that is there but does not read (changed or damaged since it was written); the message names
    the file and what was expected."""


def load_run(path):
    """Read a run folder written by :func:`write_run`.

    Raises
    ------
    FileNotFoundError
        Naming the file that is missing.
    RunFileError
        Naming the file that does not read.
    """
    path = Path(path)
    for name in ("timeseries.csv", METRICS_FILE, "events.json", "manifest.json"):
        if not (path / name).is_file():
            raise FileNotFoundError(f"{path}: not a finished run: {name} is missing")
    metrics = read_metrics(path)
    if metrics is None:
        raise FileNotFoundError(f"{path}: not a finished run: {METRICS_FILE} does not read (empty or not JSON)")
    particles_file = path / "particles.npz"
    if particles_file.is_file():
        times, particles = read_run_file(particles_file, _read_particles)
    else:
        times, particles = np.zeros(0), np.zeros((0, 0, 3), dtype=np.float32)
    return RunResult(
        path=path,
        timeseries=read_run_file(path / "timeseries.csv", _read_timeseries),
        metrics=metrics,
        events=read_run_file(path / "events.json", lambda file: json.loads(file.read_text())),
        particle_times=times,
        particles=particles,
        manifest=read_run_file(path / "manifest.json", lambda file: json.loads(file.read_text())),
        settings=read_toml(path / "scenario.resolved.toml") if (path / "scenario.resolved.toml").is_file() else {},
    )


def read_run_file(file, read):
    """``read(file)`` for a file a run writes; one that does not read (``read`` raises) is a :class:`RunFileError`
    naming it."""
    try:
        return read(file)
    except Exception as exc:  # numpy, zipfile and json each raise their own types for a damaged file
        raise RunFileError(f"{file}: does not read as the file a run writes: {exc}") from None


def _read_timeseries(file):
    table = np.loadtxt(file, delimiter=",", skiprows=1, ndmin=2)
    header = file.read_text().split("\n", 1)[0].split(",")
    if table.shape[1] != len(header):
        raise ValueError(f"{table.shape[1]} columns of numbers under a header of {len(header)}")
    return {name: table[:, i] for i, name in enumerate(header)}


def _read_particles(file):
    with np.load(file) as data:
        return data["times"], data["particles"]
