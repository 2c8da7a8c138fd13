"""Tests for localization.map: finding a map by name on RACESIM_MAP_PATH, or by path."""

import os

import numpy as np
import pytest
import yaml
from PIL import Image

from localization.map import (
    MAP_PATH_VARIABLE,
    PROJECT_MAPS_DIR,
    MapNotFoundError,
    find_map,
    load_map,
    map_search_path,
)

NAME = "map_search_test_room"  # a name the project's own maps/ folder does not hold


def write_map(folder, name=NAME, gray=254):
    """Write a 2 x 1 map ``<folder>/<name>.{yaml,png}`` whose left pixel is ``gray`` and right pixel black."""
    folder.mkdir(parents=True, exist_ok=True)
    Image.fromarray(np.array([[gray, 0]], dtype=np.uint8)).save(folder / f"{name}.png")
    fields = {
        "image": f"{name}.png",
        "resolution": 0.1,
        "origin": [0.0, 0.0, 0.0],
        "negate": 0,
        "occupied_thresh": 0.65,
        "free_thresh": 0.196,
    }
    path = folder / f"{name}.yaml"
    path.write_text(yaml.safe_dump(fields))
    return path


def set_search_path(monkeypatch, *folders):
    """Point RACESIM_MAP_PATH at ``folders``, separated by os.pathsep."""
    monkeypatch.setenv(MAP_PATH_VARIABLE, os.pathsep.join(str(folder) for folder in folders))


def test_variable_name():
    """The search path variable is RACESIM_MAP_PATH, as the CI script sets it."""
    assert MAP_PATH_VARIABLE == "RACESIM_MAP_PATH"


def test_search_path_is_project_maps_then_variable(tmp_path, monkeypatch):
    """The project's maps/ comes first, then the variable's folders in order; empty entries are skipped."""
    first, second = tmp_path / "first", tmp_path / "second"
    monkeypatch.setenv(MAP_PATH_VARIABLE, os.pathsep.join([str(first), "", str(second)]))
    assert map_search_path() == [PROJECT_MAPS_DIR, first, second]
    monkeypatch.delenv(MAP_PATH_VARIABLE)
    assert map_search_path() == [PROJECT_MAPS_DIR]


def test_bare_name_found_on_search_path(tmp_path, monkeypatch):
    """A bare name is found as <folder>/<name>.yaml in a folder of RACESIM_MAP_PATH."""
    empty, second = tmp_path / "empty", tmp_path / "second"
    empty.mkdir()
    expected = write_map(second)
    set_search_path(monkeypatch, empty, second)
    assert find_map(NAME) == expected


def test_first_match_wins(tmp_path, monkeypatch):
    """With the name in two folders, the folder listed first in RACESIM_MAP_PATH wins."""
    first, second = tmp_path / "first", tmp_path / "second"
    in_first, in_second = write_map(first), write_map(second)
    set_search_path(monkeypatch, first, second)
    assert find_map(NAME) == in_first
    set_search_path(monkeypatch, second, first)
    assert find_map(NAME) == in_second


def test_explicit_path_used_as_is(tmp_path, monkeypatch):
    """A YAML path is returned as given, even when a map of the same name is on the search path."""
    on_path = write_map(tmp_path / "on_path")
    explicit = write_map(tmp_path / "elsewhere")
    set_search_path(monkeypatch, tmp_path / "on_path")
    assert find_map(str(explicit)) == explicit
    assert find_map(explicit) == explicit
    assert find_map(NAME) == on_path


def test_relative_paths_used_as_is(tmp_path, monkeypatch):
    """A relative path with a folder part, or a bare file name ending in .yaml, is taken relative to the cwd."""
    write_map(tmp_path / "sub")
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv(MAP_PATH_VARIABLE, raising=False)
    relative = os.path.join("sub", f"{NAME}.yaml")
    assert find_map(relative) == type(tmp_path)(relative)
    monkeypatch.chdir(tmp_path / "sub")
    assert find_map(f"{NAME}.yaml") == type(tmp_path)(f"{NAME}.yaml")


def test_missing_name_lists_every_folder(tmp_path, monkeypatch):
    """A name found nowhere raises MapNotFoundError naming each place looked in and RACESIM_MAP_PATH."""
    first, second = tmp_path / "first", tmp_path / "second"
    first.mkdir()
    set_search_path(monkeypatch, first, second)
    with pytest.raises(MapNotFoundError) as excinfo:
        find_map("no_such_map")
    message = str(excinfo.value)
    for folder in (PROJECT_MAPS_DIR, first, second):
        assert str(folder / "no_such_map.yaml") in message
    assert "RACESIM_MAP_PATH" in message
    assert isinstance(excinfo.value, FileNotFoundError)


def test_missing_explicit_yaml_path(tmp_path, monkeypatch):
    """An explicit .yaml path that does not exist raises MapNotFoundError naming it; the search path is not used."""
    write_map(tmp_path / "on_path")
    set_search_path(monkeypatch, tmp_path / "on_path")
    missing = tmp_path / "absent" / f"{NAME}.yaml"
    with pytest.raises(MapNotFoundError) as excinfo:
        find_map(missing)
    assert str(missing) in str(excinfo.value)


def test_load_map_by_name(tmp_path, monkeypatch):
    """load_map finds the YAML by name and loads it, honouring unknown_is_occupied."""
    path = write_map(tmp_path / "maps", gray=205)  # left pixel unknown, right pixel black
    set_search_path(monkeypatch, tmp_path / "maps")
    grid = load_map(NAME)
    assert grid.name == str(path)
    assert (grid.width, grid.height, grid.resolution) == (2, 1, 0.1)
    np.testing.assert_array_equal(grid.occupancy_values(), [[-1, 100]])
    np.testing.assert_array_equal(grid.free, [[False, False]])
    np.testing.assert_array_equal(load_map(NAME, unknown_is_occupied=False).free, [[True, False]])
