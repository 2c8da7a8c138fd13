"""Closed-loop speed: ``racelab bench`` (or ``python -m experiments.bench``).

Measures, on ``scenarios/stata_disturbances.toml`` (the lab's 200 particles and 100 beams):

1. the real-time factor of the closed loop (simulated seconds per wall second, over the loop alone), after a
   warm-up run, next to the simulator's own in the same configuration (driver and disturbances, no filter);
2. the wall time of the whole ``racelab run`` command of that 60 s scenario, start-up included, in a fresh
   process;
3. sweep throughput: the same batch of short runs (the scenario's first 15 s, without its disturbances) through 1
   and then 2 warm local workers (the sweep's own process pool), in runs per minute.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import platform
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

from experiments.drive import ScenarioDrive, seed_streams
from experiments.pool import make_executor
from experiments.results import PROJECT_ROOT
from experiments.runner import run_episode
from experiments.scenario import load_scenario
from experiments.sweep import execute_run, load_sweep

SCENARIO = PROJECT_ROOT / "scenarios" / "stata_disturbances.toml"
SWEEP_RUNS = 12
SWEEP_RUN_SECONDS = 15.0


def closed_loop_factor(scenario):
    """Real-time factor of one run of ``scenario`` after a warm-up run (numba caches, map, lookup table)."""
    run_episode(scenario, seed=0)
    record = run_episode(scenario, seed=1)
    return record.sim_s / record.wall_s


def _drive_on_truth(scenario, sim_seed):
    """The scenario's drive, its driver steering on the true pose even where it would steer on the estimate."""

    def truth():
        return drive.truth()

    drive = ScenarioDrive(scenario, sim_seed, estimate=truth)
    return drive


def simulator_alone_factor(scenario):
    """Real-time factor of the same scenario without the filter: its simulator, driver and disturbances alone
    (steering on the true pose), after a warm-up run; what the closed loop would reach with a free filter."""
    factor = 0.0
    for seed in (0, 1):  # the first run warms up
        drive = _drive_on_truth(scenario, seed_streams(seed)[0])
        started = time.perf_counter()
        for _ in range(drive.steps):
            drive.step()
        factor = scenario.duration / (time.perf_counter() - started)
        drive.close()
    return factor


def run_command_seconds(map_override=None):
    """Wall time of ``python -m experiments run`` on the 60 s scenario in a fresh interpreter."""
    with tempfile.TemporaryDirectory() as folder:
        command = [sys.executable, "-m", "experiments", "run", str(SCENARIO), "--out", folder, "--quiet"]
        if map_override:
            command += ["--map", map_override]
        started = time.perf_counter()
        subprocess.run(command, check=True, stdout=subprocess.DEVNULL)
        return time.perf_counter() - started


def sweep_throughput(workers, map_override=None):
    """Runs per minute of :data:`SWEEP_RUNS` short runs through ``workers`` local processes, once they are warm.

    Each worker first does a 1 s run (process start, imports, numba's cache, the map and its lookup table: a few
    seconds that a real sweep of many runs pays once), then the batch is timed from submission to the last result.
    """
    with tempfile.TemporaryDirectory() as folder:
        folder = Path(folder)
        base = SCENARIO.read_text()
        if map_override:
            base = base.replace('map = "stata_basement"', f'map = "{Path(map_override).resolve()}"')
        (folder / "base.toml").write_text(base)
        (folder / "bench.toml").write_text(
            textwrap.dedent(
                f"""
                base = "base.toml"
                seeds = {SWEEP_RUNS}
                [set]
                "duration_s" = {SWEEP_RUN_SECONDS}
                "disturbances" = []
                """
            )
        )
        runs = load_sweep(folder / "bench.toml").runs
    warm_up = [dataclasses.replace(spec, table={**spec.table, "duration_s": 1.0}) for spec in runs[:workers]]
    executor, close = make_executor(workers)
    try:
        for future in [executor.submit(execute_run, spec) for spec in warm_up]:
            future.result()
        started = time.perf_counter()
        outcomes = [future.result() for future in [executor.submit(execute_run, spec) for spec in runs]]
        elapsed = time.perf_counter() - started
    finally:
        close()
    failed = [outcome[1] for outcome in outcomes if outcome[0] != "done"]
    if failed:
        raise RuntimeError(f"a benchmark run failed:\n{failed[0]}")
    return 60.0 * len(runs) / elapsed


def main(argv=None):
    parser = argparse.ArgumentParser(prog="racelab bench", description=__doc__.split("\n\n")[0])
    parser.add_argument("--map", help="run the benchmark scenario on this map instead of the Stata basement")
    args = parser.parse_args(argv)
    scenario = load_scenario(SCENARIO, map_override=args.map)
    print(
        f"scenario {SCENARIO.name} on {scenario.map_path.name}: {scenario.filter.num_particles} particles, "
        f"{scenario.filter.sensor.num_beams_per_particle} beams, {scenario.duration:.0f} s"
    )
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}")
    factor = closed_loop_factor(scenario)
    alone = simulator_alone_factor(scenario)
    print(
        f"closed loop: {factor:.1f}x real time; the simulator alone in the same configuration (no filter, no "
        f"recording): {alone:.1f}x; the closed loop reaches {factor / alone:.0%} of it"
    )
    seconds = run_command_seconds(args.map)
    print(f"racelab run of the {scenario.duration:.0f} s scenario, start-up included: {seconds:.1f} s")
    one = sweep_throughput(1, args.map)
    two = sweep_throughput(2, args.map)
    print(
        f"sweep of {SWEEP_RUNS} runs of {SWEEP_RUN_SECONDS:.0f} s: 1 worker {one:.1f} runs/min, "
        f"2 workers {two:.1f} runs/min, speed-up {two / one:.2f}x"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
