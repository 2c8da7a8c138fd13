"""ARCHITECTURE.md for the ROS adapter: localization.ros may add rclpy and ROS messages, nothing of the harness."""

from __future__ import annotations

import json
import pkgutil
import subprocess
import sys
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
