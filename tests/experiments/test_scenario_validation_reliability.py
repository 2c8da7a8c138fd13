"""Issue #13: what a scenario would only fail at, or silently get wrong, in the middle of a run is refused (or warned
about) when it is read, with the file, the key and what was expected.

The scenarios are the short drive east along the basement loop's south hallway (tests/experiments/conftest.py): the
hallway is free from y = -1.1 m to 1.1 m, (10, 5) lies in the block between the hallways and (1000, 0) off the map.
"""

from __future__ import annotations

import math
import re
import shutil
import subprocess
import sys
import warnings

import pytest

from experiments.cli import EXIT_USAGE, main
from experiments.scenario import PARTICLE_SNAPSHOT_LIMIT_MB, load_scenario
from experiments.tables import ScenarioError, ScenarioWarning
from localization.map_search import find_map
from localization.settings import PARTICLE_COUNT_LIMIT

IN_A_WALL = "{ x = 10.0, y = 5.0, theta_deg = 0.0 }"
OFF_THE_MAP = "{ x = 1000.0, y = 0.0, theta_deg = 0.0 }"
FREE = "{ x = 10.0, y = 0.0, theta_deg = 0.0 }"
BOX_AT_10 = """
    [[world.edits]]
    kind = "fill"
    x = 10.0
    y = 0.0
    length_m = 1.0
    width_m = 2.2
"""


def refused(path, *fragments):
    """The ScenarioError's message for ``path``, after checking that it names the file and each fragment."""
    with pytest.raises(ScenarioError) as error:
        load_scenario(path)
    message = str(error.value)
    assert message.startswith(f"{path}: ")
    for fragment in fragments:
        assert fragment in message
    return message


def disturbance(kind, **keys):
    lines = [f'kind = "{kind}"', *(f"{key} = {value}" for key, value in keys.items())]
    return "\n[[disturbances]]\n" + "\n".join(lines) + "\n"


BRAKE = disturbance("brake", at_s=0.5)


# C2 and P12: kidnap, reinitialize and obstacle poses.


@pytest.mark.parametrize(
    ("to", "where"),
    [(IN_A_WALL, "inside a wall of the world's map (world.map = "), (OFF_THE_MAP, "off the world's map")],
)
def test_a_kidnap_into_a_wall_or_off_the_map_is_refused_at_load(write_scenario, to, where):
    path = write_scenario(extra=BRAKE + disturbance("kidnap", at_s=1.0, to=to))
    refused(
        path, "disturbances[1].to: expected a pose where the car's body (car.length 0.58 m x car.width 0.31 m)", where
    )
    assert load_scenario(write_scenario(name="free", extra=BRAKE + disturbance("kidnap", at_s=1.0, to=FREE)))


def test_a_kidnap_is_checked_against_the_world_and_a_reinitialize_against_the_filters_map(write_scenario):
    # The box fills the hallway at x = 10 in the world only: the car cannot be put there, the filter can be told so.
    kidnap = write_scenario(name="kidnap", extra=disturbance("kidnap", at_s=1.0, to=FREE) + BOX_AT_10)
    refused(kidnap, "disturbances[0].to:", "inside a wall of the world's map", ", with the world.edits)")
    guess = write_scenario(name="guess", extra=disturbance("reinitialize", at_s=1.0, pose=FREE) + BOX_AT_10)
    assert load_scenario(guess).disturbances[0].pose == (10.0, 0.0, 0.0)


@pytest.mark.parametrize(
    ("pose", "where"), [(IN_A_WALL, "inside a wall of the filter's map (map = "), (OFF_THE_MAP, "off the filter's map")]
)
def test_a_reinitialize_pose_outside_the_filters_free_space_is_refused(write_scenario, pose, where):
    path = write_scenario(extra=disturbance("reinitialize", at_s=1.0, pose=pose))
    refused(path, "disturbances[0].pose: expected a pose in a free cell (the filter is told the car is there)", where)


