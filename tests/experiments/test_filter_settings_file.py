"""Settings files for a replay (experiments.filter_settings_file) and the text reading they share with every TOML
file (experiments.tables.read_text): each bad file is an error naming the file and the key, before any work."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from experiments.filter_settings_file import read_filter_settings
from experiments.tables import ScenarioError, read_toml

PARAMS = "particle_filter:\n  ros__parameters:\n"


def params_file(tmp_path, body, name="p.yaml"):
    """A params file for ``particle_filter`` whose ``ros__parameters`` are the lines of ``body``."""
    path = tmp_path / name
    path.write_text(PARAMS + "".join(f"    {line}\n" for line in body.splitlines()), encoding="utf-8")
    return path


def refused(path):
    with pytest.raises(ScenarioError) as caught:
        read_filter_settings(path)
    return str(caught.value)


# --- reading the file as text, the same for both forms ----------------------------------------------------------

LATIN1 = {
    "YAML": b"particle_filter:\n  ros__parameters:\n    # r\xe9glages\n    num_particles: 300\n",
    "TOML": b"# r\xe9glages\nnum_particles = 300\n",
}


@pytest.mark.parametrize(("kind", "line"), [("YAML", 3), ("TOML", 1)])
def test_a_file_that_is_not_utf8_names_the_file_and_where_the_bad_byte_is(tmp_path, kind, line):
    path = tmp_path / f"latin1.{kind.lower()}"
    path.write_bytes(LATIN1[kind])
    column = 8 if kind == "YAML" else 4  # the e-acute after "    # r" and "# r"
    expected = f"not UTF-8 text (byte 0xe9 at line {line}, column {column}: invalid continuation byte)"
    assert refused(path) == f"{path}: not valid {kind}: {expected}"


@pytest.mark.parametrize("kind", ["YAML", "TOML"])
def test_a_folder_or_a_missing_file_is_an_error_naming_it(tmp_path, kind):
    folder = tmp_path / f"adir.{kind.lower()}"
    folder.mkdir()
    assert refused(folder) == f"{folder}: expected a {kind} file, but it is a folder"
    missing = tmp_path / f"absent.{kind.lower()}"
    assert refused(missing) == f"{missing}: no such file"


@pytest.mark.parametrize("suffix", [".yaml", ".toml"])
def test_a_file_the_system_cannot_open_is_an_error_naming_it(tmp_path, suffix):
    path = tmp_path / f"{'x' * 300}{suffix}"  # longer than a file name may be
    assert refused(path) == f"{path}: cannot be read (File name too long)"


def test_a_toml_file_may_start_with_a_byte_order_mark(tmp_path):
    path = tmp_path / "bom.toml"
    path.write_bytes(b"\xef\xbb\xbfnum_particles = 300\r\n")
    assert read_toml(path) == {"num_particles": 300}
    assert read_filter_settings(path).filter == {"num_particles": 300}


def test_a_bad_byte_after_a_byte_order_mark_is_placed_in_the_text_after_it(tmp_path):
    path = tmp_path / "bom.toml"
    path.write_bytes(b"\xef\xbb\xbfa = 1\nb = '\xff'\n")
    with pytest.raises(ScenarioError) as caught:
        read_toml(path)
    expected = "not UTF-8 text (byte 0xff at line 2, column 6: invalid start byte)"
    assert str(caught.value) == f"{path}: not valid TOML: {expected}"


def test_a_params_file_may_start_with_a_byte_order_mark(tmp_path):
    path = tmp_path / "bom.yaml"
    path.write_bytes(b"\xef\xbb\xbf" + PARAMS.encode() + b"    num_particles: 300\n")
    assert read_filter_settings(path).filter == {"num_particles": 300}


@pytest.mark.parametrize("name", ["upper.YAML", "mixed.Yml", "lower.yml"])
def test_the_yaml_suffix_is_recognised_in_any_case(tmp_path, name):
    assert read_filter_settings(params_file(tmp_path, "num_particles: 300", name)).filter == {"num_particles": 300}


def test_a_toml_suffix_in_upper_case_is_still_toml(tmp_path):
    path = tmp_path / "flat.TOML"
    path.write_text("num_particles = 300\n")
    assert read_filter_settings(path).filter == {"num_particles": 300}


# --- numbers as ROS reads them ----------------------------------------------------------------------------------


def test_scientific_notation_without_a_dot_is_a_number_as_for_ros(tmp_path):
    settings = read_filter_settings(params_file(tmp_path, "kld_err: 5e-2\nnum_particles: 1e3\nmax_odometry_dt: 5E-1"))
    assert settings.filter == {"kld_err": 0.05, "num_particles": 1000}
    assert settings.node == {"max_odometry_dt": 0.5}


@given(st.floats(min_value=1e-300, max_value=1e300))
def test_any_positive_float_as_python_writes_it_reads_back_as_max_odometry_dt(tmp_path_factory, seconds):
    path = params_file(tmp_path_factory.mktemp("p"), f"max_odometry_dt: {seconds!r}")
    assert read_filter_settings(path).node == {"max_odometry_dt": seconds}


# --- the node's parameters a replay has -------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("line", "expected"),
    [
        ('max_odometry_dt: "1.0"', "max_odometry_dt: expected a positive number of seconds, got '1.0'"),
        ("max_odometry_dt: -1.0", "max_odometry_dt: expected a positive number of seconds, got -1.0"),
        ("max_odometry_dt: 0", "max_odometry_dt: expected a positive number of seconds, got 0"),
        ("max_odometry_dt: .inf", "max_odometry_dt: expected a positive number of seconds, got inf"),
        ("max_odometry_dt: true", "max_odometry_dt: expected a positive number of seconds, got True"),
        ("scan_topic: 5", "scan_topic: expected a topic name (a non-empty string), got 5"),
        ('scan_topic: ""', "scan_topic: expected a topic name (a non-empty string), got ''"),
        ("odom_topic: [a]", "odom_topic: expected a topic name (a non-empty string), got ['a']"),
        ("odom_topic:", "odom_topic: expected a topic name (a non-empty string), got None"),
    ],
)
def test_a_bad_node_parameter_names_the_file_and_the_key(tmp_path, line, expected):
    path = params_file(tmp_path, line)
    assert refused(path) == f"{path}: {expected}"


def test_good_node_parameters_are_passed_on(tmp_path):
    path = params_file(tmp_path, "scan_topic: /laser\nodom_topic: /vesc/odom\nmax_odometry_dt: 2")
    assert read_filter_settings(path).node == {"scan_topic": "/laser", "odom_topic": "/vesc/odom", "max_odometry_dt": 2}
