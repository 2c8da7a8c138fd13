"""The node's ROS parameters: declared once with defaults and descriptions, read once into frozen settings.

Every field of :class:`~localization.config.FilterConfig` is a parameter of the same name, default and
description (the lab's ``num_particles``, ``num_beams_per_particle``, ``scan_field_of_view``, ... among them),
followed by the node's own parameters in :data:`NODE_PARAMETERS`. Types follow the defaults: bool, integer,
double, string, or a double array for the tuple settings. Parameters are read-only: they are read once, when the
node starts, so ``ros2 param set`` refuses to change them instead of changing nothing.

A value of the wrong type (``lidar_offset_x: 0`` where a double is declared), an unknown parameter name (a typo
in a params file) or a value the filter rejects is a :class:`ParameterError` that names the parameter.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numba
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.exceptions import InvalidParameterTypeException
from rclpy.parameter import Parameter

from localization.config import FilterConfig

if TYPE_CHECKING:
    from rclpy.node import Node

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
    "max_odometry_dt": (0.5, "longest interval one odometry message's twist is integrated over, s"),
    "num_threads": (
        1,
        "threads of the filter's parallel numba kernels in the scan and odometry callbacks; 0 keeps numba's "
        "default (NUMBA_NUM_THREADS, else every core), which stalls when other processes keep the cores busy",
    ),
}


class ParameterError(ValueError):
    """A parameter value the node cannot use; the message names the parameter."""


@dataclass(frozen=True)
class NodeSettings:
    """Everything the node reads from its parameters.

    Attributes
    ----------
    filter : FilterConfig
        The filter's settings.
    particle_filter_frame, map_frame, odom_frame : str
        Frame ids, leading slashes removed (tf2 refuses them).
    scan_topic, odom_topic, map_topic : str
    map_yaml : str
        Empty when the map comes from ``map_topic``.
    unknown_is_occupied : bool
    publish_tf : {"particle_filter_frame", "odom", "none"}
    transform_tolerance : float
        Seconds.
    particle_decimation : int
        0 publishes no particles.
    initial_pose : tuple of 3 floats or None
        ``(x, y, yaw)`` in metres and radians when ``set_initial_pose`` is on.
    global_localization : bool
    max_odometry_dt : float
        Seconds.
    num_threads : int
        Threads of the numba kernels in the callbacks, 0 for numba's default.
    """

    filter: FilterConfig
    particle_filter_frame: str
    map_frame: str
    odom_frame: str
    scan_topic: str
    odom_topic: str
    map_topic: str
    map_yaml: str
    unknown_is_occupied: bool
    publish_tf: str
    transform_tolerance: float
    particle_decimation: int
    initial_pose: tuple | None
    global_localization: bool
    max_odometry_dt: float
    num_threads: int


def parameter_table() -> dict[str, tuple[Any, str]]:
    """``{name: (default, description)}`` of every parameter the node declares, in declaration order."""
    return {**FilterConfig.descriptions(), **NODE_PARAMETERS}


def _ros_value(default: Any) -> Any:
    """A Python default as the value rclpy declares (tuples become lists of floats)."""
    return [float(v) for v in default] if isinstance(default, tuple) else default


def expected_type(default: Any) -> str:
    """What a parameter of this default's type must be given as, for error messages."""
    if isinstance(default, bool):
        return "true or false"
    if isinstance(default, int):
        return "an integer"
    if isinstance(default, float):
        return "a double (write 1.0, not 1)"
    if isinstance(default, str):
        return "a string"
    return f"a list of {len(default)} doubles (write [0.1, 0.0], not [0.1, 0])"


def start_up_values(node: Node) -> dict[str, Parameter[Any]]:
    """The values the node was started with: params files, ``-p`` arguments and ``parameter_overrides``.

    rclpy keeps them in ``Node._parameter_overrides`` (the same attribute from Humble to Kilted) and offers no
    public accessor; a node needs them to name unknown parameters and to report ill-typed values.
    """
    return node._parameter_overrides


def declare_read_only(node: Node, name: str, default: Any, description: str) -> Any:
    """Declare one read-only parameter with its description and return its value.

    Raises
    ------
    ParameterError
        If the start-up value has another type than ``default``, naming the parameter and the expected type.
    """
    descriptor = ParameterDescriptor(description=description, read_only=True)
    try:
        return node.declare_parameter(name, _ros_value(default), descriptor).value
    except InvalidParameterTypeException:
        given = start_up_values(node)[name].value
        raise ParameterError(f"parameter {name!r}: expected {expected_type(default)}, got {given!r}") from None


def reject_unknown_parameters(node: Node, known: Iterable[str]) -> None:
    """Raise ParameterError naming every start-up value that is not a declared parameter (a typo in a file)."""
    unknown = sorted(
        n for n in start_up_values(node) if not node.has_parameter(n) and not n.startswith("qos_overrides.")
    )
    if unknown:
        raise ParameterError(
            f"unknown parameter(s) {unknown} for node {node.get_name()!r}; its parameters are {sorted(known)}"
        )


