"""The dependency rules of ARCHITECTURE.md: import each package in a fresh interpreter and inspect sys.modules."""

from __future__ import annotations

import json
import pkgutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
FORBIDDEN_FOR_LOCALIZATION = {"racesim", "experiments", "pymunk", "gymnasium", "matplotlib", "rclpy"}
# The map's value type with the search path its loader finds maps on, and the SE(2) maths.
ALLOWED_LOCALIZATION_IN_RACESIM = {
    "localization",
    "localization.map",
    "localization.map_search",
    "localization.geometry",
    "localization.yaml_file",
}


def submodules(package, exclude=()):
    """Every importable module of a top-level package of the project, but those under ``exclude`` prefixes.

    ``__main__`` modules are programs, not libraries: importing one runs it.
    """
    names = [package]
    for info in pkgutil.walk_packages([str(ROOT.joinpath(*package.split(".")))], prefix=f"{package}."):
        if not info.name.endswith(".__main__") and not info.name.startswith(tuple(exclude)):
            names.append(info.name)
    return names


def modules_loaded_by(module):
    code = f"import importlib, json, sys; importlib.import_module({module!r}); print(json.dumps(sorted(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True)
    return {name for name in json.loads(out.stdout)}


def top_levels(modules):
    return {name.split(".")[0] for name in modules}


@pytest.mark.parametrize("module", submodules("localization", exclude=("localization.ros",)))
def test_localization_stays_deployable(module):
    loaded = modules_loaded_by(module)
    assert not (top_levels(loaded) & FORBIDDEN_FOR_LOCALIZATION)


@pytest.mark.parametrize("module", submodules("racesim"))
def test_racesim_uses_only_the_shared_value_types(module):
    loaded = modules_loaded_by(module)
    from_localization = {name for name in loaded if name.split(".")[0] == "localization"}
    assert from_localization <= ALLOWED_LOCALIZATION_IN_RACESIM
    assert not (top_levels(loaded) & {"experiments", "rclpy", "matplotlib"})


@pytest.mark.parametrize(
    "module", submodules("experiments", exclude=("experiments.figures.", "experiments.ros_bridge"))
)
def test_experiments_import_matplotlib_lazily_and_never_rclpy(module):
    """Only the figure modules load matplotlib (and the figures package itself only when drawing); only the ROS
    bridge loads rclpy."""
    loaded = modules_loaded_by(module)
    assert not (top_levels(loaded) & {"rclpy", "matplotlib"})


@pytest.mark.parametrize("module", submodules("localization.ros"))
def test_the_ros_adapter_uses_no_simulator_or_experiment_code(module):
    loaded = modules_loaded_by(module)
    assert not (top_levels(loaded) & {"racesim", "experiments", "pymunk", "gymnasium", "matplotlib"})


def test_the_rule_checker_sees_a_violation():
    """The inspection is real: importing the simulator's physics engine shows up in sys.modules."""
    assert "pymunk" in top_levels(modules_loaded_by("pymunk"))
