"""YAML as ROS reads it: YAML 1.1 (PyYAML's safe loader) with the floats YAML 1.2 adds.

PyYAML reads ``5e-2`` or ``1e-9`` as strings, since a YAML 1.1 float needs a dot and a signed exponent; ROS's
parsers (yaml-cpp, rcl) read them as numbers, so a map YAML or a params file written for ROS means the same here.
"""

from __future__ import annotations

import re
from typing import IO, Any

import yaml


class _YamlLoader(yaml.SafeLoader):
    """PyYAML's safe loader, with the floats YAML 1.2 adds to YAML 1.1's (:func:`load_yaml`)."""


# A YAML 1.1 float has a dot, a sign in its exponent and none before a leading dot; YAML 1.2's, which ROS's
# parsers (yaml-cpp, rcl) read, need none of these: 1e-9, 5e-2, 1E3, 1.0e5, -.5. Only those forms are added, after
# YAML 1.1's resolvers, so whatever YAML 1.1 reads as an int or another type stays so.
_YamlLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:(?:\.[0-9]+|[0-9]+(?:\.[0-9]*)?)[eE][-+]?[0-9]+|\.[0-9]+)$"),
    list("-+.0123456789"),
)


def load_yaml(stream: str | IO[str]) -> Any:
    """Parse one YAML document as :func:`yaml.safe_load` does, but with YAML 1.2's floats, as ROS reads them.

    Parameters
    ----------
    stream : str or text file

    Returns
    -------
    object
        ``1e-9``, ``5e-2``, ``1E3`` or ``-.5`` is a float, where YAML 1.1 (:func:`yaml.safe_load`) gives a string;
        everything else is what :func:`yaml.safe_load` gives (``1.2.3``, ``1e`` and ``inf`` are strings).

    Raises
    ------
    yaml.YAMLError
        For text that is not YAML.
    """
    return yaml.load(stream, Loader=_YamlLoader)
