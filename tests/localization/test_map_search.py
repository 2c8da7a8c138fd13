"""Tests for localization.map_search: finding a map by name on RACELAB_MAP_PATH and RACESIM_MAP_PATH, or by path."""

import os
from pathlib import Path

import numpy as np
import pytest
import yaml
from PIL import Image

from localization.map import load_map
from localization.map_search import (
    DEFAULT_MAP,
    MAP_PATH_VARIABLES,
    PROJECT_MAPS_DIR,
    MapNotFoundError,
    find_map,
    map_search_path,
)

NAME = "map_search_test_room"  # a name the package's own maps folder does not hold


@pytest.fixture(autouse=True)
def no_search_path(monkeypatch):
    """Each test starts with neither variable set (CI sets RACELAB_MAP_PATH to the shared maps)."""
    for variable in MAP_PATH_VARIABLES:
        monkeypatch.delenv(variable, raising=False)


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


def set_search_path(monkeypatch, *folders, variable="RACELAB_MAP_PATH"):
    """Point ``variable`` at ``folders``, separated by os.pathsep."""
    monkeypatch.setenv(variable, os.pathsep.join(str(folder) for folder in folders))


def test_variable_names_in_search_order():
    """RACELAB_MAP_PATH, as the CI script sets it, then RACESIM_MAP_PATH, the variable's former name."""
    assert MAP_PATH_VARIABLES == ("RACELAB_MAP_PATH", "RACESIM_MAP_PATH")


def test_search_path_is_package_maps_then_each_variable(tmp_path, monkeypatch):
    """The package's maps come first, then RACELAB_MAP_PATH's folders in order, then RACESIM_MAP_PATH's; empty
    entries are skipped."""
    first, second, legacy = tmp_path / "first", tmp_path / "second", tmp_path / "legacy"
    assert map_search_path() == [PROJECT_MAPS_DIR]
    monkeypatch.setenv("RACELAB_MAP_PATH", os.pathsep.join([str(first), "", str(second)]))
    assert map_search_path() == [PROJECT_MAPS_DIR, first, second]
    monkeypatch.setenv("RACESIM_MAP_PATH", str(legacy))
    assert map_search_path() == [PROJECT_MAPS_DIR, first, second, legacy]
    monkeypatch.delenv("RACELAB_MAP_PATH")
    assert map_search_path() == [PROJECT_MAPS_DIR, legacy]


def test_the_package_ships_the_default_map_inside_the_package():
    """``basement_loop`` lies in localization/maps/, next to the code, so an installed package has it too."""
    assert PROJECT_MAPS_DIR == Path(__file__).resolve().parents[2] / "localization" / "maps"
    assert find_map(DEFAULT_MAP) == PROJECT_MAPS_DIR / "basement_loop.yaml"
    grid = load_map()
    assert (grid.width, grid.height, grid.resolution) == (1250, 860, 0.05)
    np.testing.assert_allclose(grid.origin, [-28.5, -3.5, 0.0])


@pytest.mark.parametrize("variable", MAP_PATH_VARIABLES)
def test_bare_name_found_on_either_variable(tmp_path, monkeypatch, variable):
    """A bare name is found as <folder>/<name>.yaml in a folder of RACELAB_MAP_PATH, or of RACESIM_MAP_PATH."""
    empty, second = tmp_path / "empty", tmp_path / "second"
    empty.mkdir()
    expected = write_map(second)
    set_search_path(monkeypatch, empty, second, variable=variable)
    assert find_map(NAME) == expected


def test_first_match_wins(tmp_path, monkeypatch):
    """With the name in two folders, the folder listed first in RACELAB_MAP_PATH wins."""
    first, second = tmp_path / "first", tmp_path / "second"
    in_first, in_second = write_map(first), write_map(second)
    set_search_path(monkeypatch, first, second)
    assert find_map(NAME) == in_first
    set_search_path(monkeypatch, second, first)
    assert find_map(NAME) == in_second


def test_racelab_map_path_wins_over_racesim_map_path(tmp_path, monkeypatch):
    """With the name under both variables, RACELAB_MAP_PATH's folder wins; without it, RACESIM_MAP_PATH's is used."""
    new, old = tmp_path / "new", tmp_path / "old"
    in_new, in_old = write_map(new, gray=254), write_map(old, gray=0)
    set_search_path(monkeypatch, old, variable="RACESIM_MAP_PATH")
    set_search_path(monkeypatch, new, variable="RACELAB_MAP_PATH")
    assert find_map(NAME) == in_new
    np.testing.assert_array_equal(load_map(NAME).free, [[True, False]])
    monkeypatch.delenv("RACELAB_MAP_PATH")
    assert find_map(NAME) == in_old
    np.testing.assert_array_equal(load_map(NAME).free, [[False, False]])


def test_the_package_maps_win_over_both_variables(tmp_path, monkeypatch):
    """A map of the default map's name on the search path does not shadow the package's own."""
    write_map(tmp_path / "shadow", name=DEFAULT_MAP)
    set_search_path(monkeypatch, tmp_path / "shadow")
    set_search_path(monkeypatch, tmp_path / "shadow", variable="RACESIM_MAP_PATH")
    assert find_map(DEFAULT_MAP) == PROJECT_MAPS_DIR / "basement_loop.yaml"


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
    relative = os.path.join("sub", f"{NAME}.yaml")
    assert find_map(relative) == type(tmp_path)(relative)
    monkeypatch.chdir(tmp_path / "sub")
    assert find_map(f"{NAME}.yaml") == type(tmp_path)(f"{NAME}.yaml")


def test_missing_name_lists_every_folder(tmp_path, monkeypatch):
    """A name found nowhere raises MapNotFoundError naming each place looked in, in order, and the variable to set."""
    first, second, legacy = tmp_path / "first", tmp_path / "second", tmp_path / "legacy"
    first.mkdir()
    set_search_path(monkeypatch, first, second)
    set_search_path(monkeypatch, legacy, variable="RACESIM_MAP_PATH")
    with pytest.raises(MapNotFoundError) as excinfo:
        find_map("no_such_map")
    message = str(excinfo.value)
    places = [message.index(str(folder / "no_such_map.yaml")) for folder in (PROJECT_MAPS_DIR, first, second, legacy)]
    assert places == sorted(places)
    assert "add its folder to the RACELAB_MAP_PATH environment variable" in message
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
