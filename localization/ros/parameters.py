"""The node's ROS parameters: declared once with defaults and descriptions, read once into frozen settings.

Every field of :class:`~localization.config.FilterConfig` is a parameter of the same name, default and
description (the lab's ``num_particles``, ``num_beams_per_particle``, ``scan_field_of_view``, ... among them),
followed by the node's own parameters in :data:`NODE_PARAMETERS`. Types follow the defaults: bool, integer,
double, string, or a double array for the tuple settings. Parameters are read-only: they are read once, when the
node starts, so ``ros2 param set`` refuses to change them instead of changing nothing.

A number is converted where nothing is lost, so that the lab's files load unchanged: an integer-valued double
for an integer (its ``scan_theta_discretization: 500.0``), an integer for a double (``lidar_offset_x: 0``) and
integers for a double array. Any other value of the wrong type (``500.5`` for an integer, a string for a
number), an unknown parameter name (a typo in a params file) or a value the filter rejects is a
:class:`ParameterError` that names the parameter. A name of the lab's that the node does not use
(:data:`LAB_PARAMETERS`) is not an error: the node says in one info line that it ignores it, and what it has
instead.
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
from localization.node_parameters import LAB_PARAMETERS, NODE_PARAMETERS, TF_MODES

if TYPE_CHECKING:
    from rclpy.node import Node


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
    diagnostics_period : float
        Seconds between two statuses on /diagnostics.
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
    diagnostics_period: float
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
        return "a number"
    if isinstance(default, str):
        return "a string"
    return f"a list of {len(default)} numbers"


def start_up_values(node: Node) -> dict[str, Parameter[Any]]:
    """The values the node was started with: params files, ``-p`` arguments and ``parameter_overrides``.

    rclpy keeps them in ``Node._parameter_overrides`` (the same attribute from Humble to Kilted) and offers no
    public accessor; a node needs them to name unknown parameters and to report ill-typed values.
    """
    return node._parameter_overrides


def _lossless_conversion(default: Any, value: Any) -> Any:
    """``value`` as the type of ``default`` where nothing is lost, else None.

    An integer-valued double becomes an integer (500.0 for 500), an integer a double (0 for 0.0), a list of
    integers a list of doubles. Booleans are never numbers here.
    """
    if isinstance(default, bool) or isinstance(value, bool):
        return None
    if isinstance(default, int) and isinstance(value, float) and value.is_integer() and abs(value) < 2**63:
        return int(value)
    if isinstance(default, float) and isinstance(value, int):
        return float(value)
    integers = isinstance(value, (list, tuple)) and all(isinstance(v, int) and not isinstance(v, bool) for v in value)
    if isinstance(default, tuple) and value and integers:
        return [float(v) for v in value]
    return None


def declare_read_only(node: Node, name: str, default: Any, description: str) -> Any:
    """Declare one read-only parameter with its description and return its value.

    A start-up value of another numeric type than ``default`` is converted where nothing is lost (500.0 for an
    integer, 0 for a double, integers for a double array), and declared in place of the start-up value.

    Raises
    ------
    ParameterError
        If the start-up value has another type than ``default`` and cannot be converted, naming the parameter and
        the expected type.
    """
    descriptor = ParameterDescriptor(description=description, read_only=True)
    given = start_up_values(node).get(name)
    converted = None if given is None else _lossless_conversion(default, given.value)
    try:
        if converted is not None:
            return node.declare_parameter(name, converted, descriptor, ignore_override=True).value
        return node.declare_parameter(name, _ros_value(default), descriptor).value
    except InvalidParameterTypeException:
        given = start_up_values(node)[name].value
        raise ParameterError(f"parameter {name!r}: expected {expected_type(default)}, got {given!r}") from None


def ignore_lab_parameters(node: Node) -> None:
    """Log one info line for each start-up value of :data:`LAB_PARAMETERS` that ``node`` does not declare."""
    for name in sorted(n for n in start_up_values(node) if n in LAB_PARAMETERS and not node.has_parameter(n)):
        node.get_logger().info(f"ignoring the RSS lab's parameter {name!r}: {LAB_PARAMETERS[name]}")


def reject_unknown_parameters(node: Node, known: Iterable[str], ignored: Iterable[str] = ()) -> None:
    """Raise ParameterError naming every start-up value that is neither a declared parameter nor one of
    ``ignored`` (a typo in a file)."""
    skip = set(ignored)
    unknown = sorted(
        n
        for n in start_up_values(node)
        if not node.has_parameter(n) and n not in skip and not n.startswith("qos_overrides.")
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
        A name of :data:`LAB_PARAMETERS` the node does not declare is logged and ignored instead.
    """
    table = parameter_table()
    values = {name: declare_read_only(node, name, default, text) for name, (default, text) in table.items()}
    ignore_lab_parameters(node)
    reject_unknown_parameters(node, table, ignored=LAB_PARAMETERS)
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
    for name in ("transform_tolerance", "max_odometry_dt", "diagnostics_period"):
        if not (math.isfinite(values[name]) and values[name] >= 0):
            raise ParameterError(f"parameter {name!r}: expected a non-negative number of seconds, got {values[name]}")
    for name in ("max_odometry_dt", "diagnostics_period"):
        if values[name] == 0:
            raise ParameterError(f"parameter {name!r}: expected a positive number of seconds, got 0.0")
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
        diagnostics_period=values["diagnostics_period"],
        num_threads=values["num_threads"],
    )


def parameter_overrides(values: Mapping[str, Any]) -> list[Parameter[Any]]:
    """Plain Python values as rclpy ``Parameter`` overrides of the node's declared types.

    For building the node in-process: integers given for double parameters become doubles and tuples become
    lists, so ``{"lidar_offset_x": 0, "motion_noise": (0.1, 0.1, 0.05)}`` is accepted.

    Parameters
    ----------
    values : mapping of str to value
        Parameter names (those of :func:`parameter_table`, or ``use_sim_time``) to values; names of
        :data:`LAB_PARAMETERS` the node does not declare are passed on as they are.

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
            if name not in LAB_PARAMETERS:
                raise ParameterError(f"unknown parameter {name!r}; the node's parameters are {sorted(table)}")
            overrides.append(Parameter(name, value=value))  # logged and ignored, as from a params file
            continue
        default = table[name][0]
        if isinstance(default, tuple):
            value = [float(v) for v in value]
        elif isinstance(default, float) and isinstance(value, numbers.Real) and not isinstance(value, bool):
            value = float(value)
        overrides.append(Parameter(name, value=value))
    return overrides
