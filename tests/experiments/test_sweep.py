"""Sweeps: grid expansion, local workers, a real Dask cluster, resuming, and failures recorded."""

from __future__ import annotations

import csv
import dataclasses
import json
import textwrap

import pytest

from experiments.sweep import MAX_RUNS, RunSpec, apply_dotted, load_sweep, run_sweep
from experiments.tables import ScenarioError


@pytest.fixture
def sweep_file(tmp_path, write_scenario):
    write_scenario(name="base", duration=1.0)

    def write(grid, seeds="[0, 1]", extra=""):
        path = tmp_path / "tiny.toml"
        path.write_text(textwrap.dedent(f'base = "base.toml"\nseeds = {seeds}\n{extra}\n[grid]\n{grid}\n'))
        return path

    return write


def test_grid_times_seeds_with_values_applied(sweep_file):
    sweep = load_sweep(sweep_file('"filter.motion_noise.0" = [0.1, 0.3]\n"driver.speed_mps" = [1.0, 2.0, 3.0]'))
    assert sweep.name == "tiny"
    assert sweep.keys == ("filter.motion_noise.0", "driver.speed_mps")
    assert len(sweep.runs) == 2 * 3 * 2
    first = sweep.runs[0]
    assert first.name == "filter.motion_noise.0=0.1__driver.speed_mps=1.0__seed=0"
    assert first.table["filter"]["motion_noise"] == [0.1, 0.2, 0.5]
    assert sweep.runs[-1].table["driver"]["speed_mps"] == 3.0
    assert sweep.runs[-1].seed == 1
    assert len({r.name for r in sweep.runs}) == len(sweep.runs)


def test_set_and_seed_count(sweep_file):
    sweep = load_sweep(sweep_file('"seed" = [5]', seeds="3", extra='[set]\n"duration_s" = 0.5\n'))
    assert [r.seed for r in sweep.runs] == [0, 1, 2]
    assert all(r.table["duration_s"] == 0.5 for r in sweep.runs)


@pytest.mark.parametrize(
    ("grid", "message"),
    [
        ('"filter.motion_noise.7" = [0.1]', r"filter.motion_noise.7: '7' is not an index of a list of 3 items"),
        ('"filter.num_particles" = []', r"grid.filter.num_particles: expected a non-empty list"),
        ('"filter.num_particles" = [-3]', r"num_particles: expected a value >= 1"),
        ('"filter.colour" = [1]', r"unknown key\(s\) \['colour'\] in filter"),
        ('"filter.num_particles" = [100, 200, 100]', r"grid.filter.num_particles: expected distinct values, got 100"),
    ],
)
def test_bad_grids_fail_before_anything_runs(sweep_file, grid, message):
    with pytest.raises(ScenarioError, match=message):
        load_sweep(sweep_file(grid))


def test_repeated_seeds_are_refused(sweep_file):
    with pytest.raises(ScenarioError, match=r"seeds: expected distinct seeds, got \[0, 1, 0\]"):
        load_sweep(sweep_file('"driver.speed_mps" = [1.0]', seeds="[0, 1, 0]"))


def test_a_grid_of_more_runs_than_a_sweep_takes_is_refused_before_it_is_expanded(sweep_file):
    # 300 x 300 x 300 values x 3 seeds: the loader read grid point after grid point for hours.
    values = ", ".join(str(v) for v in range(1, 301))
    grid = "\n".join(f'"filter.{key}" = [{values}]' for key in ("num_particles", "min_particles", "max_particles"))
    message = rf"grid: expected at most {MAX_RUNS} runs, got 300 x 300 x 300 x 3 seeds = 81000000$"
    with pytest.raises(ScenarioError, match=message):
        load_sweep(sweep_file(grid, seeds="3"))


def test_apply_dotted_into_a_value_is_an_error():
    with pytest.raises(ScenarioError, match="duration_s is a value"):
        apply_dotted({"duration_s": 1.0}, "duration_s.x", 2.0, "s.toml")


def _rows(path):
    with open(path) as stream:
        return list(csv.DictReader(stream))


@dataclasses.dataclass(frozen=True)
class FailsInItsWorker(RunSpec):
    """A sweep run that raises inside its worker, as a run that meets a bug does."""

    def run(self):
        raise RuntimeError("the run met a bug")


