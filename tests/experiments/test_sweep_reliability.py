"""Sweeps that lose a worker process or their own process, a missing base scenario, and the workers' threads (#13)."""

from __future__ import annotations

import csv
import dataclasses
import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from experiments import pool
from experiments.cli import main
from experiments.sweep import RunSpec, load_sweep, run_sweep
from experiments.tables import ScenarioError

posix_only = pytest.mark.skipif(sys.platform == "win32", reason="kills processes with POSIX signals")


@dataclasses.dataclass(frozen=True)
class DiesInItsWorker(RunSpec):
    """A sweep run whose worker process is SIGKILLed, as by the out-of-memory killer, in its first ``deaths`` tries.

    Each try adds the worker's pid to the file ``attempts_dir/<name>``.
    """

    attempts_dir: str = ""
    deaths: int = 0

    def run(self):
        with open(Path(self.attempts_dir) / self.name, "a") as attempts:
            attempts.write(f"{os.getpid()}\n")
        if len(_attempts(self.attempts_dir, self.name)) <= self.deaths:
            os.kill(os.getpid(), signal.SIGKILL)
        return super().run()


def _attempts(folder, name):
    """The pids of the workers that tried the run ``name`` of a dying sweep, in order."""
    path = Path(folder) / name
    return [int(line) for line in path.read_text().split()] if path.exists() else []


def _dying_sweep(sweep, attempts_dir, deaths):
    """``sweep`` with each run's worker killed ``deaths[i]`` times (the runs in order)."""
    runs = tuple(
        DiesInItsWorker(**vars(spec), attempts_dir=str(attempts_dir), deaths=count)
        for spec, count in zip(sweep.runs, deaths, strict=True)
    )
    return dataclasses.replace(sweep, runs=runs)


def _summary(out):
    with open(out / "summary.csv") as stream:
        return {row["run"]: row for row in csv.DictReader(stream)}


@pytest.fixture
def three_points(tmp_path, write_scenario):
    """A sweep of three one-second runs (three speeds, seed 0)."""
    write_scenario(name="base", duration=1.0)
    path = tmp_path / "speeds.toml"
    path.write_text('base = "base.toml"\nseeds = [0]\n[grid]\n"driver.speed_mps" = [1.0, 2.0, 3.0]\n')
    return load_sweep(path)


def _run_dying_sweep(sweep, tmp_path, deaths):
    """Run ``sweep`` on 2 workers with each run's worker killed ``deaths[i]`` times; ``(sweep, out, rows, seen)``,
    ``seen`` the ``(run name, status)`` of each progress report."""
    sweep = _dying_sweep(sweep, tmp_path, deaths)
    out = tmp_path / "out"
    seen = []
    rows = run_sweep(sweep, out, workers=2, progress=lambda done, total, name, status: seen.append((name, status)))
    return sweep, out, rows, seen


@posix_only
def test_a_worker_killed_in_a_run_costs_that_run_one_retry_and_the_others_nothing(three_points, tmp_path):
    sweep, out, rows, seen = _run_dying_sweep(three_points, tmp_path, deaths=[0, 1, 0])
    victim = sweep.runs[1].name
    assert [row["status"] for row in rows] == ["done", "done", "done"]
    assert [status for name, status in seen if name == victim] == ["retried", "done"]
    assert sorted(status for name, status in seen if name not in (None, victim)) == ["done", "done"]
    # Each run was started as often as it should: the run in flight next to the killed one was not started again.
    attempts = {spec.name: _attempts(tmp_path, spec.name) for spec in sweep.runs}
    assert [len(attempts[spec.name]) for spec in sweep.runs] == [1, 2, 1]
    retried = json.loads((out / "runs" / victim / "retried.json").read_text())
    (loss,) = retried["lost"]
    assert loss["attempt"] == 1
    assert loss["worker_pid"] == attempts[victim][0] != attempts[victim][1]  # the killed worker, then a new one
    assert "ended while running it: killed (the out-of-memory killer sends SIGKILL)" in loss["reason"]
    summary = _summary(out)
    assert [summary[r.name]["lost_workers"] for r in sweep.runs] == ["0", "1", "0"]
    assert f"pid {loss['worker_pid']}" in summary[victim]["lost_reason"]
    assert summary[sweep.runs[0].name]["lost_reason"] == ""
    assert float(summary[victim]["rmse_xy_m"]) > 0.0
    about = json.loads((out / "sweep.json").read_text())
    assert about["workers"] == 2 and about["numba_threads_per_run"] == pool.numba_threads(2)
    assert not list((out / "runs").glob(".*"))  # no temporary folders left behind


