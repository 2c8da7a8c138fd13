"""The suite: every scenario and robot log over seeds, one table; resuming, failures, stale runs and figures."""

from __future__ import annotations

import csv
import io
import json
import math

import numpy as np
import pytest

from experiments.cli import EXIT_FAILED, EXIT_USAGE, main
from experiments.suite import COLUMNS, is_current, parse_seeds, scenario_case, table_cell

ROOM_HALF_M = (3.0, 2.0)
"""The synthetic log's room: a 6 m x 4 m box centred on the origin."""


def _box_ranges(pose, angles):
    """Ranges (m) from ``pose`` to the walls of the box room along ``angles`` (laser frame, rad)."""
    heading = pose[2] + angles
    c, s = np.cos(heading), np.sin(heading)
    with np.errstate(divide="ignore"):
        along_x = np.where(c > 0, ROOM_HALF_M[0] - pose[0], -ROOM_HALF_M[0] - pose[0]) / c
        along_y = np.where(s > 0, ROOM_HALF_M[1] - pose[1], -ROOM_HALF_M[1] - pose[1]) / s
    return np.minimum(np.abs(along_x), np.abs(along_y))


def write_room_log(path, scans=24):
    """A corrected CARMEN log of a robot driving an ellipse in the box room, 2 scans/s, exact odometry."""
    angles = -np.pi / 2 + np.radians(np.arange(180))
    lines = ["PARAM robot_frontlaser_offset 0.0 nohost 0"]
    previous = None
    for k in range(scans):
        s = 2 * np.pi * k / scans
        pose = (1.5 * np.cos(s), 1.0 * np.sin(s), s + np.pi / 2)
        stamp = 10.0 + 0.5 * k
        x, y, theta = (f"{v:.6f}" for v in pose)
        if previous is not None:
            lines.append(f"ODOM {x} {y} {theta} 0 0 0 {stamp - 0.25} h {stamp - 0.25}")
        readings = " ".join(f"{r:.3f}" for r in _box_ranges(pose, angles))
        lines.append(f"FLASER 180 {readings} {x} {y} {theta} {x} {y} {theta} {stamp} h {stamp}")
        lines.append(f"ODOM {x} {y} {theta} 0 0 0 0 h 0")
        previous = pose
    path.write_text("\n".join(lines) + "\n")
    return path


def _rows(path):
    with open(path) as stream:
        return list(csv.DictReader(stream))


def test_seeds_are_ranges_or_lists_of_distinct_non_negative_integers(capsys):
    assert parse_seeds("0-4") == (0, 1, 2, 3, 4)
    assert parse_seeds("3") == (3,)
    assert parse_seeds("0-2,7") == (0, 1, 2, 7)
    for bad, message in [("-1", "non-negative"), ("a", "non-negative"), ("4-2", "low to high"), ("0,1-2,1", "1 twice")]:
        with pytest.raises(ValueError, match=message):
            parse_seeds(bad)
    with pytest.raises(SystemExit) as exit_info:
        main(["suite", "--seeds", "two", "--quiet"])
    assert exit_info.value.code == EXIT_USAGE
    assert "--seeds: expected seeds like 0-4 or 0,1,2" in capsys.readouterr().err


def test_bad_input_is_refused_before_anything_runs(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["suite", "--scenarios", str(tmp_path / "*.toml"), "--out", str(out), "--quiet"]) == EXIT_USAGE
    assert "no scenario file matches" in capsys.readouterr().err
    (tmp_path / "a.toml").write_text("")
    arguments = ["suite", "--scenarios", str(tmp_path / "*.toml"), "--real-data", str(tmp_path / "none"), "--quiet"]
    assert main([*arguments, "--out", str(out)]) == EXIT_USAGE
    assert "no robot logs" in capsys.readouterr().err
    assert not out.exists()


