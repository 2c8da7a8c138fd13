"""Property tests of the sweep loader: a sweep file loads, or fails with a ScenarioError naming the file and the field.

Three kinds of input: valid sweeps (which must load into the right runs), valid sweeps with exactly one defect
(which must fail naming that field), and junk tables (which must load or fail with a ScenarioError, never anything
else).
"""

from __future__ import annotations

import math
import string

import pytest
import tomli_w
from hypothesis import given, note, settings
from hypothesis import strategies as st

from experiments.sweep import MAX_RUN_NAME, load_sweep
from experiments.tables import ScenarioError

VALID_VALUES = {
    "driver.speed_mps": st.floats(0.5, 4.0),
    "filter.num_particles": st.integers(10, 300),
    "filter.motion_noise.0": st.floats(0.0, 1.0),
    "duration_s": st.floats(0.1, 5.0),
    "seed": st.integers(0, 2**63 - 1),
    "description": st.text(string.ascii_letters + " äß€", max_size=12),
    "start.theta_deg": st.floats(-180.0, 180.0),
}
"""Grid and set keys of the base scenario, with values its loader takes (descriptions without ``/``, ``_`` or ``"``:
no two of them share a run folder name)."""
WRONG_TYPE = {key: "many" for key in VALID_VALUES} | {"description": 5}
"""A value of the wrong type for each key."""

SETTINGS = settings(max_examples=150, deadline=None)


@pytest.fixture(scope="module")
def folder(tmp_path_factory, scenario_file):
    """``sweeps/`` with the base scenario ``sweeps/base.toml``; each example writes ``sweeps/sweep.toml``."""
    folder = tmp_path_factory.mktemp("properties") / "sweeps"
    folder.mkdir()
    scenario_file(folder, "base", 1.0, "")
    return folder


def _write(folder, table):
    path = folder / "sweep.toml"
    path.write_text(tomli_w.dumps(table))
    note(path.read_text())
    return path


def _seeds(table):
    seeds = table.get("seeds", 1)
    return seeds if isinstance(seeds, list) else list(range(seeds))


def _get(table, dotted):
    node = table
    for part in dotted.split("."):
        node = node[int(part)] if isinstance(node, list) else node[part]
    return node


def _check_runs(sweep, grid, seeds):
    """The runs of a loaded sweep: one per grid point and seed, the values applied, folder names that a file system
    takes, distinct."""
    assert len(sweep.runs) == math.prod(len(values) for values in grid.values()) * len(seeds)
    assert [run.seed for run in sweep.runs[: len(seeds)]] == seeds
    names = [run.name for run in sweep.runs]
    assert len(set(names)) == len(names)
    assert all(len(name.encode()) <= MAX_RUN_NAME and "/" not in name and "\0" not in name for name in names)
    for run in sweep.runs:
        assert run.values.keys() == grid.keys()
        for key, value in run.values.items():
            assert value in grid[key]
            overlapping = any(other.startswith(f"{key}.") or key.startswith(f"{other}.") for other in grid)
            if not overlapping:  # where two keys set the same part, which wins depends on their order
                assert _get(run.table, key) == value


@st.composite
def valid_sweeps(draw):
    """A valid sweep table: the base, maybe a name, seeds, set values, and a grid of distinct values."""
    table = {"base": draw(st.sampled_from(["base.toml", "./base.toml", "../sweeps/base.toml"]))}
    if draw(st.booleans()):
        table["name"] = draw(st.text(string.ascii_letters + string.digits + "_-", min_size=1, max_size=20))
    seeds = st.integers(1, 3) | st.lists(st.integers(0, 2**63 - 1), min_size=1, max_size=3, unique=True)
    if draw(st.booleans()):
        table["seeds"] = draw(seeds)
    keys = sorted(VALID_VALUES)
    fixed = draw(st.lists(st.sampled_from(keys), max_size=2, unique=True))
    if fixed:
        table["set"] = {key: draw(VALID_VALUES[key]) for key in fixed}
    grid = draw(st.lists(st.sampled_from(keys), max_size=3, unique=True))
    if grid or draw(st.booleans()):
        table["grid"] = {key: draw(st.lists(VALID_VALUES[key], min_size=1, max_size=3, unique=True)) for key in grid}
    return table


