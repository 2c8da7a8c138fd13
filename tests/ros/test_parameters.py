"""The node's parameters: declared with defaults and descriptions, read once into FilterConfig, errors named."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

import pytest
import yaml

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

pytest.importorskip("rclpy", reason="rclpy is not installed (python3 tasks.py installs requirements/ros.txt)")

from rcl_interfaces.msg import ParameterType
from rclpy.parameter import Parameter

from localization.config import FilterConfig
from localization.ros.node import ParticleFilterNode
from localization.ros.parameters import NODE_PARAMETERS, ParameterError, parameter_table

ROOT = Path(__file__).resolve().parents[2]
PARAMS = resources.files("localization.ros") / "params"
LAB_PARAMETERS = (
    "num_particles",
    "num_beams_per_particle",
    "scan_field_of_view",
    "scan_theta_discretization",
    "lidar_scale_to_map_scale",
    "deterministic",
    "particle_filter_frame",
    "scan_topic",
    "odom_topic",
    "map_topic",
)
ROS_TYPES = {
    bool: ParameterType.PARAMETER_BOOL,
    int: ParameterType.PARAMETER_INTEGER,
    float: ParameterType.PARAMETER_DOUBLE,
    str: ParameterType.PARAMETER_STRING,
    tuple: ParameterType.PARAMETER_DOUBLE_ARRAY,
}


def build(ros_context, **parameters):
    return ParticleFilterNode(parameters=parameters, context=ros_context)


@pytest.fixture
def node(ros_context):
    node = build(ros_context)
    yield node
    node.destroy_node()


def test_every_filter_setting_and_every_lab_parameter_is_declared_with_its_default_and_description(node):
    table = parameter_table()
    assert set(FilterConfig.descriptions()) <= set(table)
    assert set(LAB_PARAMETERS) <= set(table)
    for name, (default, description) in table.items():
        descriptor = node.describe_parameter(name)
        assert descriptor.description == description and description
        assert descriptor.read_only
        assert descriptor.type == ROS_TYPES[type(default)], name
        value = node.get_parameter(name).value
        assert (tuple(value) if isinstance(default, tuple) else value) == default, name


def test_the_labs_defaults_reach_the_filter_config(node):
    config, settings = node.settings.filter, node.settings
    assert (config.num_particles, config.sensor.num_beams_per_particle, config.sensor.scan_theta_discretization) == (
        200,
        100,
        500,
    )
    assert (config.sensor.scan_field_of_view, config.sensor.lidar_scale_to_map_scale, config.motion.deterministic) == (
        4.71,
        1.0,
        False,
    )
    assert config.sensor.lidar_offset_x == 0.0
    assert (settings.scan_topic, settings.odom_topic, settings.map_topic) == ("/scan", "/odom", "/map")
    assert settings.particle_filter_frame == "base_link_pf"
    assert config == FilterConfig()


def test_overrides_are_read_into_the_filter_config(ros_context):
    node = build(
        ros_context,
        num_particles=321,
        motion_noise=(0.2, 0.1, 0.05),
        lidar_offset_x=0,  # an integer for a double: the in-process helper converts it
        resampler="stratified",
        seed=9,
        particle_filter_frame="/base_link",
    )
    config = node.settings.filter
    assert (config.num_particles, config.motion.motion_noise, config.sensor.lidar_offset_x) == (
        321,
        (0.2, 0.1, 0.05),
        0.0,
    )
    assert (config.resampling.resampler, config.seed) == ("stratified", 9)
    assert node.settings.particle_filter_frame == "base_link"  # tf2 refuses a leading slash
    node.destroy_node()


def test_parameters_are_read_once_so_setting_one_later_is_refused(node):
    result = node.set_parameters([Parameter("num_particles", value=50)])[0]
    assert not result.successful
    assert node.settings.filter.num_particles == 200


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ([Parameter("lidar_offset_x", value="0.2")], "parameter 'lidar_offset_x': expected a number, got '0.2'"),
        ([Parameter("num_particles", value=2.5)], "parameter 'num_particles': expected an integer, got 2.5"),
        ([Parameter("motion_noise", value=[True] * 3)], "parameter 'motion_noise': expected a list of 3 numbers"),
        ([Parameter("num_particles", value=0)], "parameter: num_particles: expected a value >= 1 particles, got 0"),
        ([Parameter("motion_noise", value=[0.1, 0.1])], "parameter: motion_noise: expected 3 numbers"),
        ([Parameter("range_method", value="raymarch")], "parameter: range_method: expected one of"),
        ([Parameter("publish_tf", value="map")], "parameter 'publish_tf': expected one of"),
        ([Parameter("particle_decimation", value=-1)], "parameter 'particle_decimation'"),
        ([Parameter("num_threads", value=999)], "parameter 'num_threads': expected 0 (numba's default) to"),
        ([Parameter("diagnostics_period", value=0.0)], "parameter 'diagnostics_period': expected a positive"),
        ([Parameter("diagnostics_period", value=-1.0)], "parameter 'diagnostics_period': expected a non-negative"),
        ([Parameter("num_particels", value=100)], "unknown parameter(s) ['num_particels']"),
        ([Parameter("map_yaml", value="no_such_map")], "parameter 'map_yaml': no map named 'no_such_map'"),
    ],
)
def test_a_bad_value_is_an_error_naming_the_parameter(ros_context, overrides, message):
    with pytest.raises(ParameterError) as error:
        ParticleFilterNode(parameter_overrides=overrides, context=ros_context)
    assert message in str(error.value)


def test_the_in_process_helper_refuses_an_unknown_name(ros_context):
    with pytest.raises(ParameterError, match="unknown parameter 'num_particels'"):
        build(ros_context, num_particels=100)


@pytest.mark.parametrize("name", ["sim.yaml", "car.yaml"])
def test_the_params_files_are_in_the_labs_format_and_declare_nothing_unknown(ros_context, name):
    document = yaml.safe_load((PARAMS / name).read_text())
    assert list(document) == ["particle_filter"] and list(document["particle_filter"]) == ["ros__parameters"]
    values = document["particle_filter"]["ros__parameters"]
    assert set(values) <= set(parameter_table())
    node = ParticleFilterNode(context=ros_context, cli_args=["--ros-args", "--params-file", str(PARAMS / name)])
    for key, value in values.items():
        assert node.get_parameter(key).value == value, key
    node.destroy_node()


def test_sim_and_car_params_differ_where_the_lab_says(ros_context):
    sim, car = (
        ParticleFilterNode(context=ros_context, cli_args=["--ros-args", "--params-file", str(PARAMS / name)])
        for name in ("sim.yaml", "car.yaml")
    )
    assert (sim.settings.scan_topic, sim.settings.odom_topic, sim.settings.particle_filter_frame) == (
        "/scan",
        "/odom",
        "base_link_pf",
    )
    assert (car.settings.scan_topic, car.settings.odom_topic, car.settings.particle_filter_frame) == (
        "/scan",
        "/vesc/odom",
        "base_link",
    )
    assert sim.settings.filter.sensor.lidar_offset_x == car.settings.filter.sensor.lidar_offset_x == 0.275
    sim.destroy_node()
    car.destroy_node()


def test_the_params_files_ship_as_package_data():
    package_data = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-data"]
    patterns = package_data["localization.ros"]
    shipped = {p.name for pattern in patterns for p in (ROOT / "localization" / "ros").glob(pattern)}
    assert {"sim.yaml", "car.yaml"} <= shipped


def test_node_parameters_do_not_shadow_filter_settings():
    assert not set(NODE_PARAMETERS) & set(FilterConfig.descriptions())
