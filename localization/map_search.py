"""Finding a map by name: the map search path.

A map given as a path (it has a folder part or ends in ``.yaml``) is used as it is. A bare name such as
``stata_basement`` is looked up as ``<folder>/<name>.yaml`` in each folder of the search path, in order:

1. the maps the package ships, ``localization/maps/`` (:data:`PROJECT_MAPS_DIR`; installed with the package);
2. each folder of ``$RACELAB_MAP_PATH``;
3. each folder of ``$RACESIM_MAP_PATH``, the variable's former name, still read.

Folders in a variable are separated by ``os.pathsep`` (``:`` on Linux); empty entries are skipped.
"""

from __future__ import annotations

import os
from pathlib import Path

MAP_PATH_VARIABLES = ("RACELAB_MAP_PATH", "RACESIM_MAP_PATH")
"""The environment variables of the search path, in the order their folders are searched."""

PROJECT_MAPS_DIR = Path(__file__).resolve().parent / "maps"
"""The maps the package ships (package data, so it exists in an installed package as in a checkout)."""

DEFAULT_MAP = "basement_loop"
"""The project's own map, drawn by ``localization/maps/draw_basement_loop.py``."""


class MapNotFoundError(FileNotFoundError):
    """No map of that name on the search path; the message lists the places looked in."""


def map_search_path() -> list[Path]:
    """The folders searched for a map name, in order.

    Returns
    -------
    list of Path
        :data:`PROJECT_MAPS_DIR`, then the folders of each variable of :data:`MAP_PATH_VARIABLES` in turn.
    """
    extra = [Path(p) for name in MAP_PATH_VARIABLES for p in os.environ.get(name, "").split(os.pathsep) if p]
    return [PROJECT_MAPS_DIR, *extra]


def find_map(name_or_path: str | Path) -> Path:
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
        f"folder to the {MAP_PATH_VARIABLES[0]} environment variable (folders separated by {os.pathsep!r})."
    )
