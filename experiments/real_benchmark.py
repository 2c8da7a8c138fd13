"""The real-data benchmark: import every robot log in a folder, replay the filter on each, one table of the results.

``racelab benchmark real DIR`` takes each CARMEN log in ``DIR`` (``*.log``, ``*.log.gz``), imports it once into
``OUT/<log>/dataset/`` (a ROS 2 bag and a map built from the log's corrected poses, :mod:`experiments.carmen`;
a log that does not import stops the benchmark with its file and line before any replay), then replays each bag
with the filter's defaults against the corrected poses, writes the replay's run folder to ``OUT/<log>/replay/``
and prints one row per log:

log, scans, path length, position RMSE, p95, max, heading RMSE, % of the time lost (error > 0.5 m), wall time of
the replay and its real-time factor.

Only what describes the robot's lidar and odometry is taken from the data, never tuned: the lidar's maximum range
from its scans, its mount from the bag's static transform, and the longest odometry interval (so that no
odometry message is cut short). Everything else is :class:`~localization.config.FilterConfig`'s default. The
summary is written as ``OUT/benchmark.csv`` and ``OUT/benchmark.json``; an imported dataset is reused when its
log has not changed.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import math
import shutil
from dataclasses import dataclass
from pathlib import Path

from experiments.bags import ReplayOptions, ReplaySource, open_bag, replay_bag
from experiments.results import dumps_json, write_atomically, write_run
from localization.config import FilterConfig
from localization.map import load_map
from localization.odometry import DEFAULT_MAX_DT

LOG_PATTERNS = ("*.log", "*.log.gz")
COLUMNS = (
    ("log", "log", "{}"),
    ("scans", "scans", "{:d}"),
    ("path_m", "path m", "{:.0f}"),
    ("rmse_xy_m", "RMSE xy m", "{:.3f}"),
    ("p95_xy_m", "p95 m", "{:.3f}"),
    ("max_xy_m", "max m", "{:.2f}"),
    ("rmse_theta_deg", "heading RMSE deg", "{:.2f}"),
    ("lost_pct", "% lost", "{:.1f}"),
    ("wall_s", "wall s", "{:.1f}"),
    ("realtime_factor", "x real time", "{:.0f}"),
)
"""The table's columns: the row key, its header and its format."""


def find_logs(folder: str | Path) -> list[Path]:
    """The CARMEN logs in ``folder``, by name; a FileNotFoundError naming the folder when there is none."""
    folder = Path(folder)
    logs = sorted({path for pattern in LOG_PATTERNS for path in folder.glob(pattern)})
    if not logs:
        raise FileNotFoundError(f"{folder}: no robot logs ({', '.join(LOG_PATTERNS)}) to benchmark")
    return logs


def log_name(log: Path) -> str:
    """``intel-corrected.log.gz`` -> ``intel-corrected``."""
    name = log.name
    for suffix in (".gz", ".log"):
        name = name.removesuffix(suffix)
    return name