def test_the_suite_runs_every_case_and_seed_resumes_and_records_failures(tmp_path, scenario_file, capsys):
    scenarios = tmp_path / "scenarios"
    scenarios.mkdir()
    short = scenario_file(scenarios, "short", 0.5, "")
    # Inside a wall: the run fails in its worker; the suite goes on.
    wall = scenario_file(scenarios, "wall", 0.5, "")
    wall.write_text(wall.read_text().replace("y = 0.0\ntheta_deg", "y = 5.0\ntheta_deg"))
    (scenarios / "typo.toml").write_text(short.read_text().replace("[driver]", "wheels = 3\n[driver]"))
    logs = tmp_path / "logs"
    logs.mkdir()
    write_room_log(logs / "room.log")
    out = tmp_path / "suite"
    command = ["suite", "--scenarios", str(scenarios / "*.toml"), "--real-data", str(logs), "--seeds", "0,1"]
    command += ["--out", str(out), "--quiet"]

    assert main([*command, "--workers", "2"]) == EXIT_FAILED
    table = capsys.readouterr().out.splitlines()
    assert table[0].startswith("| case ") and "RMSE xy m" in table[0] and "x real time" in table[0]
    assert [line.split("|")[1].strip() for line in table[2:]] == ["short", "typo", "wall", "room"]

    rows = _rows(out / "suite.csv")
    runs = [row for row in rows if row["seed"] in ("0", "1")]
    statuses = {(row["case"], row["seed"]): row["status"] for row in runs}
    assert statuses == {
        **{("short", s): "done" for s in "01"},
        **{("room", s): "done" for s in "01"},
        **{("typo", s): "failed" for s in "01"},
        **{("wall", s): "failed" for s in "01"},
    }
    errors = {row["case"]: row["error"] for row in runs if row["status"] == "failed"}
    assert "inside a wall" in errors["wall"] and "wheels" in errors["typo"]
    assert {row["kind"] for row in runs if row["case"] == "room"} == {"log"}
    # The case rows: the mean and the worst of the seeds' values.
    short_runs = [float(row["rmse_xy_m"]) for row in runs if row["case"] == "short"]
    summary = {(row["case"], row["seed"]): row for row in rows if row["seed"] in ("mean", "worst")}
    assert float(summary[("short", "mean")]["rmse_xy_m"]) == pytest.approx(np.mean(short_runs))
    assert float(summary[("short", "worst")]["rmse_xy_m"]) == pytest.approx(max(short_runs))
    factors = [float(row["realtime_factor"]) for row in runs if row["case"] == "room"]
    assert float(summary[("room", "worst")]["realtime_factor"]) == pytest.approx(min(factors))
    assert summary[("wall", "mean")]["rmse_xy_m"] == "" and summary[("wall", "mean")]["status"] == "0 of 2 done"
    # The lost detector's metrics: empty cells without its columns in the time series, else shares of time.
    for row in runs:
        if row["status"] == "done":
            assert row["false_alarm_pct"] == "" or 0.0 <= float(row["false_alarm_pct"]) <= 100.0

    suite = json.loads((out / "suite.json").read_text())
    assert suite["seeds"] == [0, 1] and len(suite["runs"]) == 8
    assert [(e["case"], e["done"], e["failed"]) for e in suite["cases"]] == [
        ("short", 2, 0),
        ("typo", 0, 2),
        ("wall", 0, 2),
        ("room", 2, 0),
    ]
    markdown = (out / "suite.md").read_text()
    assert markdown.splitlines()[: len(table)] == table and "Each cell: the mean" in markdown
    assert "| wall " in markdown and "0 of 2 (2 failed)" in markdown
    for name in ("case_short", "case_room", "summary"):
        assert (out / "figures" / f"{name}.png").stat().st_size > 10_000
    assert (out / "datasets" / "room" / "map.yaml").is_file()

    # Again: the finished runs are skipped (nor is the log imported again), the failed ones are tried again.
    finished = sorted((out / "runs").glob("*/metrics.json"))
    failed = sorted((out / "runs").glob("*/failed.json"))
    assert len(finished) == 4 and len(failed) == 4
    stamps = {path: path.stat().st_mtime_ns for path in [*finished, *failed]}
    marker = out / "datasets" / "room" / "imported_from.json"
    imported = marker.stat().st_mtime_ns
    assert main([*command, "--workers", "1"]) == EXIT_FAILED
    assert all(path.stat().st_mtime_ns == stamps[path] for path in finished)
    assert all(path.stat().st_mtime_ns != stamps[path] for path in failed)
    assert marker.stat().st_mtime_ns == imported
    assert not list((out / "runs").glob(".*"))  # no temporary folders left behind

    # A scenario that changed since its runs finished makes them stale: they run again next time.
    assert all(is_current(task, out / "runs") for task in scenario_case(short, (0, 1)).runs)
    short.write_text(short.read_text().replace("speed_mps = 2.0", "speed_mps = 1.5"))
    assert not any(is_current(task, out / "runs") for task in scenario_case(short, (0, 1)).runs)


