"""The project installed from a wheel, away from the checkout: its own map is package data, found by name.

The test builds a wheel from a copy of the project's files, installs it with ``--no-deps`` into a new virtual
environment and makes the dependencies importable there through a ``.pth`` file that lists this environment's
site-packages. A path line in a ``.pth`` file only extends ``sys.path``: the ``.pth`` files inside that folder are
not run, so the editable install's import hook of this checkout stays out, and the installed copy is what the new
environment imports. A fresh interpreter of that environment, started in a temporary folder with no map search
path set, then loads the default map and builds the simulator on it.

The wheel is built without build isolation, with the build backend the project asks for (setuptools >= 77 and
wheel), which the ``dev`` extra installs into this environment, so nothing is downloaded.
"""

from __future__ import annotations

import json
import os
import shutil
import site
import subprocess
import sys
import venv
from pathlib import Path

import numpy as np
import pytest

from localization.map import load_map
from racesim.simulator import Simulator

ROOT = Path(__file__).resolve().parent.parent
NOT_SOURCES = shutil.ignore_patterns(
    ".git",
    ".venv",
    "build",
    "dist",
    "results",
    "__pycache__",
    "*.egg-info",
    ".pytest_cache",
    ".ruff_cache",
    ".mypy_cache",
)
SUBPROCESS_TIMEOUT_S = 300

CHECK = """
import json, sys
import localization, racesim
from localization.map import load_map
from localization.map_search import PROJECT_MAPS_DIR
from racesim.simulator import Simulator

grid = load_map()
sim = Simulator(grid, seed=0, start_pose=(0.0, 0.0, 0.0))
print(json.dumps({
    "localization": localization.__file__,
    "racesim": racesim.__file__,
    "maps_dir": str(PROJECT_MAPS_DIR),
    "map": grid.name,
    "size": [grid.width, grid.height, grid.resolution],
    "sys_path": sys.path,
    "editable_finders": [repr(finder) for finder in sys.meta_path if "editable" in repr(finder).lower()],
    "walls": len(sim.world.segments),
    "ranges": sim.scan().ranges.tolist(),
}))
"""


def _run(command, **kwargs):
    return subprocess.run(command, capture_output=True, text=True, timeout=SUBPROCESS_TIMEOUT_S, **kwargs)


def build_wheel(out_dir):
    """Build the project's wheel into ``out_dir`` from a copy of its files; returns the wheel's path.

    A copy, so that setuptools' ``build/`` and ``*.egg-info`` folders neither land in the checkout nor carry stale
    files of an earlier build into the wheel.
    """
    source = out_dir / "source"
    shutil.copytree(ROOT, source, ignore=NOT_SOURCES)
    command = [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "--no-index"]
    built = _run([*command, "-w", str(out_dir), str(source)])
    assert built.returncode == 0, built.stdout[-4000:] + built.stderr[-4000:]
    (wheel,) = out_dir.glob("racelab-*.whl")
    return wheel


def make_venv_with_this_venvs_packages(path):
    """A new virtual environment at ``path`` whose ``.pth`` file lists this environment's site-packages.

    Returns the new environment's python and its site-packages folder.
    """
    venv.create(path, with_pip=False)
    python = path / ("Scripts" if os.name == "nt" else "bin") / "python"
    purelib = _run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"], check=True)
    site_packages = Path(purelib.stdout.strip())
    (site_packages / "racelab_dependencies.pth").write_text("".join(f"{p}\n" for p in site.getsitepackages()))
    return python, site_packages


def test_an_installed_wheel_loads_its_own_default_map_and_builds_the_simulator(tmp_path):
    wheel = build_wheel(tmp_path / "wheel")
    python, site_packages = make_venv_with_this_venvs_packages(tmp_path / "venv")
    installed = _run(
        [sys.executable, "-m", "pip", "--python", str(python), "install", "--no-deps", "--no-index", str(wheel)]
    )
    assert installed.returncode == 0, installed.stdout[-4000:] + installed.stderr[-4000:]
    assert (site_packages / "localization" / "maps" / "basement_loop.png").is_file()
    assert (site_packages / "localization" / "py.typed").is_file()  # PEP 561: the package's hints are for its users

    workdir = tmp_path / "elsewhere"
    workdir.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "RACELAB_MAP_PATH", "RACESIM_MAP_PATH")}
    checked = _run([str(python), "-I", "-c", CHECK], cwd=workdir, env=env)
    assert checked.returncode == 0, checked.stderr[-4000:]
    report = json.loads(checked.stdout)

    # The installed copy is imported, not the checkout, and the default map comes from inside the new venv.
    for key in ("localization", "racesim", "maps_dir", "map"):
        assert Path(report[key]).is_relative_to(site_packages), (key, report[key])
    assert Path(report["map"]) == site_packages / "localization" / "maps" / "basement_loop.yaml"
    assert not any(Path(entry).resolve() == ROOT for entry in report["sys_path"] if entry)
    assert report["editable_finders"] == []
    assert report["size"] == [1250, 860, 0.05]
    # The simulator built there sees what the checkout's sees: the same walls, the same scan, bit for bit.
    sim = Simulator(load_map(), seed=0, start_pose=(0.0, 0.0, 0.0))
    assert report["walls"] == len(sim.world.segments) > 100
    ranges = np.array(report["ranges"], dtype=np.float32)
    np.testing.assert_array_equal(ranges, sim.scan().ranges)
    # From the start, in the 2.2 m south hallway facing east, the beam to the left meets its wall about 1.1 m away.
    assert ranges[900] == pytest.approx(1.1, abs=0.05)
