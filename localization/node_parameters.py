"""The ``particle_filter`` node's own parameters and the lab's parameter names, as plain data without ROS.

:mod:`localization.ros.parameters` declares them on the node, next to every
:class:`~localization.config.FilterConfig` setting; a replay reads the node's params files with them, without
rclpy (:mod:`experiments.filter_settings_file`).
"""

from __future__ import annotations

from collections.abc import Mapping
from types import MappingProxyType
from typing import Any

from localization.odometry import DEFAULT_MAX_DT

TF_MODES = ("particle_filter_frame", "odom", "none")

NODE_PARAMETERS: dict[str, tuple[Any, str]] = {
    "particle_filter_frame": (
        "base_link_pf",
        "frame of the estimate: child frame of /pf/pose/odom and, with publish_tf particle_filter_frame, of the "
        "map -> particle_filter_frame transform",
    ),
    "map_frame": ("map", "frame of the map and of every output"),
    "odom_frame": ("odom", "odometry frame: the child of map_frame on /tf when publish_tf is odom"),
    "scan_topic": ("/scan", "sensor_msgs/LaserScan input (sensor-data QoS)"),
    "odom_topic": (
        "/odom",
        "nav_msgs/Odometry input: its twist drives the motion model; its pose is odom -> base for publish_tf odom",
    ),
    "map_topic": ("/map", "nav_msgs/OccupancyGrid input (transient local), used when map_yaml is empty"),
    "map_yaml": (
        "",
        "map_server YAML loaded at start-up: a path, or a map name looked up in the package's maps, then on "
        "RACELAB_MAP_PATH and RACESIM_MAP_PATH; empty: wait for map_topic",
    ),
    "unknown_is_occupied": (True, "unknown map cells block rays (the Stata map borders hallways with unknown cells)"),
    "publish_tf": (
        "particle_filter_frame",
        "what to broadcast on /tf: particle_filter_frame (map -> particle_filter_frame, the lab's), odom "
        "(map -> odom_frame, the nav2 convention, so that it composes with the odometry's odom -> base) or none",
    ),
    "transform_tolerance": (0.1, "with publish_tf odom: map -> odom is stamped this long after the scan, s"),
    "particle_decimation": (1, "publish every k-th particle on /pf/particles; 0 publishes none"),
    "set_initial_pose": (False, "initialise at initial_pose.x, .y, .yaw once the map is in"),
    "initial_pose.x": (0.0, "initial x in map_frame, m (with set_initial_pose)"),
    "initial_pose.y": (0.0, "initial y in map_frame, m (with set_initial_pose)"),
    "initial_pose.yaw": (0.0, "initial heading in map_frame, rad (with set_initial_pose)"),
    "global_localization": (
        False,
        "without an initial pose: spread the particles over the map's free space once the map is in (true) or "
        "ignore scans until /initialpose arrives (false)",
    ),
    "diagnostics_period": (
        1.0,
        "period of the filter's status on /diagnostics, s; it is also published at once when its level changes",
    ),
    "max_odometry_dt": (DEFAULT_MAX_DT, "longest interval one odometry message's twist is integrated over, s"),
    "num_threads": (
        1,
        "threads of the filter's parallel numba kernels in the scan and odometry callbacks; 0 keeps numba's "
        "default (NUMBA_NUM_THREADS, else every core), which stalls when other processes keep the cores busy",
    ),
}

# Every parameter name in the RSS lab's files, so that they load unchanged: mit-rss/localization's params.yaml
# (ROS 1), localization/params.yaml, localization/real_params.yaml and localization/test/test_params.yaml (ROS 2)
# and the <param>s of its launch files (launch/localize.launch, localize_real_env.launch and .launch.xml), and
# mit-racecar/particle_filter's config/pf_params.yaml and launch/localize.launch. An empty entry is a name this
# node declares; the others map to what the node has instead, for the info line that says it ignores the name. A
# name the node declares is always its parameter, whatever its entry here.
LAB_PARAMETERS: Mapping[str, str] = MappingProxyType(
    {
        "num_particles": "",
        "num_beams_per_particle": "",
        "scan_field_of_view": "",
        "scan_theta_discretization": "",
        "lidar_scale_to_map_scale": "",
        "deterministic": "",
        "particle_filter_frame": "",
        "scan_topic": "",
        "odom_topic": "",
        "map_topic": "",
        "range_method": "",
        "sigma_hit": "",
        "angle_step": "the node scores num_beams_per_particle beams spread evenly over scan_field_of_view",
        "odometry_topic": "use odom_topic",
        "max_particles": "use num_particles",
        "max_viz_particles": "use particle_decimation (every k-th particle on /pf/particles)",
        "theta_discretization": "use scan_theta_discretization",
        "max_range": "",
        "squash_factor": "use squash_exponent = 1 / squash_factor",
        "viz": "/pf/particles is built only while someone subscribes; particle_decimation 0 publishes none",
        "fine_timing": "no equivalent; python -m localization.ros.bench measures the node's latency",
        "publish_odom": "/pf/pose/odom is always published",
        "z_hit": "use alpha_hit",
        "z_short": "use alpha_short",
        "z_max": "use alpha_max",
        "z_rand": "use alpha_rand",
        "motion_dispersion_x": "use motion_noise_floor and motion_noise (x, y, theta)",
        "motion_dispersion_y": "use motion_noise_floor and motion_noise (x, y, theta)",
        "motion_dispersion_theta": "use motion_noise_floor and motion_noise (x, y, theta)",
        "rangelib_variant": "use range_method",
        "map_addr": "use map_yaml",
    }
)
