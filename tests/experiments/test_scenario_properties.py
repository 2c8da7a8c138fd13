"""Property tests of the scenario loader: whatever the table or the TOML text, a scenario loads or raises
ScenarioError naming the file and the key at fault, never another exception.

The examples start from one valid scenario on the basement loop that uses most sections and disturbance kinds and
change it: up to three keys set to a value near the old one (most such scenarios load), a plausible number (a pose
in a wall, a lidar of 1082 beams, ten million particles) or a value of any type, or dropped, or unknown keys added;
or its TOML text garbled. An error must name the file and one of the keys an example changed, or the table holding it
(see :func:`names_a_changed_key`); a garbled file's error must name the file and then a key or the syntax error. A
scenario that loads must read back from its resolved table; a warning must be a ScenarioWarning naming the file.
"""

from __future__ import annotations

import copy
import re
import warnings

import tomli_w
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from experiments.scenario import load_scenario, scenario_from_table
from experiments.tables import ScenarioError, ScenarioWarning

TABLE_EXAMPLES = 1000
TEXT_EXAMPLES = 400
SOURCE = "property.toml"

BASE = {
    "name": "property",
    "map": "basement_loop",
    "duration_s": 3.0,
    "seed": 0,
    "start": {"x": 0.0, "y": 0.0, "theta_deg": 0.0},
    "initial_estimate": {"mode": "pose", "offset": {"x": 0.1, "y": 0.0, "theta_deg": 2.0}, "position_std_m": 0.1},
    "sim": {"physics_hz": 400.0},
    "car": {"preset": "rss", "length": 0.58},
    "lidar": {"num_beams": 1081, "field_of_view": 4.712, "range_max": 10.0},
    "vesc": {"rate_hz": 50.0},
    "filter": {"num_particles": 100, "num_beams_per_particle": 60, "kld_sampling": False, "max_particles": 500},
    "driver": {"kind": "pure_pursuit", "speed_mps": 2.0, "loop": False, "waypoints": [[0.0, 0.0], [25.0, 0.0]]},
    "recording": {"particle_snapshot_hz": 5.0, "particle_snapshot_count": 50},
    "disturbances": [
        {"kind": "kidnap", "at_s": 1.0, "to": {"x": 10.0, "y": 0.0, "theta_deg": 90.0}},
        {"kind": "obstacle", "at_s": 0.0, "pose": {"x": 5.0, "y": 0.5, "theta_deg": 0.0}, "radius_m": 0.3},
        {"kind": "occlusion", "at_s": 0.5, "from_deg": -30.0, "to_deg": 30.0},
        {"kind": "reinitialize", "at_s": 2.0, "pose": {"x": 3.0, "y": 0.0}},
        {"kind": "accelerate", "at_s": 0.2, "speed_mps": 4.0},
    ],
    "world": {"edits": [{"kind": "fill", "x": 15.0, "y": 0.8, "length_m": 0.5, "width_m": 0.4}]},
}

PLAUSIBLE = st.one_of(
    st.floats(-50.0, 50.0),
    st.integers(-5, 2000),
    st.sampled_from([0, 0.0, 1, -1, 1e-9, 1e9, 10_000_000, 180.0, 400.0, 1081, 1082]),
)
JUNK = st.one_of(
    st.none(),  # drops the key
    st.booleans(),
    st.integers(),
    st.just(10**400),  # TOML reads it as an int beyond the range of a float
    st.floats(),
    st.text(max_size=8),
    st.sampled_from(["basement_loop", "stata_basement", "global", "pose", "fill", "clear", "kidnap", "scripted"]),
    st.lists(st.one_of(st.floats(-30.0, 30.0), st.integers(-3, 3)), max_size=3),
    st.lists(st.lists(st.floats(-30.0, 40.0), min_size=2, max_size=2), max_size=4),
    st.dictionaries(st.sampled_from(["x", "y", "theta_deg", "colour"]), st.floats(-30.0, 30.0), max_size=3),
)


def paths(table, prefix=""):
    """The dotted keys of every value of a table, into arrays of tables as ``key[i]``, sections included."""
    found = []
    for key, value in table.items():
        dotted = f"{prefix}{key}"
        found.append(dotted)
        if isinstance(value, dict):
            found += paths(value, f"{dotted}.")
        elif isinstance(value, list) and value and all(isinstance(v, dict) for v in value):
            for i, item in enumerate(value):
                found += paths(item, f"{dotted}[{i}].")
    return found


KEYS = paths(BASE)
NEW_KEYS = ["colour", "start.z", "filter.resampler", "filter.sigma_hit", "lidar.num_beams", "driver.lookahead_m"]
NEW_KEYS += ["recording.particle_snapshot_hz", "disturbances[2].range_m", "world.map", "car.width", "car.wheelbase"]


