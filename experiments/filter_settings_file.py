"""Filter settings from a file, for a replay: a scenario's ``[filter]``, a flat TOML table, or the node's params YAML.

- A TOML file with a ``[filter]`` table (a scenario file) gives that table; a TOML file without one is read as a
  flat table of filter settings.
- A YAML file is a ROS 2 params file (``particle_filter: ros__parameters: ...``, or under ``/**``, or another
  node's name): its filter settings are taken, and of the node's own parameters those a replay also has
  (``scan_topic``, ``odom_topic``, ``max_odometry_dt``). Nested tables are flattened with dots, as ROS does. The
  node's other parameters (frames, TF) and the lab's names this project does not use are listed in a note, since
  the node, not the replay, is where they matter; any other key is an error, as it is for the node.

The file is UTF-8 text (a byte order mark is dropped), named ``*.yaml`` or ``*.yml`` in any case for YAML, read
with YAML 1.2's floats as ROS reads it (:func:`localization.yaml_file.load_yaml`: ``5e-2`` is a number). An
integer-valued float where a setting is an integer (the lab's ``scan_theta_discretization: 500.0``) is taken as the
integer. Every other check is the filter config's own, and for the node's parameters a replay's
(:class:`~experiments.bags.ReplayOptions`): a bad value is an error naming the file and the setting.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from experiments.bags import ReplayOptions
from experiments.tables import ScenarioError, flatten, read_text, read_toml
from localization.config import FilterConfig
from localization.node_parameters import LAB_PARAMETERS, NODE_PARAMETERS
from localization.yaml_file import load_yaml

REPLAY_NODE_KEYS = ("scan_topic", "odom_topic", "max_odometry_dt")
"""Node parameters a replay has too: the topics it reads and the longest odometry gap it integrates."""


@dataclass(frozen=True)
class FilterSettingsFile:
    """What a settings file says.

    Attributes
    ----------
    filter : dict
        Filter settings by their flat names (:meth:`FilterConfig.from_mapping`), values as the file gives them.
    node : dict
        Of :data:`REPLAY_NODE_KEYS`, those the file sets.
    notes : list of str
        Lines for the user: keys read but not used by a replay.
    """

    filter: dict = field(default_factory=dict)
    node: dict = field(default_factory=dict)
    notes: list = field(default_factory=list)


def read_filter_settings(path: str | Path) -> FilterSettingsFile:
    """Read a settings file (see the module docstring).

    Raises
    ------
    ScenarioError
        For a missing or unreadable file, a file that holds no settings table, or a setting or node parameter
        with a bad value, naming the file and the key.
    """
    path = Path(path)
    if path.suffix.lower() in (".yaml", ".yml"):
        return _from_params_yaml(path)
    table = read_toml(path)
    section = table.get("filter", table)
    if not isinstance(section, dict):
        raise ScenarioError(f"{path}: filter: expected a table of filter settings, got {section!r}")
    return FilterSettingsFile(filter=_checked(path, section))


def _from_params_yaml(path: Path) -> FilterSettingsFile:
    text = read_text(path, "YAML")
    try:
        document = load_yaml(text)
    except yaml.YAMLError as exc:
        raise ScenarioError(f"{path}: not valid YAML: {exc}") from None
    sections = (
        {
            node: body["ros__parameters"]
            for node, body in (document or {}).items()
            if isinstance(body, dict) and isinstance(body.get("ros__parameters"), dict)
        }
        if isinstance(document, dict)
        else {}
    )
    if not sections:
        raise ScenarioError(f"{path}: expected a ROS 2 params file (<node name>: ros__parameters: ...)")
    values: dict[str, Any] = {}
    for parameters in sections.values():
        values.update(flatten(parameters))
    known = FilterConfig.setting_fields()
    filter_values = {name: value for name, value in values.items() if name in known}
    node = {name: values[name] for name in REPLAY_NODE_KEYS if name in values}
    unused = sorted(set(values) - set(filter_values) - set(node))
    unknown = [name for name in unused if name not in NODE_PARAMETERS and name not in LAB_PARAMETERS]
    if unknown:
        raise ScenarioError(
            f"{path}: unknown parameter(s) {unknown}: neither filter settings, nor the node's parameters, nor the lab's"
        )
    try:
        ReplayOptions(**node)
    except ValueError as exc:
        raise ScenarioError(f"{path}: {exc}") from None
    notes = [f"{path}: not used by a replay: {unused}"] if unused else []
    return FilterSettingsFile(filter=_checked(path, filter_values), node=node, notes=notes)


def _checked(path: Path, values: dict) -> dict:
    """The values with integer-valued floats for integer settings made integers, checked by FilterConfig."""
    fields = FilterConfig.setting_fields()
    converted = {}
    for name, value in values.items():
        default = fields[name].default if name in fields else None
        integral = isinstance(default, int) and not isinstance(default, bool)
        if integral and isinstance(value, float) and value.is_integer():
            value = int(value)
        converted[name] = value
    try:
        FilterConfig.from_mapping(converted, source=str(path))
    except ValueError as exc:
        raise ScenarioError(str(exc)) from None
    return converted