def test_an_initial_estimate_in_a_wall_is_refused(write_scenario):
    path = write_scenario(extra="[initial_estimate]\noffset = { x = 0.0, y = 3.0 }\n")
    refused(path, "initial_estimate.offset: expected a pose in a free cell", "got the start pose plus the offset x = 0")
    global_start = write_scenario(
        name="global", extra='[initial_estimate]\nmode = "global"\noffset = { x = 0.0, y = 3.0 }\n'
    )
    assert load_scenario(global_start).initial_estimate.mode == "global"  # no guess: the offset is not used


@pytest.mark.parametrize(
    ("pose", "where"), [(IN_A_WALL, "inside a wall of the world's"), (OFF_THE_MAP, "off the world's")]
)
def test_an_obstacle_in_a_wall_or_off_the_map_is_refused(write_scenario, pose, where):
    path = write_scenario(extra=disturbance("obstacle", at_s=1.0, pose=pose, radius_m=0.3))
    refused(path, "disturbances[0].pose: expected an obstacle centred in a free cell, got x = ", where)


# C4: the start pose.


def test_a_start_in_a_wall_is_a_scenario_error_and_the_cli_exits_2(write_scenario, tmp_path, capsys):
    path = write_scenario()
    path.write_text(path.read_text().replace("y = 0.0\ntheta_deg", "y = 5.0\ntheta_deg", 1))
    refused(path, "start: expected a pose where the car's body", "got x = 0 m, y = 5 m, theta_deg = 0", "inside a wall")
    out = tmp_path / "run"
    assert main(["run", str(path), "--out", str(out), "--quiet"]) == EXIT_USAGE
    error = capsys.readouterr().err
    assert error.startswith(f"racelab: error: {path}: start: ") and "Traceback" not in error
    assert not out.exists()  # nothing was simulated


def test_a_start_in_a_wall_exits_2_without_a_traceback_from_the_command_line(write_scenario):
    path = write_scenario()
    path.write_text(path.read_text().replace("x = 0.0\ny = 0.0", "x = 1000.0\ny = 0.0", 1))
    done = subprocess.run(
        [sys.executable, "-m", "experiments", "run", str(path), "--quiet"], capture_output=True, text=True, timeout=120
    )
    assert done.returncode == 2
    assert done.stderr.startswith(f"racelab: error: {path}: start: ") and "off the world's map" in done.stderr
    assert "Traceback" not in done.stderr


def test_a_start_in_a_world_edit_is_refused(write_scenario):
    path = write_scenario(extra=BOX_AT_10.replace("x = 10.0", "x = 0.0"))
    refused(path, "start:", "inside a wall of the world's map", ", with the world.edits)")


def test_a_map_the_loader_refuses_is_a_scenario_error_naming_the_scenarios_map_key(
    write_scenario, tmp_path, monkeypatch
):
    source = find_map("basement_loop")
    shutil.copy(source, tmp_path / "copy.yaml")
    shutil.copy(source.with_suffix(".png"), tmp_path)  # the image the YAML names
    path = write_scenario()
    path.write_text(path.read_text().replace('map = "basement_loop"', 'map = "copy.yaml"'))
    monkeypatch.setenv("RACELAB_MAX_MAP_PIXELS", "1000")  # the basement loop has 1250 x 860 cells
    message = refused(path, "map: ", "copy.yaml: image: basement_loop.png: expected an image of at most 1000 pixels")
    assert "got 1250 x 860 pixels" in message and "RACELAB_MAX_MAP_PIXELS" in message


# D2: recording.


def test_a_zero_snapshot_rate_is_refused(write_scenario):
    path = write_scenario(extra="[recording]\nparticle_snapshot_hz = 0.0\n")
    refused(path, "recording.particle_snapshot_hz: expected a positive number, got 0.0")