def _fingerprint(log: Path) -> str:
    digest = hashlib.sha256()
    with log.open("rb") as stream:
        for block in iter(lambda: stream.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def prepare_dataset(log: Path, folder: Path) -> tuple[str, ...]:
    """Import ``log`` into ``folder`` unless it holds an import of the same file already.

    Returns
    -------
    tuple of str
        The import's warnings (:attr:`experiments.carmen.ImportSummary.warnings`), kept with the import.

    Raises
    ------
    CarmenFormatError
        For a log that does not import; ``folder`` is left without a dataset then.
    """
    from experiments.carmen import import_carmen

    marker = folder / "imported_from.json"
    fingerprint = _fingerprint(log)
    if marker.is_file():
        imported = json.loads(marker.read_text())
        if imported.get("sha256") == fingerprint:
            return tuple(imported.get("warnings", ()))
    if folder.exists():
        shutil.rmtree(folder)  # an older import, or one that did not finish
    warnings = import_carmen(log, folder).warnings
    write_atomically(marker, dumps_json({"log": str(log.resolve()), "sha256": fingerprint, "warnings": warnings}))
    return warnings


def lidar_and_odometry(bag: Path, scan_topic: str = "/scan", odom_topic: str = "/odom") -> tuple[float, float]:
    """The bag's lidar maximum range (m, the largest ``range_max`` of its scans) and longest odometry interval (s)."""
    range_max, previous, longest = 0.0, None, 0.0
    with open_bag(bag) as reader:
        for connection, _, raw in reader.messages([c for c in reader.connections if c.topic == scan_topic]):
            range_max = max(range_max, float(reader.deserialize(raw, connection.msgtype).range_max))
        for connection, _, raw in reader.messages([c for c in reader.connections if c.topic == odom_topic]):
            header = reader.deserialize(raw, connection.msgtype).header
            stamp = header.stamp.sec + header.stamp.nanosec * 1e-9
            if previous is not None:
                longest = max(longest, stamp - previous)
            previous = stamp
    return range_max, longest


@dataclass(frozen=True)
class LogReplay:
    """An imported log, replayed with the filter's defaults and what the data says about the robot.

    Attributes
    ----------
    name : str
        The log's name (:func:`log_name`).
    log : str
        The CARMEN log it was imported from.
    bag, map_yaml : pathlib.Path
        The imported ROS 2 bag and map.
    lidar_max_range : float
        The lidar's maximum range, m (the largest ``range_max`` of its scans).
    max_odometry_dt : float
        The longest interval one odometry message is integrated over, s: the filter's default, or the log's
        longest odometry gap rounded up to 10 ms when that is longer.
    import_warnings : tuple of str
        What the import warned of (stamps that go backwards or mostly repeat, rear-laser lines left out).
    """

    name: str
    log: str
    bag: Path
    map_yaml: Path
    lidar_max_range: float
    max_odometry_dt: float
    import_warnings: tuple[str, ...] = ()

    def config(self) -> FilterConfig:
        """The filter's defaults with the lidar's maximum range."""
        return FilterConfig().replace(source=self.log, max_range=self.lidar_max_range)

    def options(self) -> ReplayOptions:
        return ReplayOptions(max_odometry_dt=self.max_odometry_dt)

    def source(self, seed: int) -> ReplaySource:
        """The replay's source for the run folder: its ``resolved_toml()`` is the replay's settings."""
        return ReplaySource.of(self.bag, self.map_yaml, self.config(), seed, self.options())

    def replay(self, seed: int = 0):
        """Replay the bag with the filter's generator seeded from ``seed``; the EpisodeRecord."""
        config, options = self.config(), self.options()
        return replay_bag(
            self.bag, load_map(self.map_yaml), config, seed=seed, options=options, source=self.source(seed)
        )


def prepare_log(log: Path, dataset_dir: Path) -> LogReplay:
    """Import ``log`` into ``dataset_dir`` unless it is there already, and read the robot's lidar and odometry.

    Raises
    ------
    CarmenFormatError
        For a log that does not import, naming the file, the line and what was expected.
    """
    dataset = Path(dataset_dir)
    warnings = prepare_dataset(Path(log), dataset)
    bag, map_yaml = dataset / "bag", dataset / "map.yaml"
    range_max, longest_gap = lidar_and_odometry(bag)
    max_dt = max(DEFAULT_MAX_DT, math.ceil(longest_gap * 100) / 100)
    return LogReplay(log_name(Path(log)), str(log), bag, map_yaml, range_max, max_dt, warnings)


def benchmark_log(replay: LogReplay, out_dir: Path, seed: int = 0, say=print) -> dict:
    """Replay one imported log with the filter's defaults; its table row. ``say`` hears what is done."""
    name, range_max = replay.name, replay.lidar_max_range
    say(f"{name}: replaying with the filter's defaults, lidar max range {range_max:g} m")
    record = replay.replay(seed)
    metrics = record.metrics()
    write_run(record, metrics, out_dir / name / "replay")
    return {
        "log": name,
        "scans": len(record.timeseries["t"]),
        "path_m": metrics["true_path_m"],
        "rmse_xy_m": metrics["rmse_xy_m"],
        "p95_xy_m": metrics["p95_xy_m"],
        "max_xy_m": metrics["max_xy_m"],
        "rmse_theta_deg": metrics["rmse_theta_deg"],
        "lost_pct": metrics["lost_pct"],
        "wall_s": metrics["wall_s"],
        "realtime_factor": metrics["realtime_factor"],
        "log_duration_s": metrics["sim_s"],
        "lidar_max_range_m": range_max,
        "max_odometry_dt_s": replay.max_odometry_dt,
        "warnings": len(record.warnings),
    }


def run_real_benchmark(folder: str | Path, out_dir: str | Path, seed: int = 0, say=print) -> list[dict]:
    """Benchmark every log of ``folder`` (see the module docstring); the rows, also written to ``out_dir``.

    Every log is imported before any is replayed, so that a log that does not import stops the benchmark before
    the replays' work; ``say`` hears what is done and the imports' warnings.

    Raises
    ------
    FileNotFoundError
        When ``folder`` holds no log.
    CarmenFormatError
        For a log that does not import, naming the file, the line and what was expected.
    """
    out_dir = Path(out_dir)
    replays = []
    for log in find_logs(folder):
        name = log_name(log)
        say(f"{name}: importing {log} (once)")
        replays.append(prepare_log(log, out_dir / name / "dataset"))
        for warning in replays[-1].import_warnings:
            say(f"warning: {warning}")
    rows = [benchmark_log(replay, out_dir, seed, say) for replay in replays]
    write_atomically(out_dir / "benchmark.json", dumps_json(rows))
    text = io.StringIO()
    writer = csv.DictWriter(text, fieldnames=list(rows[0]))
    writer.writeheader()
    writer.writerows(rows)
    write_atomically(out_dir / "benchmark.csv", text.getvalue())
    return rows


def format_table(rows: list[dict]) -> str:
    """The rows as a plain-text table with :data:`COLUMNS`."""
    cells = [[header for _, header, _ in COLUMNS]]
    for row in rows:
        cells.append(["n/a" if row[key] is None else form.format(row[key]) for key, _, form in COLUMNS])
    widths = [max(len(line[i]) for line in cells) for i in range(len(COLUMNS))]
    lines = ["  ".join(cell.rjust(width) for cell, width in zip(line, widths, strict=True)) for line in cells]
    return "\n".join(lines)
