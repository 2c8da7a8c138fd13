"""The ament package in ros2/racelab_localization: its manifest, entry point, launch files, and a colcon build."""

from __future__ import annotations

import ast
import importlib.util
import os
import signal
import subprocess
import sys
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

pytest.importorskip("rclpy", reason="rclpy is not installed (python3 tasks.py installs requirements/ros.txt)")

ROOT = Path(__file__).resolve().parents[2]
PACKAGE_DIR = ROOT / "ros2" / "racelab_localization"
PACKAGE = "racelab_localization"
MESSAGE_PACKAGES = {
    "rclpy",
    "geometry_msgs",
    "nav_msgs",
    "sensor_msgs",
    "std_msgs",
    "diagnostic_msgs",
    "builtin_interfaces",
}
ENTRY_POINT = "particle_filter = localization.ros:main"
COLCON = Path(sys.executable).with_name("colcon")


def setup_call():
    """The keyword arguments of the ``setup(...)`` call in setup.py, as AST nodes."""
    tree = ast.parse((PACKAGE_DIR / "setup.py").read_text())
    call = next(n for n in ast.walk(tree) if isinstance(n, ast.Call) and getattr(n.func, "id", "") == "setup")
    return {keyword.arg: keyword.value for keyword in call.keywords}


def test_package_xml_is_format_3_with_exec_depends_on_rclpy_and_the_messages():
    root = ET.parse(PACKAGE_DIR / "package.xml").getroot()
    assert root.tag == "package" and root.get("format") == "3"
    for required in ("name", "version", "description", "maintainer", "license"):
        assert (root.findtext(required) or "").strip(), required
    assert root.findtext("name") == PACKAGE
    assert root.find("maintainer").get("email")
    exec_depends = {e.text for e in root.findall("exec_depend")}
    assert exec_depends >= MESSAGE_PACKAGES | {"tf2_ros", "launch", "launch_ros"}
    assert root.find("export").findtext("build_type") == "ament_python"


def test_setup_installs_the_marker_the_manifest_launch_and_config_and_the_entry_point():
    keywords = setup_call()
    entry_points = ast.literal_eval(keywords["entry_points"])
    assert entry_points == {"console_scripts": [ENTRY_POINT]}
    assert (PACKAGE_DIR / "resource" / PACKAGE).is_file()
    cfg = (PACKAGE_DIR / "setup.cfg").read_text()
    assert f"script_dir=$base/lib/{PACKAGE}" in cfg and f"install_scripts=$base/lib/{PACKAGE}" in cfg
    module, function = ENTRY_POINT.split(" = ")[1].split(":")
    assert callable(getattr(importlib.import_module(module), function))


def test_the_config_files_are_the_params_files_of_localization_ros():
    for name in ("sim.yaml", "car.yaml"):
        config = PACKAGE_DIR / "config" / name
        assert config.resolve() == (ROOT / "localization" / "ros" / "params" / name).resolve()


def _launch_tree(name):
    tree = ast.parse((PACKAGE_DIR / "launch" / f"{name}.launch.py").read_text())
    assert any(isinstance(n, ast.FunctionDef) and n.name == "generate_launch_description" for n in tree.body)
    constants = {
        target.id: node.value.value
        for node in tree.body
        if isinstance(node, ast.Assign) and isinstance(node.value, ast.Constant)
        for target in node.targets
    }
    return tree, constants


def test_the_generic_launch_file_starts_the_entry_point_with_a_config_of_the_package():
    tree, constants = _launch_tree("localization")
    assert constants == {"PACKAGE": PACKAGE, "DEFAULT_CONFIG": "sim.yaml"}
    executables = [
        keyword.value.value
        for node in ast.walk(tree)
        if isinstance(node, ast.Call) and getattr(node.func, "id", "") == "Node"
        for keyword in node.keywords
        if keyword.arg == "executable"
    ]
    assert executables == [ENTRY_POINT.split(" = ")[0]]
    arguments = [
        node.args[0].value
        for node in ast.walk(tree)
        if isinstance(node, ast.Call) and getattr(node.func, "id", "") == "DeclareLaunchArgument"
    ]
    assert arguments == ["config", "params_file", "map_yaml", "use_sim_time"]


@pytest.mark.parametrize(("launch", "params"), [("localization_sim", "sim.yaml"), ("localization_car", "car.yaml")])
def test_the_sim_and_car_launch_files_include_the_generic_one_with_their_config(launch, params):
    tree, constants = _launch_tree(launch)
    assert constants == {"PACKAGE": PACKAGE, "PARAMS": params}
    (config,) = [
        node for node in ast.walk(tree) if isinstance(node, ast.Dict) and [k.value for k in node.keys] == ["config"]
    ]
    assert config.values[0].id == "PARAMS"
    included = [n.value for n in ast.walk(tree) if isinstance(n, ast.Constant) and str(n.value).endswith(".launch.py")]
    assert included == ["localization.launch.py"]
    assert (PACKAGE_DIR / "config" / params).is_file()


@pytest.mark.skipif(
    not COLCON.exists() or importlib.util.find_spec("colcon_ros") is None,
    reason="colcon is not installed next to this Python (requirements/ros.txt installs colcon-core and colcon-ros)",
)
def test_colcon_builds_the_package_and_its_installed_entry_point_starts_the_node(tmp_path):
    build = subprocess.run(
        [
            str(COLCON),
            "--log-base",
            str(tmp_path / "log"),
            "build",
            "--base-paths",
            str(ROOT / "ros2"),
            "--build-base",
            str(tmp_path / "build"),
            "--install-base",
            str(tmp_path / "install"),
        ],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert build.returncode == 0, build.stdout + build.stderr
    install = tmp_path / "install"
    share = install / PACKAGE / "share" / PACKAGE
    assert (install / PACKAGE / "share" / "ament_index" / "resource_index" / "packages" / PACKAGE).is_file()
    assert {p.name for p in (share / "launch").iterdir()} == {
        "localization.launch.py",
        "localization_sim.launch.py",
        "localization_car.launch.py",
    }
    assert (share / "config" / "car.yaml").read_text() == (ROOT / "localization/ros/params/car.yaml").read_text()
    executable = install / PACKAGE / "lib" / PACKAGE / "particle_filter"
    assert executable.read_text().startswith(f"#!{sys.executable}")

    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}"}
    lookup = (
        "from ament_index_python.packages import get_package_share_directory as g; print(g('racelab_localization'))"
    )
    found = subprocess.run(
        ["bash", "-c", f'. {install / "setup.sh"} && python -c "{lookup}"'], capture_output=True, text=True, env=env
    )
    assert found.stdout.strip() == str(share), found.stderr  # what ros2 launch uses to find the launch files

    # As after ". install/setup.sh" (setup.bash with colcon-bash, as on the car): run the node until Ctrl-C.
    command = (
        f". {install / 'setup.sh'} && "
        f"exec {executable} --ros-args -p map_yaml:=basement_loop -p range_method:=ray_marching"
    )
    node = subprocess.Popen(
        ["bash", "-c", command], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env
    )
    lines = []
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        line = node.stdout.readline()
        if not line:
            break
        lines.append(line)
        if "filter ready" in line:
            break
    node.send_signal(signal.SIGINT)
    rest, _ = node.communicate(timeout=20)
    output = "".join(lines) + rest
    assert "filter ready; waiting for /initialpose" in output, output
    assert node.returncode == 0, output
