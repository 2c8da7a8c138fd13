"""Run folders under stress: runs finishing together, files that cannot be written, crashes, umasks, bad --out."""

from __future__ import annotations

import errno
import json
import os
import re
import stat
import threading
from pathlib import Path

import pytest

from experiments import results
from experiments.cli import EXIT_USAGE, main
from experiments.pool import is_finished, run_status
from experiments.results import (
    RunWriteError,
    fsync_folder,
    is_run_dir,
    load_run,
    new_run_dir,
    read_metrics,
    write_atomically,
    write_run,
)
from experiments.runner import run_episode
from experiments.scenario import load_scenario
from experiments.sweep import load_sweep, summary_rows

GIT = {"sha": "abc1234", "dirty": False}
STAMP = "20261213T214501Z"


@pytest.fixture(scope="module")
def record(four_second_scenario):
    return run_episode(load_scenario(four_second_scenario), seed=1)


@pytest.fixture
def same_second(monkeypatch):
    """Every run folder stamped with the same second."""
    monkeypatch.setattr(results, "utc_stamp", lambda iso=False: STAMP)


def test_runs_finishing_in_the_same_second_each_keep_their_files(record, tmp_path, same_second):
    writers = 4
    barrier = threading.Barrier(writers)
    folders, errors = [None] * writers, []

    def finish(index):
        try:
            barrier.wait()
            folder = new_run_dir(tmp_path, "default", GIT)
            folders[index] = write_run(record, record.metrics(), folder, command=["racelab", f"writer {index}"])
        except Exception as exc:
            errors.append(exc)

    threads = [threading.Thread(target=finish, args=(i,)) for i in range(writers)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert errors == []
    base = f"{STAMP}_abc1234"
    assert sorted(p.name for p in (tmp_path / "default").iterdir()) == [base, f"{base}_2", f"{base}_3", f"{base}_4"]
    assert all(is_run_dir(folder) for folder in folders)
    commands = {json.loads((folder / "manifest.json").read_text())["command"][1] for folder in folders}
    assert commands == {f"writer {i}" for i in range(writers)}


def test_a_taken_run_folder_name_gets_the_next_suffix(tmp_path, same_second):
    (tmp_path / "default").mkdir()
    (tmp_path / "default" / f"{STAMP}_abc1234").write_text("not a folder")
    first, second = new_run_dir(tmp_path, "default", GIT), new_run_dir(tmp_path, "default", GIT)
    assert (first.name, second.name) == (f"{STAMP}_abc1234_2", f"{STAMP}_abc1234_3")
    assert first.is_dir() and second.is_dir() and not any(first.iterdir())


def test_a_file_that_cannot_be_written_costs_only_itself_and_the_complete_marker(record, tmp_path):
    out = tmp_path / "run"
    (out / "particles.npz").mkdir(parents=True)  # a folder in the way: the rename onto it fails
    with pytest.raises(RunWriteError) as caught:
        write_run(record, record.metrics(), out)
    error = caught.value
    assert set(error.failures) == {"particles.npz"}
    assert isinstance(error.failures["particles.npz"], IsADirectoryError)
    message = str(error)
    assert str(out) in message and "particles.npz (IsADirectoryError" in message and "no metrics.json" in message
    assert (out / "timeseries.csv").read_text().startswith("t,")
    assert json.loads((out / "manifest.json").read_text())["seed"] == 1
    assert set(json.loads((out / "events.json").read_text())) == {"disturbances", "collisions", "warnings"}
    assert (out / "scenario.resolved.toml").is_file()
    assert not (out / "metrics.json").exists()
    assert not is_run_dir(out)
    assert not list(out.glob(".*.tmp"))


def test_rewriting_a_finished_run_that_fails_does_not_keep_the_old_marker(record, tmp_path):
    out = write_run(record, record.metrics(), tmp_path / "run")
    assert is_run_dir(out)
    (out / "particles.npz").unlink()
    (out / "particles.npz").mkdir()
    with pytest.raises(RunWriteError, match=r"particles\.npz"):
        write_run(record, record.metrics(), out)
    assert not (out / "metrics.json").exists()


def test_metrics_that_cannot_be_written_are_named(record, tmp_path):
    with pytest.raises(RunWriteError, match=r"metrics\.json \(TypeError: .*not JSON serializable") as caught:
        write_run(record, {"rmse_xy_m": object()}, tmp_path / "run")
    assert set(caught.value.failures) == {"metrics.json"}
    assert (tmp_path / "run" / "particles.npz").is_file() and not (tmp_path / "run" / "metrics.json").exists()


@pytest.mark.parametrize(("umask", "mode"), [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)], ids=["022", "077", "002"])
def test_written_files_get_the_users_umask(tmp_path, umask, mode):
    previous = os.umask(umask)
    try:
        write_atomically(tmp_path / "new.txt", "text")
        write_atomically(tmp_path / "new.bin", b"bytes")
    finally:
        os.umask(previous)
    assert stat.S_IMODE((tmp_path / "new.txt").stat().st_mode) == mode
    assert stat.S_IMODE((tmp_path / "new.bin").stat().st_mode) == mode


