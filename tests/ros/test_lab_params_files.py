"""The RSS lab's own params files, unchanged: accepted, their unused names ignored with a word, mistakes named.

The files here are written by the tests with the keys and value types of the lab's (mit-rss/localization's
localization/params.yaml of 2024 and later, and real_params.yaml for the car), not copies of them.
"""

from __future__ import annotations

import pytest

pytest.importorskip("rclpy", reason="rclpy is not installed (python3 tasks.py installs requirements/ros.txt)")

from localization.ros.node import ParticleFilterNode
from localization.ros.parameters import LAB_PARAMETERS, ParameterError, parameter_table

LAB_2024 = """\
particle_filter:
  ros__parameters:
    num_particles: 250
    num_beams_per_particle: 90
    scan_field_of_view: 4.5
    scan_theta_discretization: 500.0
    map_topic: "/map"
    scan_topic: "/scan"
    odom_topic: "/odom"
    particle_filter_frame: "/base_link_pf"
    deterministic: true
    lidar_scale_to_map_scale: 1.0
"""

LAB_CAR = """\
particle_filter:
  ros__parameters:
    num_particles: 150
    num_beams_per_particle: 99
    scan_field_of_view: 4.71
    angle_step: 11
    scan_theta_discretization: 500.0
    map_topic: "/map"
    scan_topic: "/scan"
    odom_topic: "/vesc/odom"
    particle_filter_frame: "/base_link"
    deterministic: false
    lidar_scale_to_map_scale: 1.0
"""

# The names of the lab's files that are not this node's, with values of the types the lab writes
# (mit-racecar/particle_filter's pf_params.yaml and launch file, mit-rss/localization's ROS 1 launch file).
OTHER_LAB_VALUES = {
    "angle_step": 18,
    "odometry_topic": "/vesc/odom",
    "max_particles": 4000,
    "max_viz_particles": 60,
    "theta_discretization": 112,
    "max_range": 10,
    "squash_factor": 2.2,
    "viz": True,
    "fine_timing": False,
    "publish_odom": True,
    "z_hit": 0.75,
    "z_short": 0.01,
    "z_max": 0.07,
    "z_rand": 0.12,
    "motion_dispersion_x": 0.05,
    "motion_dispersion_y": 0.025,
    "motion_dispersion_theta": 0.25,
    "rangelib_variant": 2,
    "map_addr": "maps/f110-map.yaml",
}


def ignored_lines(output):
    return [line for line in output.splitlines() if "ignoring the RSS lab's parameter" in line]


def start(ros_context, tmp_path, text, name="params.yaml", **node_kwargs):
    path = tmp_path / name
    path.write_text(text)
    cli_args = ["--ros-args", "--params-file", str(path)]
    return path, ParticleFilterNode(context=ros_context, cli_args=cli_args, **node_kwargs)


def file_with(values, key="particle_filter"):
    """A params file for node ``key`` with ``values``, written as YAML scalars (``true``, ``500.0``, ``"/odom"``)."""
    lines = [f"{key}:", "  ros__parameters:"]
    lines += [f"    {name}: {str(v).lower() if isinstance(v, bool) else v}" for name, v in values.items()]
    return "\n".join(lines) + "\n"


def test_the_labs_2024_params_file_starts_the_node_with_its_values(ros_context, tmp_path, capfd):
    _, node = start(ros_context, tmp_path, LAB_2024)
    config, settings = node.settings.filter, node.settings
    assert (config.num_particles, config.sensor.num_beams_per_particle, config.sensor.scan_field_of_view) == (
        250,
        90,
        4.5,
    )
    discretization = node.get_parameter("scan_theta_discretization").value
    assert config.sensor.scan_theta_discretization == discretization == 500 and type(discretization) is int
    assert config.motion.deterministic is True
    assert (settings.scan_topic, settings.odom_topic, settings.map_topic) == ("/scan", "/odom", "/map")
    assert settings.particle_filter_frame == "base_link_pf"
    assert ignored_lines(capfd.readouterr().err) == []
    node.destroy_node()


def test_the_labs_car_params_file_starts_the_node_and_says_it_ignores_angle_step(ros_context, tmp_path, capfd):
    _, node = start(ros_context, tmp_path, LAB_CAR)
    settings = node.settings
    assert (settings.filter.num_particles, settings.filter.sensor.num_beams_per_particle) == (150, 99)
    assert settings.filter.sensor.scan_theta_discretization == 500
    assert (settings.odom_topic, settings.particle_filter_frame) == ("/vesc/odom", "base_link")
    assert not node.has_parameter("angle_step")
    lines = ignored_lines(capfd.readouterr().err)
    assert len(lines) == 1 and "'angle_step'" in lines[0] and "num_beams_per_particle" in lines[0], lines
    node.destroy_node()


def test_each_lab_name_the_node_does_not_use_gets_one_info_line_naming_it(ros_context, tmp_path, capfd):
    assert set(OTHER_LAB_VALUES) <= set(LAB_PARAMETERS)
    _, node = start(ros_context, tmp_path, file_with(OTHER_LAB_VALUES))
    lines = ignored_lines(capfd.readouterr().err)
    unused = set(OTHER_LAB_VALUES) - set(parameter_table())  # a name the node declares is its parameter
    assert len(lines) == len(unused), lines
    for name in unused:
        assert sum(f"{name!r}" in line for line in lines) == 1, name
        assert not node.has_parameter(name)
    assert "'odometry_topic': use odom_topic" in "\n".join(lines)
    assert node.settings.filter.num_particles == 200  # max_particles is not num_particles' value
    node.destroy_node()