def test_a_cell_is_the_mean_and_the_worst_seed():
    entry = {"done": 3, "seeds": 3, "kidnap_runs": 0, "relocalised_runs": 0}
    rmse, recall, relocalisation = (
        next(c for c in COLUMNS if c.key == key) for key in ("rmse_xy_m", "detection_recall_pct", "relocalisation_s")
    )
    entry.update({"rmse_xy_m_mean": 0.0456, "rmse_xy_m_worst": 0.0612})
    assert table_cell(entry, rmse) == "0.046 (0.061)"
    entry.update({"detection_recall_pct_mean": math.nan, "detection_recall_pct_worst": math.nan})
    assert table_cell(entry, recall) == "n/a"
    entry.update({"relocalisation_s_mean": math.nan, "relocalisation_s_worst": math.nan})
    assert table_cell(entry, relocalisation) == "n/a"  # no kidnap
    entry.update({"kidnap_runs": 3, "relocalised_runs": 2, "relocalisation_s_mean": 2.5})
    assert table_cell(entry, relocalisation) == "2.50 (1 of 3 never)"
    entry.update({"relocalised_runs": 0})
    assert table_cell(entry, relocalisation) == "never"
    entry.update({"relocalised_runs": 3, "relocalisation_s_worst": 3.25})
    assert table_cell(entry, relocalisation) == "2.50 (3.25)"


def test_csv_text_reads_back(tmp_path):
    from experiments.suite import suite_csv

    rows = [{"case": "a", "kind": "scenario", "seed": 0, "status": "done", "rmse_xy_m": 0.1, "lost": False}]
    entries = [{"case": "a", "kind": "scenario", "seeds": 1, "done": 1}]
    entries[0].update({f"{c.key}_{w}": math.nan for c in COLUMNS for w in ("mean", "worst")})
    entries[0]["rmse_xy_m_mean"] = entries[0]["rmse_xy_m_worst"] = 0.1
    read = list(csv.DictReader(io.StringIO(suite_csv(rows, entries))))
    assert [row["seed"] for row in read] == ["0", "mean", "worst"]
    assert read[1]["rmse_xy_m"] == "0.1" and read[1]["lost_pct"] == ""


@pytest.mark.parametrize(
    ("damage", "why"),
    [
        ("{not json", "Expecting property name"),
        ("[1, 2]", "expected a JSON object with a traceback string, got [1, 2]"),
        ('{"traceback": 5}', 'expected a JSON object with a traceback string, got {"traceback": 5}'),
    ],
)
def test_a_damaged_failed_json_is_a_failed_run_named_in_its_error(tmp_path, scenario_file, damage, why):
    # Before, writing the tables (also in the finally after a Ctrl-C) crashed on json's error or an AttributeError.
    from experiments.suite import plan_suite, run_suite, write_suite

    typo = scenario_file(tmp_path, "typo", 0.5, "")
    typo.write_text(typo.read_text().replace("[driver]", "wheels = 3\n[driver]"))
    out = tmp_path / "suite"
    cases = plan_suite([typo], [], (0,), out, say=lambda line: None)
    run_suite(cases, out, say=lambda line: None)
    failed = out / "runs" / "typo__seed=0" / "failed.json"
    failed.write_text(damage)
    (run,) = write_suite(cases, out)["runs"]
    assert run["status"] == "failed"
    assert run["error"].startswith(f"{failed}: does not read as the file a run writes: ") and why in run["error"]
    (run,) = run_suite(cases, out, say=lambda line: None)["runs"]  # a failed run is run again: its file reads anew
    assert run["status"] == "failed" and "wheels" in run["error"]
