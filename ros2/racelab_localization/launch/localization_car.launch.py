"""Launch the particle_filter node on the car (/vesc/odom, base_link, wall time).

``ros2 launch racelab_localization localization_car.launch.py [map_yaml:=...] [use_sim_time:=...]``: this
package's localization.launch.py with ``config:=car.yaml``; its other arguments pass through.
"""

from launch import LaunchDescription
from launch.actions import IncludeLaunchDescription
from launch.launch_description_sources import PythonLaunchDescriptionSource
from launch.substitutions import PathJoinSubstitution
from launch_ros.substitutions import FindPackageShare

PACKAGE = "racelab_localization"
PARAMS = "car.yaml"


def generate_launch_description():
    generic = PathJoinSubstitution([FindPackageShare(PACKAGE), "launch", "localization.launch.py"])
    return LaunchDescription(
        [IncludeLaunchDescription(PythonLaunchDescriptionSource(generic), launch_arguments={"config": PARAMS}.items())]
    )