def test_every_lab_name_without_an_equivalent_note_is_a_parameter_of_the_node():
    declared = {name for name, instead in LAB_PARAMETERS.items() if not instead}
    assert declared <= set(parameter_table())
    assert {"scan_theta_discretization", "particle_filter_frame", "odom_topic"} <= declared


def test_an_unknown_name_beside_the_labs_names_is_still_an_error_naming_only_it(ros_context, tmp_path):
    with pytest.raises(ParameterError) as error:
        start(ros_context, tmp_path, LAB_CAR + "    num_particels: 100\n")
    assert "unknown parameter(s) ['num_particels']" in str(error.value)


@pytest.mark.parametrize(
    ("values", "read"),
    [
        ({"scan_theta_discretization": 720.0}, lambda s: s.filter.sensor.scan_theta_discretization == 720),
        ({"num_particles": 300.0}, lambda s: s.filter.num_particles == 300),
        ({"lidar_offset_x": 1}, lambda s: s.filter.sensor.lidar_offset_x == 1.0),
        ({"motion_noise": [0, 0, 1]}, lambda s: s.filter.motion.motion_noise == (0.0, 0.0, 1.0)),
        ({"transform_tolerance": 0}, lambda s: s.transform_tolerance == 0.0),
    ],
)
def test_a_number_of_the_other_numeric_type_is_converted_where_nothing_is_lost(ros_context, tmp_path, values, read):
    _, node = start(ros_context, tmp_path, file_with(values))
    assert read(node.settings)
    node.destroy_node()


@pytest.mark.parametrize(
    ("values", "message"),
    [
        ({"scan_theta_discretization": 500.5}, "parameter 'scan_theta_discretization': expected an integer, got 500.5"),
        ({"num_particles": '"200"'}, "parameter 'num_particles': expected an integer, got '200'"),
        ({"deterministic": 1}, "parameter 'deterministic': expected true or false, got 1"),
        ({"scan_field_of_view": '"4.71"'}, "parameter 'scan_field_of_view': expected a number, got '4.71'"),
    ],
)
def test_a_value_that_does_not_convert_is_an_error_naming_the_parameter(ros_context, tmp_path, values, message):
    with pytest.raises(ParameterError) as error:
        start(ros_context, tmp_path, file_with(values))
    assert message in str(error.value)


@pytest.mark.parametrize("key", ["localization", "pf", "/particle_filter_node"])
def test_a_file_for_another_node_warns_naming_the_key_the_node_expected(ros_context, tmp_path, capfd, key):
    path, node = start(ros_context, tmp_path, file_with({"num_particles": 300}, key=key))
    expected = f"params file {path} has keys [{key!r}] but none for this node: expected 'particle_filter' (or '/**')"
    assert expected in capfd.readouterr().err
    assert node.settings.filter.num_particles == 200  # rcl applied nothing
    node.destroy_node()


@pytest.mark.parametrize(
    ("text", "namespace"),
    [
        (file_with({"num_particles": 300}, key="/**"), None),
        (file_with({"num_particles": 300}, key="/particle_filter"), None),
        ("pf:\n  ros__parameters:\n    seed: 1\n" + file_with({"num_particles": 300}), None),
        ("racecar:\n  particle_filter:\n    ros__parameters:\n      num_particles: 300\n", "racecar"),
        (file_with({"num_particles": 300}, key="/**/particle_filter"), "racecar"),
    ],
)
def test_a_file_with_a_key_for_the_node_gives_no_warning(ros_context, tmp_path, capfd, text, namespace):
    _, node = start(ros_context, tmp_path, text, namespace=namespace)
    assert node.settings.filter.num_particles == 300
    assert "none for this node" not in capfd.readouterr().err
    node.destroy_node()


def test_a_file_keyed_without_the_nodes_namespace_warns_naming_its_full_name(ros_context, tmp_path, capfd):
    _, node = start(ros_context, tmp_path, LAB_2024, namespace="racecar")
    assert "expected '/racecar/particle_filter' (or '/**')" in capfd.readouterr().err
    node.destroy_node()


def test_a_yaml_syntax_error_is_an_error_naming_the_file_and_the_line(ros_context, tmp_path):
    text = LAB_2024.replace('odom_topic: "/odom"', 'odom_topic: "/odom')
    with pytest.raises(ParameterError) as error:
        start(ros_context, tmp_path, text, name="broken.yaml")
    assert f"params file {tmp_path / 'broken.yaml'}: not valid YAML at line " in str(error.value)


def test_a_file_that_is_not_utf8_is_an_error_naming_the_file_and_the_byte(ros_context, tmp_path):
    path = tmp_path / "latin1.yaml"
    path.write_bytes((file_with({"num_particles": 300}) + "# réglages\n").encode("latin-1"))
    with pytest.raises(ParameterError, match=r"latin1\.yaml: not UTF-8 text \(byte 0xe9 on line 4\)"):
        ParticleFilterNode(context=ros_context, cli_args=["--ros-args", "--params-file", str(path)])


def test_scientific_notation_without_a_dot_is_a_number_as_in_ros(ros_context, tmp_path):
    _, node = start(ros_context, tmp_path, file_with({"num_particles": 300, "kld_err": "5e-2"}))
    assert node.settings.filter.kld.kld_err == 0.05
    node.destroy_node()
