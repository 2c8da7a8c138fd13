"""Launch the particle_filter node: ``ros2 launch racelab_localization localization.launch.py config:=car.yaml``.

Arguments: ``config`` (a params file of this package's config/: sim.yaml, the default, or car.yaml),
``params_file`` (default: that file), ``map_yaml`` (empty: take the map from /map), ``use_sim_time`` (default
false; true when a simulator publishes /clock). A ``map_yaml`` or ``use_sim_time`` in the params file wins over
the argument. localization_sim.launch.py and localization_car.launch.py include this file with their config.
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue
from launch_ros.substitutions import FindPackageShare

PACKAGE = "racelab_localization"
DEFAULT_CONFIG = "sim.yaml"


def generate_launch_description():
    return LaunchDescription(
        [
            DeclareLaunchArgument("config", default_value=DEFAULT_CONFIG, description="sim.yaml or car.yaml"),
            DeclareLaunchArgument(
                "params_file",
                default_value=PathJoinSubstitution(
                    [FindPackageShare(PACKAGE), "config", LaunchConfiguration("config")]
                ),
                description="particle_filter parameters in the lab's format",
            ),
            DeclareLaunchArgument("map_yaml", default_value="", description="map_server YAML; empty: use /map"),
            DeclareLaunchArgument("use_sim_time", default_value="false", description="follow /clock"),
            Node(
                package=PACKAGE,
                executable="particle_filter",
                name="particle_filter",
                output="screen",
                # Later entries win: a map_yaml or use_sim_time in the params file overrides the arguments.
                parameters=[
                    {
                        "map_yaml": ParameterValue(LaunchConfiguration("map_yaml"), value_type=str),
                        "use_sim_time": ParameterValue(LaunchConfiguration("use_sim_time"), value_type=bool),
                    },
                    LaunchConfiguration("params_file"),
                ],
            ),
        ]
    )