def test_snapshots_that_would_outgrow_their_memory_limit_are_refused(write_scenario):
    # 3 s at the lidar's 40 Hz: 121 snapshots; 10^6 particles of 12 bytes each is 1452 MB.
    path = write_scenario(extra="[recording]\nparticle_snapshot_hz = 100.0\nparticle_snapshot_count = 1000000\n")
    message = refused(path, "recording.particle_snapshot_count: expected snapshots within")
    assert f"{PARTICLE_SNAPSHOT_LIMIT_MB:g} MB, not 121 snapshots of 1000000 particles (1452 MB" in message
    fits = write_scenario(
        name="fits", extra="[recording]\nparticle_snapshot_hz = 100.0\nparticle_snapshot_count = 500000\n"
    )
    assert load_scenario(fits).recording.particle_snapshot_count == 500000


# S3: beams per particle.


def test_more_beams_per_particle_than_the_lidar_has_is_refused(write_scenario):
    path = write_scenario()
    text = path.read_text()
    path.write_text(text.replace("num_beams_per_particle = 60", "num_beams_per_particle = 1082"))
    refused(path, "filter.num_beams_per_particle: expected at most 1081", "would count some beams twice, got 1082")
    path.write_text(text.replace("num_beams_per_particle = 60", "num_beams_per_particle = 1081"))
    assert load_scenario(path).filter.sensor.num_beams_per_particle == 1081


def test_the_beams_counted_are_those_in_the_field_of_view_the_filter_scores(write_scenario):
    # 1081 beams over 270 deg, 0.25 deg apart: 90 deg of them hold 361 beams, and half a step more at each end.
    path = write_scenario(extra="[lidar]\n")
    text = path.read_text()
    narrow = text.replace(
        "num_beams_per_particle = 60", f"num_beams_per_particle = 362\nscan_field_of_view = {math.pi / 2}"
    )
    path.write_text(narrow)
    refused(path, "filter.num_beams_per_particle: expected at most 361", "in the 90 deg the filter scores")
    path.write_text(narrow.replace("= 362", "= 361"))
    assert load_scenario(path).filter.sensor.num_beams_per_particle == 361
    path.write_text(text.replace("[lidar]\n", "[lidar]\nnum_beams = 50\n"))
    refused(path, "expected at most 50", "lidar.num_beams = 50 over 270 deg", "got 60")


# P10: waypoints.


def test_a_waypoint_in_a_wall_is_refused(write_scenario):
    path = write_scenario()
    path.write_text(path.read_text().replace("[[0.0, 0.0], [25.0, 0.0]]", "[[0.0, 0.0], [25.0, 0.0], [10.0, 5.0]]"))
    refused(
        path, "driver.waypoints: expected waypoints in free cells, got waypoint 2 (10, 5) inside a wall of the filter's"
    )


def test_a_segment_across_a_wall_is_warned_about_naming_the_segment(write_scenario):
    path = write_scenario()
    path.write_text(path.read_text().replace("[[0.0, 0.0], [25.0, 0.0]]", "[[0.0, 0.0], [27.0, 16.5]]"))
    with pytest.warns(ScenarioWarning) as caught:
        scenario = load_scenario(path)
    assert scenario.driver.settings.waypoints == ((0.0, 0.0), (27.0, 16.5))
    (warning,) = caught
    message = str(warning.message)
    assert message.startswith(f"{path}: driver.waypoints: the segment from waypoint 0 (0, 0) to waypoint 1 (27, 16.5)")
    assert "crosses a wall of the filter's map (map = " in message and "the car will drive into it" in message


