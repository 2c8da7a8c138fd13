"""racelab bench's simulator-alone measurement drives the same scenario without a filter."""

from __future__ import annotations

import numpy as np

from experiments.bench import _drive_on_truth, simulator_alone_factor
from experiments.drive import seed_streams
from experiments.runner import run_episode
from experiments.scenario import load_scenario


def test_the_simulator_alone_drives_the_scenario_as_the_closed_loop_does(write_scenario):
    scenario = load_scenario(write_scenario(duration=1.0))
    drive = _drive_on_truth(scenario, seed_streams(0)[0])
    for _ in range(drive.steps):
        drive.step()
    # The driver steers on the truth in both, so the car ends where the closed loop's does.
    closed_loop = run_episode(scenario, seed=0)
    final = closed_loop.timeseries
    np.testing.assert_allclose(drive.truth()[:2], [final["true_x"][-1], final["true_y"][-1]], atol=0.1)
    drive.close()
    assert simulator_alone_factor(scenario) > 0.0
