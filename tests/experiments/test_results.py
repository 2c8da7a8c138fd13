"""Run folders: every file written, read back equal, nothing half-written."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from experiments.results import dumps_json, is_run_dir, load_run, new_run_dir, write_atomically, write_run
from experiments.runner import run_episode
from experiments.scenario import load_scenario, scenario_from_table
from experiments.tables import tomllib
from experiments.timeseries import TIMESERIES_COLUMNS


@pytest.fixture(scope="module")
def record(four_second_scenario):
    return run_episode(load_scenario(four_second_scenario), seed=1)


def test_write_then_load_round_trips(record, tmp_path):
    metrics = record.metrics()
    folder = write_run(record, metrics, tmp_path / "run", command=["racelab", "run", "x.toml"])
    assert is_run_dir(folder)
    assert sorted(p.name for p in folder.iterdir()) == [
        "events.json",
        "manifest.json",
        "metrics.json",
        "particles.npz",
        "scenario.resolved.toml",
        "timeseries.csv",
    ]
    run = load_run(folder)
    for name in TIMESERIES_COLUMNS:
        np.testing.assert_array_equal(run.timeseries[name], record.timeseries[name], err_msg=name)
    np.testing.assert_array_equal(run.particles, record.particles)
    np.testing.assert_array_equal(run.particle_times, record.particle_times)
    assert run.metrics == json.loads(dumps_json(metrics))
    assert run.manifest["command"] == ["racelab", "run", "x.toml"]
    assert run.manifest["seed"] == 1
    assert set(run.manifest["git"]) == {"sha", "dirty"}
    assert run.manifest["versions"]["numpy"] == np.__version__
    resolved = tomllib.loads((folder / "scenario.resolved.toml").read_text())
    assert scenario_from_table(resolved) == record.scenario


def test_json_has_no_nan(tmp_path):
    text = dumps_json({"a": math.nan, "b": [math.inf, 1.5], "c": np.float64(2.0), "d": np.bool_(True)})
    assert json.loads(text) == {"a": None, "b": [None, 1.5], "c": 2.0, "d": True}


def test_atomic_write_leaves_no_temporary_files(tmp_path):
    target = tmp_path / "out.txt"
    write_atomically(target, "one")
    write_atomically(target, "two")
    assert target.read_text() == "two"
    assert [p.name for p in tmp_path.iterdir()] == ["out.txt"]

    with pytest.raises(TypeError):
        write_atomically(target, 3.0)  # neither text nor bytes: nothing replaces the old file
    assert target.read_text() == "two"
    assert [p.name for p in tmp_path.iterdir()] == ["out.txt"]


def test_unfinished_runs_are_named(tmp_path):
    (tmp_path / "timeseries.csv").write_text("t\n0.0\n")
    assert not is_run_dir(tmp_path)
    with pytest.raises(FileNotFoundError, match=r"metrics\.json is missing"):
        load_run(tmp_path)


def test_new_run_dir_is_scenario_then_stamp_and_sha(tmp_path):
    folder = new_run_dir(tmp_path, "default", {"sha": "abc1234", "dirty": False})
    assert folder.parent == tmp_path / "default"
    stamp, sha = folder.name.split("_")
    assert sha == "abc1234"
    assert len(stamp) == 16 and stamp.endswith("Z") and stamp[8] == "T"