def test_a_looped_route_is_checked_on_its_closing_segment_and_a_path_file_by_its_key(write_scenario, tmp_path):
    # East along the south hallway and north up the east one: the way back from the last point cuts the block.
    (tmp_path / "route.csv").write_text("x,y\n0.0,0.0\n27.0,0.0\n27.0,16.5\n")
    path = write_scenario()
    open_route = path.read_text().replace("waypoints = [[0.0, 0.0], [25.0, 0.0]]", 'path = "route.csv"')
    path.write_text(open_route)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert len(load_scenario(path).driver.settings.waypoints) == 3
    path.write_text(open_route.replace("loop = false", "loop = true"))
    with pytest.warns(ScenarioWarning) as caught:
        load_scenario(path)
    (warning,) = caught
    assert "driver.path: the segment from waypoint 2 (27, 16.5) to waypoint 0 (0, 0) crosses a wall" in str(
        warning.message
    )


def test_a_route_shorter_than_the_drivers_point_spacing_is_refused(write_scenario, tmp_path):
    # 0.03 m there: too short open, 0.06 m there and back when looped; a path file is named by its key.
    path = write_scenario()
    text = path.read_text()
    for route, loop in (("[[1.0, 0.0], [1.0, 0.0]]", "true"), ("[[1.0, 0.0], [1.03, 0.0]]", "false")):
        path.write_text(text.replace("[[0.0, 0.0], [25.0, 0.0]]", route).replace("loop = false", f"loop = {loop}"))
        refused(path, "driver.waypoints: expected a route at least 0.05 m long", f"got {route}")
    path.write_text(text.replace("[[0.0, 0.0], [25.0, 0.0]]", "[[1.0, 0.0], [1.03, 0.0]]").replace("false", "true"))
    assert load_scenario(path).driver.settings.length_m == pytest.approx(0.06)
    (tmp_path / "still.csv").write_text("x,y\n2.0,0.0\n2.0,0.0\n")
    path.write_text(text.replace("waypoints = [[0.0, 0.0], [25.0, 0.0]]", 'path = "still.csv"'))
    refused(path, "driver.path: expected a route at least 0.05 m long", "got [[2.0, 0.0], [2.0, 0.0]]")


def test_a_route_along_the_hallways_loads_without_a_warning(write_scenario):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert load_scenario(write_scenario()).driver.settings.waypoints == ((0.0, 0.0), (25.0, 0.0))


# P11: particle counts.


@pytest.mark.parametrize(
    ("old", "new"),
    [
        ("num_particles = 100", "num_particles = 10_000_000"),
        ("kld_sampling", "max_particles = 10_000_000\nkld_sampling"),
    ],
)
def test_ten_million_particles_are_refused(write_scenario, old, new):
    path = write_scenario()
    path.write_text(path.read_text().replace(old, new, 1))
    key = new.split()[0]
    refused(path, f"filter: {key}: expected a value <= {PARTICLE_COUNT_LIMIT} particles, got 10000000")


def test_the_particle_limit_itself_is_accepted(write_scenario):
    path = write_scenario()
    path.write_text(path.read_text().replace("num_particles = 100", f"num_particles = {PARTICLE_COUNT_LIMIT}"))
    assert load_scenario(path).filter.num_particles == PARTICLE_COUNT_LIMIT


# P13: an obstacle on the car. At the start the car's body spans x from -0.13 m to 0.45 m and y from -0.155 m to
# 0.155 m.


@pytest.mark.parametrize(
    ("pose", "shape"),
    [
        ("{ x = 0.35, y = 0.3 }", "radius_m = 0.2"),
        ("{ x = 0.35, y = 0.3 }", "length_m = 0.4\nwidth_m = 0.4"),
        # A diamond whose left corner, at (0.36, 0.2), is 0.095 m (in |dx| + |dy|) from the body's front left corner.
        ("{ x = 0.5, y = 0.2, theta_deg = 45.0 }", "length_m = 0.2\nwidth_m = 0.2"),
    ],
)
def test_an_obstacle_that_appears_on_the_car_at_the_start_is_refused(write_scenario, pose, shape):
    extra = disturbance("obstacle", at_s=0.0, pose=pose) + shape + "\n"
    message = refused(write_scenario(extra=extra), "disturbances[0].pose: expected an obstacle clear of the car's body")
    assert "at_s = 0" in message and message.endswith(f"({shape.replace(chr(10), ', ')}), on the car")