def test_the_file_is_synced_before_the_rename_and_the_folder_after_it(tmp_path, monkeypatch):
    target, synced = tmp_path / "out.json", []
    real_fsync = os.fsync

    def spy(descriptor):
        is_folder = stat.S_ISDIR(os.fstat(descriptor).st_mode)
        synced.append(("folder" if is_folder else "file", target.exists()))
        real_fsync(descriptor)

    monkeypatch.setattr(os, "fsync", spy)
    write_atomically(target, "{}")
    assert synced == [("file", False), ("folder", True)]


def test_folder_sync_is_skipped_where_folders_cannot_be_synced(tmp_path, monkeypatch):
    def refuse(error):
        def call(*args):
            raise OSError(error, os.strerror(error))

        return call

    real_open = os.open
    monkeypatch.setattr(os, "open", refuse(errno.EACCES))  # Windows: a folder cannot be opened
    fsync_folder(tmp_path)
    monkeypatch.setattr(os, "open", real_open)
    monkeypatch.setattr(os, "fsync", refuse(errno.EINVAL))  # a file system that cannot sync a folder
    fsync_folder(tmp_path)
    monkeypatch.setattr(os, "fsync", refuse(errno.EIO))
    with pytest.raises(OSError, match="Input/output error"):
        fsync_folder(tmp_path)


@pytest.mark.parametrize("text", [b"", b'{"rmse_xy_m": 0.1', b"[1, 2]", b"\xff\xfe"])
def test_a_metrics_file_that_does_not_read_is_not_a_finished_run(tmp_path, text):
    (tmp_path / "timeseries.csv").write_text("t\n0.0\n")
    (tmp_path / "events.json").write_text("{}")
    (tmp_path / "manifest.json").write_text("{}")
    (tmp_path / "metrics.json").write_bytes(text)
    assert read_metrics(tmp_path) is None
    assert not is_run_dir(tmp_path)
    assert run_status(tmp_path) == "pending"
    with pytest.raises(FileNotFoundError, match=r"not a finished run: metrics\.json does not read"):
        load_run(tmp_path)


def test_a_sweep_run_with_an_empty_metrics_file_is_summarised_as_pending_and_run_again(write_scenario, tmp_path):
    write_scenario(name="base", duration=1.0)
    sweep_file = tmp_path / "tiny.toml"
    sweep_file.write_text('base = "base.toml"\nseeds = [0]\n[grid]\n"driver.speed_mps" = [1.0]\n')
    sweep = load_sweep(sweep_file)
    runs_dir = tmp_path / "out" / "runs"
    folder = runs_dir / sweep.runs[0].name
    folder.mkdir(parents=True)
    (folder / "timeseries.csv").write_text("t\n0.0\n")
    (folder / "metrics.json").write_bytes(b"")  # a crash between creating and filling the file
    assert [row["status"] for row in summary_rows(sweep, runs_dir)] == ["pending"]
    assert not is_finished(sweep.runs[0], runs_dir)


def _forbid(monkeypatch, target):
    """Make the function ``target`` (``"package.module.name"``) fail the test: the command must stop before it."""

    def work(*args, **kwargs):
        raise AssertionError(f"{target} ran before the output path was checked")

    monkeypatch.setattr(target, work)


@pytest.fixture
def inputs(write_scenario, tmp_path):
    """Input files for every command; none of them is read far, the output check comes first."""
    scenario = write_scenario(name="base", duration=1.0)
    sweep = tmp_path / "tiny.toml"
    sweep.write_text('base = "base.toml"\nseeds = [0]\n[grid]\n"driver.speed_mps" = [1.0]\n')
    run = tmp_path / "finished_run"
    run.mkdir()
    (run / "timeseries.csv").write_text("t\n0.0\n")
    (run / "metrics.json").write_text("{}")
    (run / "figures").write_text("a file where the figures go")
    file = tmp_path / "a_file"
    file.write_text("keep me")
    return {"scenario": str(scenario), "sweep": str(sweep), "run": str(run), "file": str(file)}