def declare_and_read(node: Node) -> NodeSettings:
    """Declare every parameter on ``node`` and read them into :class:`NodeSettings`.

    Parameters
    ----------
    node : rclpy.node.Node

    Returns
    -------
    NodeSettings

    Raises
    ------
    ParameterError
        For an unknown parameter name, a value of the wrong type or a value out of range, naming the parameter.
    """
    table = parameter_table()
    values = {name: declare_read_only(node, name, default, text) for name, (default, text) in table.items()}
    reject_unknown_parameters(node, table)
    return _settings(values)


def _settings(values: dict[str, Any]) -> NodeSettings:
    # rclpy returns double arrays as array.array('d'); the config takes tuples.
    filter_values = {
        name: tuple(values[name]) if isinstance(default, tuple) else values[name]
        for name, (default, _) in FilterConfig.descriptions().items()
    }
    try:
        config = FilterConfig.from_mapping(filter_values, source="parameter")
    except ValueError as exc:
        raise ParameterError(str(exc)) from None
    if values["publish_tf"] not in TF_MODES:
        raise ParameterError(f"parameter 'publish_tf': expected one of {list(TF_MODES)}, got {values['publish_tf']!r}")
    if values["particle_decimation"] < 0:
        step = values["particle_decimation"]
        raise ParameterError(f"parameter 'particle_decimation': expected 0 (none) or a positive step, got {step}")
    for name in ("transform_tolerance", "max_odometry_dt"):
        if not (math.isfinite(values[name]) and values[name] >= 0):
            raise ParameterError(f"parameter {name!r}: expected a non-negative number of seconds, got {values[name]}")
    if values["max_odometry_dt"] == 0:
        raise ParameterError("parameter 'max_odometry_dt': expected a positive number of seconds, got 0.0")
    # numba.config sets its NUMBA_* attributes at import time, which mypy cannot see.
    max_threads = numba.config.NUMBA_NUM_THREADS  # type: ignore[attr-defined]
    if not 0 <= values["num_threads"] <= max_threads:
        raise ParameterError(
            f"parameter 'num_threads': expected 0 (numba's default) to {max_threads} (the "
            f"NUMBA_NUM_THREADS this process started with), got {values['num_threads']}"
        )
    initial_pose = None
    if values["set_initial_pose"]:
        initial_pose = tuple(values[f"initial_pose.{axis}"] for axis in ("x", "y", "yaw"))
        if not all(math.isfinite(v) for v in initial_pose):
            raise ParameterError(
                f"parameters 'initial_pose.x', '.y', '.yaw': expected finite numbers, got {initial_pose}"
            )
    frames = {name: values[name].lstrip("/") for name in ("particle_filter_frame", "map_frame", "odom_frame")}
    for name, frame in frames.items():
        if not frame:
            raise ParameterError(f"parameter {name!r}: expected a frame id, got {values[name]!r}")
    return NodeSettings(
        filter=config,
        **frames,
        scan_topic=values["scan_topic"],
        odom_topic=values["odom_topic"],
        map_topic=values["map_topic"],
        map_yaml=values["map_yaml"],
        unknown_is_occupied=values["unknown_is_occupied"],
        publish_tf=values["publish_tf"],
        transform_tolerance=values["transform_tolerance"],
        particle_decimation=values["particle_decimation"],
        initial_pose=initial_pose,
        global_localization=values["global_localization"],
        max_odometry_dt=values["max_odometry_dt"],
        num_threads=values["num_threads"],
    )


def parameter_overrides(values: Mapping[str, Any]) -> list[Parameter[Any]]:
    """Plain Python values as rclpy ``Parameter`` overrides of the node's declared types.

    For building the node in-process: integers given for double parameters become doubles and tuples become
    lists, so ``{"lidar_offset_x": 0, "motion_noise": (0.1, 0.1, 0.05)}`` is accepted.

    Parameters
    ----------
    values : mapping of str to value
        Parameter names (those of :func:`parameter_table`, or ``use_sim_time``) to values.

    Returns
    -------
    list of rclpy.parameter.Parameter

    Raises
    ------
    ParameterError
        For an unknown name.
    """
    table = parameter_table()
    overrides: list[Parameter[Any]] = []
    for name, value in values.items():
        if name == "use_sim_time":
            overrides.append(Parameter(name, value=bool(value)))
            continue
        if name not in table:
            raise ParameterError(f"unknown parameter {name!r}; the node's parameters are {sorted(table)}")
        default = table[name][0]
        if isinstance(default, tuple):
            value = [float(v) for v in value]
        elif isinstance(default, float) and isinstance(value, numbers.Real) and not isinstance(value, bool):
            value = float(value)
        overrides.append(Parameter(name, value=value))
    return overrides