@SETTINGS
@given(table=valid_sweeps())
def test_a_valid_sweep_loads_into_its_runs(folder, table):
    sweep = load_sweep(_write(folder, table))
    assert sweep.name == table.get("name", "sweep")
    _check_runs(sweep, table.get("grid", {}), _seeds(table))


def _grid_key(draw, table):
    """A key of the sweep's grid (adding one if it has none)."""
    grid = table.setdefault("grid", {})
    if not grid:
        key = draw(st.sampled_from(sorted(VALID_VALUES)))
        grid[key] = [draw(VALID_VALUES[key])]
    return draw(st.sampled_from(sorted(grid)))


def _no_base(draw, table, folder):
    del table["base"]
    return ["base: required key is missing"]


def _missing_base(draw, table, folder):
    table["base"] = draw(st.sampled_from(["missing.toml", "../missing.toml", "", "."]))
    looked_for = (folder / table["base"]).resolve()
    return ["base: expected a scenario file", str(looked_for)]


def _base_not_a_string(draw, table, folder):
    table["base"] = draw(st.sampled_from([1, True, ["base.toml"], {"path": "base.toml"}, 1.5]))
    return ["base: expected a string"]


def _bad_name(draw, table, folder):
    table["name"] = draw(st.sampled_from([3, False, ["a"], "", ".", "..", "a/b", "a\\b", "a\0b", "../up"]))
    return ["name: expected a"]


def _bad_seeds(draw, table, folder):
    table["seeds"] = draw(st.sampled_from([0, -1, True, 1.5, "3", [], [-1], [1, 1], [0, "x"], [True], {"n": 1}]))
    return ["seeds: expected"]


def _too_many_seeds(draw, table, folder):
    table["seeds"] = draw(st.integers(10_001, 2**63 - 1))
    return ["seeds: expected a count of at most 10000 seeds"]


def _set_not_a_table(draw, table, folder):
    table["set"] = draw(st.sampled_from([3, "duration_s", [1.0]]))
    return ["set: expected a table"]


def _bad_set_value(draw, table, folder):
    key = draw(st.sampled_from(sorted(VALID_VALUES)))
    table.setdefault("set", {})[key] = WRONG_TYPE[key]
    table.get("grid", {}).pop(key, None)  # the grid would override it
    return [key.removesuffix(".0")]


def _grid_not_a_table(draw, table, folder):
    table["grid"] = draw(st.sampled_from([3, "driver.speed_mps", [1.0]]))
    return ["grid: expected a table"]


def _grid_values_not_a_list(draw, table, folder):
    key = _grid_key(draw, table)
    table["grid"][key] = draw(st.sampled_from([[], 1.0, "1.0", {"a": 1}]))
    return [f"grid.{key}", "expected a non-empty list of values"]


def _repeated_grid_value(draw, table, folder):
    key = _grid_key(draw, table)
    table["grid"][key] = [*table["grid"][key], table["grid"][key][0]]
    return [f"grid.{key}: expected distinct values"]


def _grid_value_of_the_wrong_type(draw, table, folder):
    key = _grid_key(draw, table)
    table["grid"][key] = [*table["grid"][key], WRONG_TYPE[key]]
    return ["grid point", key.removesuffix(".0")]


def _unknown_grid_key(draw, table, folder):
    key = draw(st.sampled_from(["filter.colour", "colour", "driver.speedmps", "start.zed"]))
    table.setdefault("grid", {})[key] = [1.0]
    return ["unknown key(s)", key.rpartition(".")[2]]


def _grid_key_past_a_value_or_a_list(draw, table, folder):
    key = draw(st.sampled_from(["filter.motion_noise.3", "filter.motion_noise.x", "filter.motion_noise.-1"]))
    key = draw(st.sampled_from([key, "duration_s.x", "filter.num_particles.0", "filter.motion_noise.²"]))
    table.setdefault("grid", {})[key] = [0.1]
    return ["grid:", key]