IS_A_FILE = "expected a folder to write into, but it is a file"
COMMANDS = {
    "run": (["run", "{scenario}", "--out", "{file}"], "experiments.runner.run_episode", f"--out {{file}}: {IS_A_FILE}"),
    "run_results": (
        ["run", "{scenario}", "--results", "{file}"],
        "experiments.runner.run_episode",
        "--results {file}/base: expected a folder to write into, but {file} is a file",
    ),
    "sweep": (["sweep", "{sweep}", "--out", "{file}"], "experiments.sweep.run_sweep", f"--out {{file}}: {IS_A_FILE}"),
    "suite": (
        ["suite", "--scenarios", "{scenario}", "--no-real-data", "--seeds", "0", "--out", "{file}"],
        "experiments.suite.plan_suite",
        f"--out {{file}}: {IS_A_FILE}",
    ),
    "replay": (
        ["replay", "no.bag", "--map", "basement_loop", "--out", "{file}"],
        "experiments.bags.replay_bag",
        f"--out {{file}}: {IS_A_FILE}",
    ),
    "record": (
        ["record", "{scenario}", "--bag", "{file}"],
        "experiments.bags.record_bag",
        "--bag {file}: expected a new folder, but it already exists",
    ),
    "figures": (
        ["figures", "{run}"],
        "experiments.figures.draw_run_figures",
        f"results_dir {{run}}/figures: {IS_A_FILE}",
    ),
    "benchmark": (
        ["benchmark", "real", "logs", "--out", "{file}"],
        "experiments.real_benchmark.run_real_benchmark",
        f"--out {{file}}: {IS_A_FILE}",
    ),
    "import-carmen": (
        ["import-carmen", "x.log", "--out", "{file}"],
        "experiments.carmen.import_carmen",
        f"--out {{file}}: {IS_A_FILE}",
    ),
}


@pytest.mark.parametrize("command", list(COMMANDS))
def test_an_output_path_that_is_a_file_is_refused_before_any_work(command, inputs, monkeypatch, capsys):
    argv, work, message = COMMANDS[command]
    _forbid(monkeypatch, work)
    assert main([item.format(**inputs) for item in argv] + ["--quiet"]) == EXIT_USAGE
    assert capsys.readouterr().err == f"racelab: error: {message.format(**inputs)}\n"
    assert Path(inputs["file"]).read_text() == "keep me"


def test_an_out_folder_under_a_file_is_refused(inputs, monkeypatch, capsys):
    _forbid(monkeypatch, "experiments.runner.run_episode")
    out = f"{inputs['file']}/run"
    assert main(["run", inputs["scenario"], "--out", out, "--quiet"]) == EXIT_USAGE
    error = capsys.readouterr().err
    assert f"--out {out}: expected a folder to write into, but {inputs['file']} is a file" in error


def test_a_bag_under_a_file_is_refused(inputs, monkeypatch, capsys):
    _forbid(monkeypatch, "experiments.bags.record_bag")
    bag = f"{inputs['file']}/run.bag"
    assert main(["record", inputs["scenario"], "--bag", bag, "--quiet"]) == EXIT_USAGE
    assert f"--bag {bag}: expected a new folder, but {inputs['file']} is a file" in capsys.readouterr().err


@pytest.mark.skipif(os.name != "posix" or os.geteuid() == 0, reason="needs file modes that bind (not root)")
def test_an_out_folder_that_cannot_be_written_is_refused(inputs, tmp_path, monkeypatch, capsys):
    _forbid(monkeypatch, "experiments.runner.run_episode")
    locked = tmp_path / "locked"
    locked.mkdir(mode=0o500)
    try:
        assert main(["run", inputs["scenario"], "--out", str(locked / "run"), "--quiet"]) == EXIT_USAGE
    finally:
        locked.chmod(0o700)
    assert f"but {locked} is not writable" in capsys.readouterr().err


def test_a_run_whose_files_cannot_all_be_written_exits_1_with_one_clear_line(inputs, tmp_path, monkeypatch, capsys):
    def fail(record, metrics, out_dir, command=None):
        raise RunWriteError(f"{out_dir}: could not write particles.npz: No space left on device", {})

    monkeypatch.setattr("experiments.cli.write_run", fail)
    status = main(["run", inputs["scenario"], "--out", str(tmp_path / "out"), "--quiet"])
    assert status == 1
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert line.startswith("racelab: error: ") and "particles.npz" in line and "No space left" in line


@pytest.mark.parametrize(
    ("name", "damage", "message"),
    [
        ("timeseries.csv", lambda text: text[:500], "20 columns of numbers under a header of 22"),  # killed mid-row
        ("timeseries.csv", lambda text: text.split("\n", 1)[0] + "\n1,2\n", "2 columns of numbers under a header of"),
        ("events.json", lambda text: text[:10], "Unterminated string"),
    ],
)
def test_a_run_file_damaged_since_it_was_written_is_an_error_naming_it(record, tmp_path, capsys, name, damage, message):
    # Before, `racelab figures` ended in numpy's or json's traceback, naming no file.
    out = results.write_run(record, record.metrics(), tmp_path / "run")
    (out / name).write_text(damage((out / name).read_text()))
    expected = f"^{re.escape(str(out / name))}: does not read as the file a run writes: {message}"
    with pytest.raises(results.RunFileError, match=expected):
        results.load_run(out)
    assert main(["figures", str(out), "--no-animation"]) == EXIT_USAGE
    assert f"racelab: error: {out / name}: does not read" in capsys.readouterr().err


def test_a_damaged_suite_file_is_an_error_naming_it(tmp_path, capsys):
    (tmp_path / "suite.json").write_text('{"cases": [')
    assert main(["figures", str(tmp_path)]) == EXIT_USAGE
    assert (
        f"racelab: error: {tmp_path / 'suite.json'}: does not read as the file a suite writes"
        in capsys.readouterr().err
    )
