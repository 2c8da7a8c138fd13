"""Small scenario files on the project's own map, written into a test's temporary folder."""

from __future__ import annotations

import textwrap

import pytest

SHORT_LOOP = """
    description = "a short drive east along the basement loop's south hallway"
    map = "basement_loop"
    duration_s = {duration}
    seed = 0

    [start]
    x = 0.0
    y = 0.0
    theta_deg = 0.0

    [filter]
    num_particles = 100
    num_beams_per_particle = 60
    kld_sampling = false
    motion_noise = [0.2, 0.2, 0.5]
    motion_noise_floor = [0.004, 0.004, 0.004]

    [driver]
    kind = "pure_pursuit"
    speed_mps = 2.0
    loop = false
    waypoints = [[0.0, 0.0], [25.0, 0.0]]
    {extra}
"""


def _write(folder, name, duration, extra):
    path = folder / f"{name}.toml"
    path.write_text(textwrap.dedent(SHORT_LOOP).format(duration=duration, extra=textwrap.dedent(extra)))
    return path


@pytest.fixture
def write_scenario(tmp_path):
    """``write_scenario(name="short", duration=3.0, extra="")`` -> path of a short basement_loop scenario file."""

    def write(name="short", duration=3.0, extra=""):
        return _write(tmp_path, name, duration, extra)

    return write


@pytest.fixture(scope="session")
def scenario_file():
    """``scenario_file(folder, name, duration, extra)`` -> path of a short basement_loop scenario file."""
    return _write


@pytest.fixture(scope="module")
def four_second_scenario(tmp_path_factory):
    """Path of a 4 s basement_loop scenario without disturbances, shared by a test module."""
    return _write(tmp_path_factory.mktemp("scenario"), "short", 4.0, "")