def steps(dotted):
    """``"a.b[1].c"`` -> ``["a", "b", 1, "c"]``."""
    out = []
    for part in dotted.split("."):
        name, *indices = re.split(r"\[(\d+)\]", part)
        out += [name, *(int(i) for i in indices if i)]
    return out


def put(table, dotted, value):
    """Set (or, for None, drop) the value at a dotted key, making sections on the way; nothing if an earlier change
    left no table there."""
    *parents, last = steps(dotted)
    node = table
    for step in parents:
        if isinstance(node, list) and isinstance(step, int) and step < len(node):
            node = node[step]
        elif isinstance(node, dict) and isinstance(step, str):
            node = node.setdefault(step, {})
        else:
            return
    if not isinstance(node, dict):
        return
    if value is None:
        node.pop(last, None)
    else:
        node[last] = copy.deepcopy(value)  # a section of BASE given back as it is must not become shared


def get(table, dotted):
    """The value at a dotted key of a table, or None."""
    node = table
    for step in steps(dotted):
        try:
            node = node[step]
        except (KeyError, IndexError, TypeError):
            return None
    return node


def values(dotted):
    """New values for a key: mostly near its base value (scenarios that should load), else any plausible or junk."""
    base = get(BASE, dotted)
    if isinstance(base, bool):
        near = st.booleans()
    elif isinstance(base, int):
        near = st.integers(*sorted((base // 2, 2 * base + 2)))
    elif isinstance(base, float):
        near = st.floats(*sorted((base / 2, base * 2))) if base else st.floats(-1.0, 1.0)
    else:
        near = st.just(base) if base is not None else PLAUSIBLE
    return st.one_of(near, near, PLAUSIBLE, JUNK)


def names_a_changed_key(message, changed):
    """Whether the message names a changed key, or the table holding it (a key of it, or the whole array of tables:
    changing a ``kind`` makes another key of its table wrong, a world edit that covers the start is one of
    ``world.edits``)."""
    for dotted in changed:
        if dotted in message:
            return True
        table = dotted.rpartition(".")[0]
        for name in {table, re.sub(r"\[\d+\]$", "", table)} - {""}:
            # A top-level section is named as the start of a key or where unknown keys are, not as a mere word.
            named = any(form in message for form in (f"{name}.", f"{name}: ", f"] in {name};"))
            if named if re.fullmatch(r"\w+", name) else name in message:
                return True
    return False


FORM = re.compile(r": (not valid TOML: |unknown key\(s\) \[|[\w.\[\]]+: )")
"""What follows the file in every ScenarioError: a syntax error, the unknown keys, or a dotted key."""


def loads_or_names_the_key(load, source, changed):
    """``load()`` reads a scenario whose resolved table reads back to it, or raises ScenarioError naming ``source``
    (and one of the ``changed`` keys); any warning is a ScenarioWarning naming ``source``."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("error")
        warnings.simplefilter("always", ScenarioWarning)
        try:
            scenario = load()
        except ScenarioError as error:
            message = str(error)
            assert FORM.match(message[len(source) :]) and message.startswith(source), message
            assert changed is None or names_a_changed_key(message, changed), (message, changed)
        else:
            assert scenario_from_table(scenario.table, source) == scenario
    for warning in caught:
        assert issubclass(warning.category, ScenarioWarning) and str(warning.message).startswith(f"{source}: ")


def test_the_base_scenario_loads():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        scenario = scenario_from_table(BASE, SOURCE)
    assert len(scenario.disturbances) == 5 and scenario.world.edits


@settings(max_examples=TABLE_EXAMPLES, deadline=None, database=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.sampled_from(KEYS + NEW_KEYS), min_size=1, max_size=3, unique=True), st.data())
def test_a_changed_table_loads_or_names_a_changed_key(changed, data):
    table = copy.deepcopy(BASE)
    for dotted in changed:
        put(table, dotted, data.draw(values(dotted), label=dotted))
    loads_or_names_the_key(lambda: scenario_from_table(table, SOURCE), SOURCE, changed)


@settings(max_examples=TEXT_EXAMPLES, deadline=None, database=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.data())
def test_garbled_toml_text_loads_or_names_the_file(tmp_path_factory, data):
    text = tomli_w.dumps(BASE)
    for _ in range(data.draw(st.integers(1, 3))):
        start = data.draw(st.integers(0, len(text)))
        cut = data.draw(st.integers(0, 12))
        text = (
            text[:start] + data.draw(st.text(alphabet=st.characters(codec="utf-8"), max_size=6)) + text[start + cut :]
        )
    path = tmp_path_factory.getbasetemp() / "garbled.toml"
    path.write_text(text, encoding="utf-8")
    loads_or_names_the_key(lambda: load_scenario(path), str(path), None)