@posix_only
def test_a_run_that_loses_two_workers_is_recorded_failed_and_the_sweep_goes_on(three_points, tmp_path):
    sweep, out, rows, seen = _run_dying_sweep(three_points, tmp_path, deaths=[2, 0, 0])
    doomed = sweep.runs[0].name
    assert [row["status"] for row in rows] == ["failed", "done", "done"]
    assert [status for name, status in seen if name == doomed] == ["retried", "failed"]
    failed = json.loads((out / "runs" / doomed / "failed.json").read_text())
    assert failed["values"] == {"driver.speed_mps": 1.0}
    assert [loss["attempt"] for loss in failed["lost"]] == [1, 2]
    assert [loss["worker_pid"] for loss in failed["lost"]] == _attempts(tmp_path, doomed)  # tried twice, not thrice
    assert failed["traceback"].startswith("lost its worker process in each of 2 attempts (pids ")
    summary = _summary(out)
    assert [summary[r.name]["lost_workers"] for r in sweep.runs] == ["2", "0", "0"]
    assert [summary[r.name]["status"] for r in sweep.runs] == ["failed", "done", "done"]


def _alive(pid):
    """Whether process ``pid`` runs (a zombie, ended but not reaped yet, does not)."""
    import psutil

    try:
        return psutil.Process(pid).status() != psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return False


def _wait_for(condition, timeout_s, what):
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"{what} within {timeout_s} s")
        time.sleep(0.05)


def _kill_parent_and_check_children(tmp_path, script, count):
    """Run ``script`` (it starts ``count`` processes that each touch ``tmp_path/pids/<pid>``), SIGKILL it once they
    all have, and check that they end within 5 s."""
    pytest.importorskip("psutil")
    (tmp_path / "pids").mkdir()
    (tmp_path / "parent.py").write_text(textwrap.dedent(script))
    parent = subprocess.Popen([sys.executable, str(tmp_path / "parent.py"), str(tmp_path)], cwd=tmp_path)
    children = []
    try:
        _wait_for(lambda: len(list((tmp_path / "pids").iterdir())) == count, 60, f"{count} children started")
        children = [int(path.name) for path in (tmp_path / "pids").iterdir()]
        assert all(_alive(pid) for pid in children)
        parent.kill()
        parent.wait(10)
        _wait_for(lambda: not any(_alive(pid) for pid in children), 5, "the children of a killed parent ended")
    finally:
        parent.kill()
        parent.wait(10)
        for pid in children:
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)


@posix_only
def test_the_workers_of_a_sweep_whose_process_is_killed_end_with_it(tmp_path):
    # Two workers, each sleeping in its run; the process that runs the tasks is killed as the OOM killer would.
    script = """
        import os, sys, time
        from pathlib import Path

        from experiments.pool import run_tasks


        class Sleeper:
            def __init__(self, name, folder):
                self.name, self.folder = name, folder

            def run(self):
                (self.folder / str(os.getpid())).touch()
                time.sleep(120)

            def about(self):
                return {}


        if __name__ == "__main__":
            folder = Path(sys.argv[1])
            run_tasks([Sleeper(f"run{i}", folder / "pids") for i in range(2)], folder / "runs", workers=2)
    """
    _kill_parent_and_check_children(tmp_path, script, 2)


