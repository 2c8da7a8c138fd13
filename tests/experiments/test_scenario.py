"""Scenario files: strict reading, errors that name the file and the key, and the resolved table's round trip."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import pytest

from experiments.disturbances import Kidnap, ObstacleAppears, SpeedChange, SteeringChange
from experiments.drivers import PurePursuitSettings, ScriptedSettings, WallFollowerSettings
from experiments.scenario import load_scenario, scenario_from_table
from experiments.tables import ScenarioError, tomllib
from localization.config import FilterConfig
from localization.map_search import MapNotFoundError, find_map
from racesim.car import F1TENTH, RSS

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"


def _map_available(name):
    try:
        find_map(name)
        return True
    except MapNotFoundError:
        return False


@pytest.mark.parametrize("path", sorted(SCENARIOS.glob("*.toml")), ids=lambda p: p.stem)
def test_every_shipped_scenario_reads_and_round_trips(path):
    map_name = tomllib.loads(path.read_text())["map"]
    if not _map_available(map_name):
        pytest.skip(f"the map {map_name!r} is not on the map search path (the course maps are in ../shared/maps)")
    scenario = load_scenario(path)
    assert scenario.name == path.stem
    again = scenario_from_table(scenario.table, "resolved", path.parent, path.stem)
    assert again == scenario
    assert scenario_from_table(read_toml_text(scenario.resolved_toml()), "text", path.parent, path.stem) == scenario


def read_toml_text(text):
    return tomllib.loads(text)


def test_defaults_are_the_lab_filter_and_the_rss_car(write_scenario):
    scenario = load_scenario(write_scenario())
    assert scenario.sim.car == RSS
    assert scenario.filter == FilterConfig().replace(
        num_particles=100,
        num_beams_per_particle=60,
        lidar_offset_x=0.275,  # the RSS car's lidar mount
        body_front=0.16 + 0.58 / 2,  # its body: 0.58 m long, centred 0.16 m ahead of base_link
        body_rear=0.58 / 2 - 0.16,
        motion_noise=(0.2, 0.2, 0.5),
        motion_noise_floor=(0.004, 0.004, 0.004),
        kld_sampling=False,
    )
    assert scenario.map_path == find_map("basement_loop").resolve()
    assert scenario.driver.steer_on == "truth"
    assert scenario.driver.control_hz == 40.0
    assert scenario.initial_estimate.std == pytest.approx((0.1, 0.1, 0.1), abs=1e-15)


def test_degrees_become_radians_exactly(write_scenario):
    path = write_scenario()
    text = path.read_text().replace("theta_deg = 0.0", "theta_deg = 90.0", 1)
    path.write_text(text)
    assert load_scenario(path).start_pose == (0.0, 0.0, math.pi / 2)


def test_car_preset_and_field_override(write_scenario):
    scenario = load_scenario(write_scenario(extra='[car]\npreset = "f1tenth"\nfriction = 0.9\n'))
    assert scenario.sim.car == dataclasses.replace(F1TENTH, friction=0.9)
    assert scenario.table["car"]["preset"] == "f1tenth"
    assert scenario.table["car"]["wheelbase"] == F1TENTH.wheelbase


@pytest.mark.parametrize(
    ("extra", "fragment"),
    [
        ("colour = 3\n", "unknown key(s) ['colour'] in driver"),
        ("[sim]\nphysics = 500.0\n", "unknown key(s) ['physics'] in sim; known keys are ['physics_hz']"),
        ("[lidar]\nnum_beam = 5\n", "unknown key(s) ['num_beam'] in lidar"),
        ('[lidar]\nnum_beams = "many"\n', "lidar.num_beams: expected an integer, got 'many'"),
        ("[vesc]\nrate_hz = -1.0\n", "vesc rate_hz: expected a positive rate"),
        ('[[disturbances]]\nkind = "teleport"\nat_s = 1.0\n', "disturbances[0].kind: expected one of"),
        ('[[disturbances]]\nkind = "accelerate"\nat_s = 1.0\n', "disturbances[0].speed_mps: required key"),
        ('[[disturbances]]\nkind = "brake"\nat_s = 9.0\n', "starts after the run ends"),
        ("[recording]\nparticle_snapshot_count = 0\n", "recording.particle_snapshot_count: expected an integer >= 1"),
    ],
)
def test_bad_files_name_the_file_and_the_key(write_scenario, extra, fragment):
    path = write_scenario(extra=extra)
    with pytest.raises(ScenarioError) as error:
        load_scenario(path)
    assert str(path) in str(error.value)
    assert fragment in str(error.value)


def test_filter_choice_errors_are_explained(write_scenario):
    path = write_scenario()
    path.write_text(path.read_text().replace("num_particles = 100", 'num_particles = 100\nresampler = "lucky"'))
    with pytest.raises(ScenarioError, match=r"resampler: expected one of \['systematic', 'stratified'"):
        load_scenario(path)


def test_missing_required_keys_and_bad_map(tmp_path):
    path = tmp_path / "empty.toml"
    path.write_text('map = "basement_loop"\n')
    with pytest.raises(ScenarioError, match=r"empty.toml: duration_s: required key is missing"):
        load_scenario(path)
    path.write_text('map = "no_such_map"\nduration_s = 1.0\n')
    with pytest.raises(ScenarioError, match=r"map: no map named 'no_such_map'"):
        load_scenario(path)
    path.write_text("duration_s = [1.0\n")
    with pytest.raises(ScenarioError, match=r"empty.toml: not valid TOML"):
        load_scenario(path)
    with pytest.raises(ScenarioError, match="no such file"):
        load_scenario(tmp_path / "absent.toml")


def test_map_override_replaces_the_scenarios_map(write_scenario):
    path = write_scenario()
    yaml = find_map("basement_loop").resolve()
    assert load_scenario(path, map_override=str(yaml)).map_path == yaml


def test_disturbances_and_drivers_are_built_in_time_order(write_scenario):
    extra = """
        [[disturbances]]
        kind = "kidnap"
        at_s = 2.0
        to = { x = 10.0, y = 0.0, theta_deg = 180.0 }

        [[disturbances]]
        kind = "swerve"
        at_s = 1.0
        steering_deg = 10.0

        [[disturbances]]
        kind = "accelerate"
        at_s = 0.5
        speed_mps = 5.0

        [[disturbances]]
        kind = "obstacle"
        at_s = 1.5
        pose = { x = 5.0, y = 1.0 }
        radius_m = 0.3
    """
    scenario = load_scenario(write_scenario(extra=extra))
    kinds = [type(d) for d in scenario.disturbances]
    assert kinds == [SpeedChange, SteeringChange, ObstacleAppears, Kidnap]
    assert scenario.disturbances[1].steering == pytest.approx(math.radians(10.0))
    assert scenario.disturbances[1].duration == 1.0  # the swerve's default
    assert scenario.disturbances[2].obstacle.radius == 0.3
    assert scenario.disturbances[2].duration == math.inf
    assert scenario.disturbances[3].to == (10.0, 0.0, math.pi)
    assert isinstance(scenario.driver.settings, PurePursuitSettings)


def test_the_other_drivers_read(tmp_path):
    base = {"map": "basement_loop", "duration_s": 1.0, "start": {"x": 0.0, "y": 0.0}}
    follower = scenario_from_table({**base, "driver": {"kind": "wall_follower", "side": "left"}})
    assert isinstance(follower.driver.settings, WallFollowerSettings)
    assert follower.driver.settings.window == pytest.approx((math.radians(20.0), math.radians(110.0)))
    commands = [{"at_s": 0.0, "speed_mps": 1.0}, {"at_s": 0.5, "speed_mps": 2.0, "steering_deg": -5.0}]
    scripted = scenario_from_table({**base, "driver": {"kind": "scripted", "commands": commands}})
    assert scripted.driver.settings == ScriptedSettings(((0.0, 1.0, 0.0), (0.5, 2.0, math.radians(-5.0))))
    with pytest.raises(ScenarioError, match="commands in increasing at_s"):
        scenario_from_table({**base, "driver": {"kind": "scripted", "commands": commands[::-1]}})


@pytest.mark.parametrize(
    ("duration_s", "rate_hz", "refused"), [(0.02, 40.0, True), (0.025, 40.0, False), (0.05, 10.0, True)]
)
def test_a_run_shorter_than_one_scan_period_is_refused_when_read(duration_s, rate_hz, refused):
    table = {
        "map": "basement_loop",
        "duration_s": duration_s,
        "start": {"x": 0.0, "y": 0.0},
        "lidar": {"rate_hz": rate_hz},
        "driver": {"kind": "wall_follower"},
    }
    if not refused:
        assert scenario_from_table(table, "short.toml").duration == duration_s
        return
    period = f"{1.0 / rate_hz:g} s at {rate_hz:g} Hz"
    with pytest.raises(
        ScenarioError,
        match=rf"short.toml: duration_s: expected at least one lidar scan period \({period}\), got {duration_s:g}",
    ):
        scenario_from_table(table, "short.toml")


def test_a_path_file_replaces_waypoints(tmp_path):
    (tmp_path / "path.csv").write_text("x,y\n0.0,0.0\n# the far end\n20.0,0.0\n")
    table = {
        "map": "basement_loop",
        "duration_s": 1.0,
        "start": {"x": 0.0, "y": 0.0},
        "driver": {"kind": "pure_pursuit", "path": "path.csv"},
    }
    scenario = scenario_from_table(table, "t.toml", tmp_path)
    assert scenario.driver.settings.waypoints == ((0.0, 0.0), (20.0, 0.0))
    (tmp_path / "path.csv").write_text("0,0\n1,x\n")
    with pytest.raises(ScenarioError, match=r"path.csv: line 2: expected two numbers"):
        scenario_from_table(table, "t.toml", tmp_path)


def test_the_filter_takes_the_cars_lidar_mount_unless_it_sets_its_own(write_scenario):
    path = write_scenario(extra="[lidar]\noffset_x = 0.2\n")
    scenario = load_scenario(path)
    assert scenario.filter.sensor.lidar_offset_x == scenario.sim.lidar.offset_x == 0.2
    assert scenario.table["filter"]["lidar_offset_x"] == 0.2  # the resolved table says where the value came from
    table = tomllib.loads(path.read_text())
    table["filter"]["lidar_offset_x"] = 0.0  # a deliberate mismatch experiment stays possible
    mismatched = scenario_from_table(table, "mismatch", path.parent, "mismatch")
    assert (mismatched.filter.sensor.lidar_offset_x, mismatched.sim.lidar.offset_x) == (0.0, 0.2)


def test_a_scenario_names_the_lidars_noise_in_metres(write_scenario):
    scenario = load_scenario(write_scenario(extra="[lidar]\nsigma_hit_m = 0.03\n"))
    assert scenario.sim.lidar.sigma_hit_m == 0.03
    assert scenario.filter.sensor.sigma_hit == FilterConfig().sensor.sigma_hit  # the filter's own, in pixels
    with pytest.raises(ScenarioError, match=r"unknown key\(s\) \['sigma_hit'\] in lidar"):
        load_scenario(write_scenario(name="old", extra="[lidar]\nsigma_hit = 0.03\n"))


def test_a_preset_sets_the_defaults_the_other_filter_keys_change(write_scenario):
    path = write_scenario()
    path.write_text(path.read_text().replace("[filter]\n", '[filter]\npreset = "rss_lab"\n'))
    scenario = load_scenario(path)
    lab = FilterConfig.preset("rss_lab")
    assert scenario.filter == lab.replace(
        num_particles=100,
        num_beams_per_particle=60,
        lidar_offset_x=0.275,
        body_front=scenario.filter.body_front,
        body_rear=scenario.filter.body_rear,
        motion_noise=(0.2, 0.2, 0.5),
        motion_noise_floor=(0.004, 0.004, 0.004),
        kld_sampling=False,
    )
    assert lab.recovery == "off" and not lab.walls_stop_particles and lab.value("sigma_hit") == 8.0
    assert scenario.table["filter"]["preset"] == "rss_lab"
    path.write_text(path.read_text().replace('preset = "rss_lab"', 'preset = "nav2"'))
    with pytest.raises(ScenarioError, match=r"filter.*preset.*one of \['rss_lab'\]"):
        load_scenario(path)