def test_obstacles_that_share_a_name_are_refused_naming_both(write_scenario):
    # The world keeps one obstacle per name: the second "box" replaced the first at 2 s, and the first's end at 3 s
    # took the second away; a crowd "people" puts "people.0" and "people.1" in the world.
    box = disturbance("obstacle", at_s=1.0, duration_s=2.0, name='"box"', pose=FREE, radius_m=0.2)
    again = disturbance("obstacle", at_s=2.0, name='"box"', pose="{ x = 20.0, y = 0.0 }", radius_m=0.2)
    refused(
        write_scenario(extra=box + again),
        "disturbances[1].name: expected a name no other disturbance's obstacles take, got 'box', which puts an "
        "obstacle 'box' in the world as disturbances[0] does",
    )
    crowd = disturbance(
        "crowd", at_s=1.0, count=2, name='"people"', region="{ x = 20.0, y = 0.0, length_m = 4.0, width_m = 2.2 }"
    )
    person = disturbance("obstacle", at_s=2.0, name='"people.1"', pose=FREE, radius_m=0.2)
    refused(
        write_scenario(name="crowd", extra=crowd + person),
        "disturbances[1].name:",
        "in the world as disturbances[0] does",
    )
    default_names = disturbance("obstacle", at_s=1.0, pose=FREE, radius_m=0.2) * 2  # obstacle0 and obstacle1
    assert [d.obstacle.name for d in load_scenario(write_scenario(name="ok", extra=default_names)).disturbances] == [
        "obstacle0",
        "obstacle1",
    ]


def test_an_obstacle_beside_the_car_or_after_the_start_is_accepted(write_scenario):
    # A 0.2 m circle at y = 0.36 m misses the body's side by 5 mm; the diamond's box around it (x from 0.41 m, y from
    # 0.12 m) overlaps the body's front left corner, the diamond does not (it is 0.205 m away in |dx| + |dy|).
    beside = disturbance("obstacle", at_s=0.0, pose="{ x = 0.35, y = 0.36 }", radius_m=0.2)
    diamond = disturbance("obstacle", at_s=0.0, pose="{ x = 0.55, y = 0.26, theta_deg = 45.0 }", length_m=0.2)
    later = disturbance("obstacle", at_s=1.0, pose="{ x = 0.35, y = 0.3 }", radius_m=0.2)
    scenario = load_scenario(write_scenario(extra=beside + diamond + "width_m = 0.2\n" + later))
    assert len(scenario.disturbances) == 3


# P14: occlusion angles.


@pytest.mark.parametrize(
    ("angles", "key", "value"),
    [((-400.0, 400.0), "from_deg", -400.0), ((170.0, 190.0), "to_deg", 190.0), ((-180.5, 0.0), "from_deg", -180.5)],
)
def test_occlusion_angles_beyond_a_half_turn_are_refused(write_scenario, angles, key, value):
    extra = disturbance("occlusion", at_s=1.0, from_deg=angles[0], to_deg=angles[1])
    message = refused(
        write_scenario(extra=extra), f"disturbances[0].{key}: expected a laser-frame angle from -180 to 180"
    )
    assert message.endswith(f"got {value!r}")


def test_an_occlusion_of_the_whole_scan_and_a_reversed_one(write_scenario):
    whole = disturbance("occlusion", at_s=1.0, from_deg=-180.0, to_deg=180.0)
    assert load_scenario(write_scenario(extra=whole)).disturbances[0].sector == (-math.pi, math.pi)
    reversed_ = disturbance("occlusion", at_s=1.0, from_deg=10.0, to_deg=-10.0)
    refused(
        write_scenario(name="reversed", extra=reversed_),
        "disturbances[0].to_deg: expected an angle above from_deg, got -10.0",
    )


