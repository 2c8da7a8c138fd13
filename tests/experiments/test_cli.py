"""The racelab command: exit statuses, messages, and the files it writes."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from experiments.cli import EXIT_OK, EXIT_USAGE, main
from experiments.results import is_run_dir


def test_run_writes_the_run_into_out(write_scenario, tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", str(write_scenario(duration=1.0)), "--seed", "7", "--out", str(out), "--quiet"]) == EXIT_OK
    assert capsys.readouterr().out.strip() == str(out)
    assert is_run_dir(out)
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["seed"] == 7
    assert manifest["scenario"] == "short"


def test_run_without_out_goes_under_results_scenario_stamp(write_scenario, tmp_path, capsys):
    assert main(["run", str(write_scenario(duration=0.5)), "--results", str(tmp_path / "r"), "--quiet"]) == EXIT_OK
    (folder,) = (tmp_path / "r" / "short").iterdir()
    assert capsys.readouterr().out.strip() == str(folder)
    assert is_run_dir(folder)


def test_bad_input_exits_2_with_the_reason(write_scenario, tmp_path, capsys):
    bad = write_scenario(extra="wheels = 3\n")
    assert main(["run", str(bad), "--quiet"]) == EXIT_USAGE
    error = capsys.readouterr().err
    assert error.startswith("racelab: error: ")
    assert str(bad) in error and "wheels" in error
    assert main(["run", str(write_scenario()), "--map", "atlantis", "--quiet"]) == EXIT_USAGE
    assert "no map named 'atlantis'" in capsys.readouterr().err
    assert main(["figures", str(tmp_path)]) == EXIT_USAGE
    assert "neither a finished run" in capsys.readouterr().err


@pytest.mark.parametrize("seed", ["-1", "two", "1.5"])
def test_a_seed_that_is_not_a_non_negative_integer_is_a_usage_error(write_scenario, seed, capsys):
    with pytest.raises(SystemExit) as exit_info:
        main(["run", str(write_scenario()), "--seed", seed, "--quiet"])
    assert exit_info.value.code == EXIT_USAGE
    assert f"--seed: expected a non-negative integer, got '{seed}'" in capsys.readouterr().err


def test_module_entry_point_and_usage_errors(tmp_path):
    ran = subprocess.run([sys.executable, "-m", "experiments", "--help"], capture_output=True, text=True)
    assert ran.returncode == 0 and "run" in ran.stdout and "sweep" in ran.stdout
    ran = subprocess.run([sys.executable, "-m", "experiments", "sweep"], capture_output=True, text=True)
    assert ran.returncode == 2 and "required: sweep" in ran.stderr
