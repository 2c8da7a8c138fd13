"""Finding maps by name: the project's ``maps/`` folder, then the folders of ``RACESIM_MAP_PATH``.

A map given as a path (it has a folder part or ends in ``.yaml``) is used as it is. A bare name such as
``stata_basement`` is looked up as ``<folder>/<name>.yaml`` in each folder of the search path in order.
"""

from __future__ import annotations

import os
from pathlib import Path

from localization.map import OccupancyGrid

MAP_PATH_VARIABLE = "RACESIM_MAP_PATH"
PROJECT_MAPS_DIR = Path(__file__).resolve().parent.parent / "maps"
DEFAULT_MAP = "basement_loop"


class MapNotFoundError(FileNotFoundError):
    """No map of that name on the search path; the message lists the folders searched."""


def map_search_path():
    """The folders searched for a map name, in order: the project's ``maps/``, then ``$RACESIM_MAP_PATH``."""
    extra = [Path(p) for p in os.environ.get(MAP_PATH_VARIABLE, "").split(os.pathsep) if p]
    return [PROJECT_MAPS_DIR, *extra]


def find_map(name_or_path):
    """Resolve a map name or path to the path of its YAML file.

    Parameters
    ----------
    name_or_path : str or Path
        A YAML path, or a bare map name looked up on :func:`map_search_path`.

    Returns
    -------
    Path

    Raises
    ------
    MapNotFoundError
        Naming every place looked in and what to pass instead.
    """
    text = str(name_or_path)
    candidate = Path(text).expanduser()
    if candidate.suffix in (".yaml", ".yml") or os.sep in text or (os.altsep and os.altsep in text):
        if candidate.is_file():
            return candidate
        raise MapNotFoundError(f"map file {candidate} does not exist; pass the path of a map_server YAML file")
    looked_in = []
    for folder in map_search_path():
        path = folder / f"{text}.yaml"
        if path.is_file():
            return path
        looked_in.append(str(path))
    raise MapNotFoundError(
        f"no map named {text!r}: looked for " + ", ".join(looked_in) + f". Pass the path of a map YAML, or add its "
        f"folder to the {MAP_PATH_VARIABLE} environment variable (folders separated by {os.pathsep!r})."
    )


def load_map(name_or_path=DEFAULT_MAP, unknown_is_occupied=True):
    """Load a map by name or path (see :func:`find_map`); the project's own map by default."""
    return OccupancyGrid.from_yaml(find_map(name_or_path), unknown_is_occupied=unknown_is_occupied)