@posix_only
def test_watch_parent_ends_a_process_whose_parent_ended(tmp_path):
    # The watchdog alone (as on a system without PR_SET_PDEATHSIG): the parent's child watches it every 50 ms.
    child = (
        "import os, pathlib, sys, time; from experiments.pool import watch_parent; "
        "watch_parent(os.getppid(), interval_s=0.05); "
        "(pathlib.Path(sys.argv[1]) / 'pids' / str(os.getpid())).touch(); time.sleep(120)"
    )
    script = f"""
        import subprocess, sys, time

        subprocess.Popen([sys.executable, "-c", {child!r}, sys.argv[1]])
        time.sleep(120)
    """
    _kill_parent_and_check_children(tmp_path, script, 1)


@pytest.mark.parametrize(("base", "problem"), [("nowhere.toml", "does not exist"), ("scenarios", "is a folder")])
def test_a_sweep_whose_base_is_not_there_names_the_sweep_the_key_and_the_path(tmp_path, capsys, base, problem):
    (tmp_path / "scenarios").mkdir()
    path = tmp_path / "sweeps" / "lost.toml"
    path.parent.mkdir()
    path.write_text(f'base = "../{base}"\n[grid]\n"driver.speed_mps" = [1.0]\n')
    looked_for = f"{tmp_path / base} ('../{base}' from the sweep file's folder)"
    expected = f"{path}: base: expected a scenario file, but {looked_for} {problem}"
    with pytest.raises(ScenarioError) as error:
        load_sweep(path)
    assert str(error.value) == expected
    assert main(["sweep", str(path), "--out", str(tmp_path / "out")]) == 2
    assert capsys.readouterr().err == f"racelab: error: {expected}\n"
    assert not (tmp_path / "out").exists()


def test_the_local_workers_share_the_cores(monkeypatch):
    import numba

    monkeypatch.setattr(numba.config, "NUMBA_DEFAULT_NUM_THREADS", 8)  # the cores
    monkeypatch.setattr(numba.config, "NUMBA_NUM_THREADS", 8)
    assert [pool.numba_threads(workers) for workers in (None, 1, 2, 3, 4, 8, 16)] == [8, 8, 4, 2, 2, 1, 1]
    assert all(pool.numba_threads(workers) * workers <= 8 for workers in range(1, 9))
    assert pool.numba_threads(4, scheduler="tcp://host:8786") == 1
    monkeypatch.setattr(numba.config, "NUMBA_NUM_THREADS", 2)  # NUMBA_NUM_THREADS=2 caps them
    assert pool.numba_threads(1) == 2
    monkeypatch.setattr(numba.config, "NUMBA_NUM_THREADS", 32)  # but never more than the cores
    assert pool.numba_threads(2) == 4


class ReportsThreads:
    """A task whose record's metrics are the numba threads and the pid of the worker that ran it."""

    def __init__(self, name):
        self.name = name

    def run(self):
        return self

    def metrics(self):
        import numba

        return {"threads": numba.get_num_threads(), "pid": os.getpid()}

    def about(self):
        return {}


def test_each_local_worker_computes_on_the_threads_it_is_given(monkeypatch):
    # The workers could use 2 threads each (their NUMBA_NUM_THREADS); two of them on 2 threads run on 1 each.
    monkeypatch.setenv("NUMBA_NUM_THREADS", "2")
    outcomes = list(pool._local_outcomes([ReportsThreads("a"), ReportsThreads("b")], workers=2, threads=1))
    assert sorted((task.name, outcome[0], lost) for task, outcome, lost in outcomes) == [
        ("a", "done", []),
        ("b", "done", []),
    ]
    assert [outcome[2]["threads"] for _, outcome, _ in outcomes] == [1, 1]
    assert len({outcome[2]["pid"] for _, outcome, _ in outcomes}) == 2
