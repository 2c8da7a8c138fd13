"""The bridge's ROS parameters: declared with defaults and descriptions, read once into frozen settings.

``scenario`` (required) and ``map`` are read first, so that ``seed`` can default to the loaded scenario's own seed.
Types follow the defaults, as in the particle_filter node (``rate:=2`` is taken as 2.0). An unknown name, a
value of the wrong type, a negative ``rate``, an empty frame id or a scenario that cannot be loaded is a
:class:`~localization.ros.parameters.ParameterError` that names the parameter.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

from rclpy.parameter import Parameter

from experiments.scenario import load_scenario
from experiments.tables import ScenarioError
from localization.ros.parameters import ParameterError, declare_read_only, reject_unknown_parameters

SCENARIO_PARAMETERS = {
    "scenario": ("", "scenario TOML file to run (required), e.g. scenarios/default.toml"),
    "map": ("", "map name or map_server YAML path replacing the scenario's map; empty: the scenario's"),
}
SEED_DESCRIPTION = "run seed: the simulator's noise streams are the first of experiments.drive.seed_streams(seed)"
SEED_PARAMETER = "seed"
BRIDGE_PARAMETERS = {
    "rate": (1.0, "simulated seconds per wall second; 1.0 is real time, 0.0 as fast as the executor allows"),
    "publish_truth": (True, "publish the true pose of base_frame in map_frame on /ground_truth"),
    "wait_for_filter": (
        True,
        "hold the simulation at 0 s until some node subscribes to /scan and /initialpose (the particle_filter node "
        "does at start-up)",
    ),
    "map_frame": ("map", "frame of /map, /ground_truth and /initialpose"),
    "odom_frame": ("odom", "frame of /odom's dead-reckoned pose; parent of base_frame on /tf"),
    "base_frame": ("base_link", "the car's frame: child frame of /odom and /ground_truth"),
    "laser_frame": ("laser", "frame of /scan, base_frame -> laser_frame on /tf_static"),
}
FRAME_PARAMETERS = ("map_frame", "odom_frame", "base_frame", "laser_frame")


@dataclass(frozen=True)
class BridgeSettings:
    """Everything the bridge reads from its parameters.

    Attributes
    ----------
    scenario : experiments.scenario.Scenario
        The loaded scenario, with the ``map`` override applied.
    seed : int
        The run seed.
    rate : float
        Simulated seconds per wall second; 0 for as fast as possible.
    publish_truth, wait_for_filter : bool
    map_frame, odom_frame, base_frame, laser_frame : str
        Frame ids, leading slashes removed.
    """

    scenario: object
    seed: int
    rate: float
    publish_truth: bool
    wait_for_filter: bool
    map_frame: str
    odom_frame: str
    base_frame: str
    laser_frame: str


def parameter_names():
    """Every parameter the bridge declares, in declaration order."""
    return [*SCENARIO_PARAMETERS, SEED_PARAMETER, *BRIDGE_PARAMETERS]


def declare_and_read(node):
    """Declare every parameter on ``node``, load the scenario and return the settings.

    Parameters
    ----------
    node : rclpy.node.Node

    Returns
    -------
    BridgeSettings

    Raises
    ------
    ParameterError
        Naming the parameter: unknown, ill-typed, out of range, or a scenario that cannot be loaded.
    """
    values = {
        name: declare_read_only(node, name, default, text) for name, (default, text) in SCENARIO_PARAMETERS.items()
    }
    if not values["scenario"]:
        raise ParameterError("parameter 'scenario': required, e.g. -p scenario:=scenarios/default.toml")
    try:
        scenario = load_scenario(values["scenario"], map_override=values["map"] or None)
    except ScenarioError as exc:
        raise ParameterError(f"parameter 'scenario': {exc}") from None
    seed = declare_read_only(node, SEED_PARAMETER, int(scenario.seed), SEED_DESCRIPTION)
    values.update(
        {name: declare_read_only(node, name, default, text) for name, (default, text) in BRIDGE_PARAMETERS.items()}
    )
    reject_unknown_parameters(node, parameter_names())
    if seed < 0:
        raise ParameterError(f"parameter 'seed': expected a non-negative integer, got {seed}")
    rate = values["rate"]
    if not (math.isfinite(rate) and rate >= 0.0):
        raise ParameterError(f"parameter 'rate': expected 0.0 (as fast as possible) or a positive number, got {rate}")
    frames = {name: values[name].lstrip("/") for name in FRAME_PARAMETERS}
    for name, frame in frames.items():
        if not frame:
            raise ParameterError(f"parameter {name!r}: expected a frame id, got {values[name]!r}")
    return BridgeSettings(
        scenario=scenario,
        seed=seed,
        rate=rate,
        publish_truth=values["publish_truth"],
        wait_for_filter=values["wait_for_filter"],
        **frames,
    )


def parameter_overrides(values):
    """Plain Python values as rclpy ``Parameter`` overrides (integers given for doubles become doubles).

    Parameters
    ----------
    values : mapping of str to value
        Names of :func:`parameter_names`, or ``use_sim_time``; a path is accepted for ``scenario`` and ``map``.

    Returns
    -------
    list of rclpy.parameter.Parameter

    Raises
    ------
    ParameterError
        For an unknown name.
    """
    overrides = []
    for name, value in values.items():
        if name not in parameter_names() and name != "use_sim_time":
            raise ParameterError(f"unknown parameter {name!r}; the bridge's parameters are {sorted(parameter_names())}")
        default = BRIDGE_PARAMETERS.get(name, (None,))[0]
        if isinstance(default, float) and isinstance(value, numbers.Real) and not isinstance(value, bool):
            value = float(value)
        elif name in SCENARIO_PARAMETERS:
            value = str(value)
        overrides.append(Parameter(name, value=value))
    return overrides