def _unknown_top_level_key(draw, table, folder):
    key = draw(st.sampled_from(["colour", "grids", "seed", "filter", "bases"]))
    table[key] = 1
    return ["unknown key(s)", f"'{key}'"]


def _colliding_run_names(draw, table, folder):
    # Distinct values whose folder names are the same: / becomes _, quotes are left out.
    table.setdefault("grid", {})["description"] = draw(st.sampled_from([["a/b", "a_b"], ["1", 1], ["true", True]]))
    return ["grid: the grid points", "would share the run folder name"]


def _run_name_too_long(draw, table, folder):
    table.setdefault("grid", {})["description"] = ["x" * draw(st.integers(MAX_RUN_NAME, 2 * MAX_RUN_NAME))]
    return ["grid: the grid point", f"more than the {MAX_RUN_NAME}"]


DEFECTS = [
    _no_base,
    _missing_base,
    _base_not_a_string,
    _bad_name,
    _bad_seeds,
    _too_many_seeds,
    _set_not_a_table,
    _bad_set_value,
    _grid_not_a_table,
    _grid_values_not_a_list,
    _repeated_grid_value,
    _grid_value_of_the_wrong_type,
    _unknown_grid_key,
    _grid_key_past_a_value_or_a_list,
    _unknown_top_level_key,
    _colliding_run_names,
    _run_name_too_long,
]


@SETTINGS
@given(data=st.data())
def test_a_sweep_with_one_defect_fails_naming_the_file_and_the_field(folder, data):
    table = data.draw(valid_sweeps(), "valid sweep")
    defect = data.draw(st.sampled_from(DEFECTS), "defect")
    expected = defect(data.draw, table, folder)
    path = _write(folder, table)
    with pytest.raises(ScenarioError) as error:
        load_sweep(path)
    message = str(error.value)
    assert message.startswith(f"{path}: ") or message.startswith(f"{path} (grid point ")
    for text in expected:
        assert text in message


KNOWN_KEYS = ["name", "base", "seeds", "set", "grid", "filter", "driver", "duration_s", "seed", "map", "description"]
DOTTED_KEYS = ["filter.num_particles", "driver.speed_mps", "filter.motion_noise.0", "filter.motion_noise.9", "start.x"]
KEYS = st.sampled_from([*KNOWN_KEYS, *DOTTED_KEYS, "0", "", "a.b.c", "filter.", ".seed", "map.yaml"]) | st.text(
    max_size=6
)
SCALARS = (
    st.booleans()
    | st.integers(-5, 5)
    | st.sampled_from([2**63 - 1, -(2**63)])
    | st.floats(width=32)
    | st.text(max_size=8)
    | st.sampled_from(["base.toml", "basement_loop", "../sweeps/base.toml", "/", ".."])
    | st.dates()
    | st.datetimes()
)
VALUES = st.recursive(
    SCALARS, lambda inner: st.lists(inner, max_size=3) | st.dictionaries(KEYS, inner, max_size=3), max_leaves=6
)


@st.composite
def junk_sweeps(draw):
    """Any table, often with a valid base so that its grid and set are read too."""
    table = draw(st.dictionaries(KEYS, VALUES, max_size=5))
    if draw(st.booleans()):
        table["base"] = "base.toml"
        table["grid"] = draw(st.dictionaries(KEYS, st.lists(SCALARS, max_size=3) | VALUES, max_size=3))
    if draw(st.booleans()):
        table["set"] = draw(st.dictionaries(KEYS, VALUES, max_size=3))
    return table


@SETTINGS
@given(table=junk_sweeps())
def test_any_sweep_table_loads_or_fails_with_a_scenario_error_naming_the_file_and_a_field(folder, table):
    path = _write(folder, table)
    try:
        sweep = load_sweep(path)
    except ScenarioError as error:
        message = str(error)
        assert message.startswith(f"{path}: ") or message.startswith(f"{path} (grid point ")
        fields = [key for key in table if key] + ["base"]
        assert any(field in message.removeprefix(str(path)) for field in fields)
    else:
        from experiments.tables import flatten

        _check_runs(sweep, flatten(table.get("grid", {})), _seeds(table))