@pytest.mark.parametrize(
    ("at_s", "region", "count", "most", "clear_of"),
    [
        (1.0, "{ x = 1000.0, y = 0.0, length_m = 3.0, width_m = 2.0 }", 3, 0, "clear of the walls in the world's"),
        (1.0, "{ x = 10.0, y = 0.0, length_m = 3.0, width_m = 0.4 }", 3, 0, "clear of the walls in the world's"),
        # 1 m x 2.2 m of hallway holds at most 11 disjoint circles of radius 0.25 m (its area over one's).
        (0.0, "{ x = 0.5, y = 0.0, length_m = 1.0, width_m = 2.2 }", 40, 11, "clear of the walls and the car at"),
    ],
)
def test_a_crowd_without_room_in_its_region_is_refused(write_scenario, at_s, region, count, most, clear_of):
    path = write_scenario(extra=disturbance("crowd", at_s=at_s, count=count, radius_m=0.25, region=region))
    expected = f"disturbances[0].count: expected a crowd that fits in its region, got {count} people of radius_m = 0.25"
    message = refused(path, expected, clear_of)
    assert int(re.search(r"of whom (\d+) found room", message)[1]) <= most
    hallway = "{ x = 10.0, y = 0.0, length_m = 6.0, width_m = 2.2 }"
    room = write_scenario(name="room", extra=disturbance("crowd", at_s=at_s, count=3, region=hallway))
    assert load_scenario(room).disturbances[0].count == 3


# The disturbances' other cross-field check names both keys.


def test_a_disturbance_after_the_end_names_its_at_s_and_the_duration(write_scenario):
    path = write_scenario(extra=BRAKE + disturbance("brake", at_s=9.0))
    refused(path, "disturbances[1].at_s: a brake at 9.0 s starts after the run ends (duration_s = 3.0;")


def test_a_disturbance_after_the_last_physics_step_is_refused_and_one_on_it_is_not(write_scenario):
    # 3 s at 200 Hz: steps begin at 0, 0.005, ..., 2.995 s; a start at 2.999 s or 3 s would never begin.
    for at_s in (2.999, 3.0):
        path = write_scenario(extra=disturbance("kidnap", at_s=at_s, to=FREE))
        refused(path, f"disturbances[0].at_s: a kidnap at {at_s} s starts after the run ends", "begins at 2.995 s")
    last_step = write_scenario(name="last", extra=disturbance("kidnap", at_s=2.995, to=FREE))
    assert load_scenario(last_step).disturbances[0].start == 2.995


@pytest.mark.parametrize(
    ("make", "expected"),
    [
        (lambda path: path.mkdir(), "expected a TOML file, but it is a folder"),
        (lambda path: path.write_bytes(b'description = "caf\xe9"\n'), "not valid TOML: not UTF-8 text"),
    ],
)
def test_a_scenario_file_that_cannot_be_read_as_text_names_the_file(tmp_path, make, expected):
    path = tmp_path / "broken.toml"
    make(path)
    with pytest.raises(ScenarioError, match=expected) as caught:
        load_scenario(path)
    assert str(caught.value).startswith(f"{path}: ")


@pytest.mark.parametrize("control_hz", [1000.0, 30.0])
def test_a_driver_rate_the_physics_rate_does_not_divide_is_refused(write_scenario, control_hz):
    # A driver commands at most once a physics step (200 Hz): 1000 Hz ran at 200 Hz, 30 Hz at 200 / 7 = 28.6 Hz.
    path = write_scenario(extra=f"control_hz = {control_hz}\n")
    refused(path, "driver.control_hz: expected a rate that divides the physics rate (200 Hz)", f"got {control_hz}")


def test_a_driver_rate_that_divides_the_physics_rate_loads(write_scenario):
    scenario = load_scenario(write_scenario(extra="control_hz = 50.0\n"))
    assert scenario.sim.physics_steps_per_control(scenario.driver.control_hz) == 4
