"""The ``[world]`` section: a world that differs from the filter's map, read strictly, built once per process."""

from __future__ import annotations

import math

import numpy as np
import pytest

from experiments.drive import ScenarioDrive, load_world_map
from experiments.scenario import scenario_from_table
from experiments.tables import ScenarioError
from localization.map_search import find_map
from racesim.world import Rectangle
from racesim.world_edits import RegionEdit, WallShift

BASE = {
    "map": "basement_loop",
    "duration_s": 0.1,
    "start": {"x": 0.0, "y": 0.0},
    "lidar": {"sigma_hit_m": 0.0, "p_short": 0.0, "p_dropout": 0.0, "p_random": 0.0},
    "driver": {"kind": "pure_pursuit", "loop": False, "waypoints": [[0, 0], [25, 0]]},
}
BOX = {"kind": "fill", "x": 3.0, "y": 0.0, "length_m": 0.5, "width_m": 0.5}


def scenario(world=None):
    return scenario_from_table({**BASE, **({} if world is None else {"world": world})}, "w.toml")


def test_the_world_is_the_filters_map_unless_told_otherwise():
    plain = scenario()
    assert plain.world.map_path == plain.map_path == find_map("basement_loop").resolve()
    assert plain.world.edits == ()
    assert plain.table["world"] == {"map": str(plain.map_path), "edits": []}
    drive = ScenarioDrive(plain, sim_seed=0)
    assert drive.world_grid is drive.grid  # one map, loaded once
    drive.close()


def test_edits_read_with_their_defaults_into_the_resolved_table():
    shift = {"kind": "shift_walls", "fraction": 0.1, "shift_m": 0.3}
    edited = scenario({"edits": [BOX, {**BOX, "kind": "clear", "theta_deg": 90.0}, shift]})
    assert edited.world.edits == (
        RegionEdit("fill", Rectangle(3.0, 0.0, 0.5, 0.5)),
        RegionEdit("clear", Rectangle(3.0, 0.0, 0.5, 0.5, math.pi / 2)),
        WallShift(0.1, 0.3, seed=0, piece=1.0),
    )
    assert edited.table["world"]["edits"][2] == {**shift, "seed": 0, "piece_m": 1.0}
    assert edited.table["world"]["edits"][0]["theta_deg"] == 0.0
    assert scenario_from_table(edited.table, "resolved") == edited


@pytest.mark.parametrize(
    ("world", "message"),
    [
        ({"maps": "x"}, r"unknown key\(s\) \['maps'\] in world"),
        ({"map": "no_such_map"}, r"world.map: no map named 'no_such_map'"),
        ({"map": "nowhere/absent.yaml"}, r"world.map: no map file"),
        ({"edits": [{**BOX, "kind": "paint"}]}, r"world.edits\[0\].kind: expected one of \['fill', 'clear', 'shift"),
        ({"edits": [{**BOX, "width_m": -1.0}]}, r"world.edits\[0\].width_m: expected a positive number"),
        ({"edits": [{**BOX, "colour": "red"}]}, r"unknown key\(s\) \['colour'\] in world.edits\[0\]"),
        ({"edits": [{"kind": "shift_walls", "fraction": 1.5, "shift_m": 0.3}]}, r"fraction: expected a share"),
        ({"edits": [{"kind": "shift_walls", "fraction": 0.1, "shift_m": 0.0}]}, r"shift_m: expected a non-zero"),
        ({"edits": [{"kind": "shift_walls", "fraction": 0.1}]}, r"world.edits\[0\].shift_m: required key is missing"),
        ({"edits": [{"kind": "shift_walls", "fraction": 0.1, "shift_m": 0.3, "seed": -1}]}, r"seed: expected an int"),
    ],
)
def test_bad_worlds_name_the_file_and_the_key(world, message):
    with pytest.raises(ScenarioError, match=message) as error:
        scenario(world)
    assert str(error.value).startswith("w.toml: ")


def test_the_simulator_lives_in_the_edited_world_and_the_filter_keeps_its_map():
    drive = ScenarioDrive(scenario({"edits": [BOX]}), sim_seed=0)
    assert drive.grid is load_world_map(drive.scenario.map_path)[0]  # what the runner builds the filter on
    assert drive.grid.is_free([3.0, 0.0]) and not drive.world_grid.is_free([3.0, 0.0])
    assert drive.sim.grid is drive.world_grid
    scan = drive.sim.scan()  # at rest at the start
    drive.close()
    # The box's cells have their centres in [2.75, 3.25]: its face at x = 2.75 m, seen half a cell deeper, from the
    # laser 0.275 m ahead of base_link.
    assert scan.ranges[540] == pytest.approx(2.75 + 0.025 - 0.275, abs=1e-5)


def test_an_edited_world_is_built_once_per_process():
    edits = (RegionEdit("fill", Rectangle(3.0, 0.0, 0.5, 0.5)),)
    path = str(find_map("basement_loop").resolve())
    first, segments = load_world_map(path, edits)
    again, same_segments = load_world_map(path, (RegionEdit("fill", Rectangle(3.0, 0.0, 0.5, 0.5)),))
    assert first is again and segments is same_segments
    plain = load_world_map(path)[0]
    assert plain is not first and int((first.blocked & ~plain.blocked).sum()) == 100  # 10 x 10 cells of 5 cm
    assert np.array_equal(first.blocked | plain.blocked, first.blocked)
