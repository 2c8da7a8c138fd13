"""ARCHITECTURE.md for the ROS adapter: localization.ros may add rclpy and ROS messages, nothing of the harness;
the ROS packages it imports are in requirements/ros.txt (off the car) and in the ament package.xml (on the car)."""

from __future__ import annotations

import ast
import json
import pkgutil
import re
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

pytest.importorskip("rclpy", reason="rclpy is not installed (python3 tasks.py installs requirements/ros.txt)")

ROOT = Path(__file__).resolve().parents[2]
FORBIDDEN = {"racesim", "experiments", "pymunk", "gymnasium", "matplotlib"}
MODULES = ["localization.ros"] + [
    info.name
    for info in pkgutil.walk_packages([str(ROOT / "localization" / "ros")], prefix="localization.ros.")
    if not info.name.endswith("__main__")
]


CHECK = """
import importlib, json, sys
forbidden = set(sys.argv[1].split(","))
found = {}
for module in sys.argv[2:]:
    importlib.import_module(module)
    found[module] = sorted({name.split(".")[0] for name in sys.modules} & forbidden)
print(json.dumps(found))
"""


def test_the_ros_adapter_imports_nothing_of_the_simulator_the_experiments_or_plotting():
    """Every module imported in turn in one fresh interpreter; the first one to pull a forbidden package shows."""
    command = [sys.executable, "-c", CHECK, ",".join(sorted(FORBIDDEN)), *MODULES]
    found = json.loads(subprocess.run(command, capture_output=True, text=True, cwd=ROOT, check=True).stdout)
    assert set(found) == set(MODULES) and len(MODULES) > 5
    assert found == {module: [] for module in MODULES}


# Imported by the adapter but installed by another requirement of requirements/ros.txt.
INSTALLED_WITH = {"rcl_interfaces": "ros-rclpy"}


def ros_packages_imported():
    """Top-level ROS packages (rclpy, *_msgs, *_interfaces) named in an import statement of localization/ros."""
    names = set()
    for path in (ROOT / "localization" / "ros").rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                names.update(alias.name.split(".")[0] for alias in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names.add(node.module.split(".")[0])
    return {name for name in names if name == "rclpy" or name.endswith(("_msgs", "_interfaces"))}


def test_every_ros_package_the_adapter_imports_is_a_requirement_and_an_exec_depend():
    imported = ros_packages_imported()
    assert {"rclpy", "std_msgs", "diagnostic_msgs"} <= imported
    requirement_lines = (ROOT / "requirements" / "ros.txt").read_text().splitlines()
    requirements = {re.split(r"[\[<>=;\s]", line, maxsplit=1)[0] for line in requirement_lines if line.strip()}
    wheels = {name: INSTALLED_WITH.get(name, "ros-" + name.replace("_", "-")) for name in imported}
    assert {name: wheel for name, wheel in wheels.items() if wheel not in requirements} == {}
    manifest = ET.parse(ROOT / "ros2" / "racelab_localization" / "package.xml").getroot()
    assert imported - {e.text for e in manifest.findall("exec_depend")} == set()