def test_local_sweep_writes_each_run_resumes_and_records_failures(sweep_file, tmp_path):
    # The second run fails inside its worker; the sweep goes on.
    sweep = load_sweep(sweep_file('"start.y" = [0.0, 0.1]', seeds="[0]"))
    sweep = dataclasses.replace(sweep, runs=(sweep.runs[0], FailsInItsWorker(**vars(sweep.runs[1]))))
    out = tmp_path / "out"
    seen = []
    rows = run_sweep(sweep, out, workers=2, progress=lambda done, total, name, status: seen.append((done, status)))
    assert seen[0] == (0, None)
    assert sorted(s for _, s in seen[1:]) == ["done", "failed"]
    assert [row["status"] for row in rows] == ["done", "failed"]
    failed = json.loads((out / "runs" / sweep.runs[1].name / "failed.json").read_text())
    assert "RuntimeError: the run met a bug" in failed["traceback"]
    summary = _rows(out / "summary.csv")
    assert [r["start.y"] for r in summary] == ["0.0", "0.1"]
    assert float(summary[0]["rmse_xy_m"]) > 0.0 and summary[1]["rmse_xy_m"] == ""
    finished = out / "runs" / sweep.runs[0].name / "metrics.json"
    stamp = finished.stat().st_mtime_ns
    # Again: the finished run is skipped, the failed one is tried again (and fails again).
    seen.clear()
    run_sweep(sweep, out, workers=1, progress=lambda done, total, name, status: seen.append((done, name, status)))
    assert seen == [(1, None, None), (2, sweep.runs[1].name, "failed")]
    assert finished.stat().st_mtime_ns == stamp
    assert not list((out / "runs").glob(".*"))  # no temporary folders left behind


def test_sweep_on_a_real_dask_cluster(sweep_file, tmp_path):
    from distributed import LocalCluster

    sweep = load_sweep(sweep_file('"driver.speed_mps" = [1.0, 2.0]', seeds="[0]"))
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        rows = run_sweep(sweep, tmp_path / "dask", scheduler=cluster.scheduler_address)
    assert [row["status"] for row in rows] == ["done", "done"]
    assert rows[1]["realtime_factor"] > 0
    # The faster setting drove further in the same second.
    distances = []
    for spec in sweep.runs:
        lines = (tmp_path / "dask" / "runs" / spec.name / "timeseries.csv").read_text().splitlines()
        distances.append(float(lines[-1].split(",")[1]))
    assert distances[1] > distances[0]


def test_a_particle_count_that_kld_sampling_overrides_is_refused(sweep_file):
    # Before, [100, 150] with KLD sampling on (the default) ran 200 particles in both: the sweep swept nothing.
    kld_on = '[set]\n"filter.kld_sampling" = true\n'
    path = sweep_file('"filter.num_particles" = [200, 100, 150]', extra=kld_on)
    with pytest.raises(ScenarioError) as error:
        load_sweep(path)
    assert str(error.value) == (
        f"{path}: grid.filter.num_particles: expected a count within min_particles and max_particles (200 to 5000) "
        "with KLD sampling on, got 100 at the grid point {'filter.num_particles': 100}: the filter would start at "
        "200 and let KLD sampling set the count; to sweep a fixed count set filter.kld_sampling = false in the "
        "sweep's [set] (or its base scenario), or sweep filter.min_particles"
    )
    with pytest.raises(ScenarioError, match=r"got 6000 .* would start at 5000"):
        load_sweep(sweep_file('"filter.num_particles" = [6000]', extra=kld_on))


def test_a_particle_count_within_the_kld_bounds_or_without_kld_sampling_is_swept(sweep_file):
    without = load_sweep(sweep_file('"filter.num_particles" = [100, 150]'))  # the base has kld_sampling = false
    assert [r.scenario().filter.num_particles for r in without.runs] == [100, 100, 150, 150]
    lowered = '[set]\n"filter.kld_sampling" = true\n"filter.min_particles" = 50\n'
    within = load_sweep(sweep_file('"filter.num_particles" = [100, 150]', extra=lowered))
    assert [r.scenario().filter.num_particles for r in within.runs] == [100, 100, 150, 150]
    both = '"filter.num_particles" = [100]\n"filter.min_particles" = [50, 100]'
    assert len(load_sweep(sweep_file(both, extra='[set]\n"filter.kld_sampling" = true\n')).runs) == 4
