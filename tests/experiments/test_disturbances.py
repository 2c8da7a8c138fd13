"""Disturbances on their own: what each does to commands, scans and the simulator, at the right times."""

from __future__ import annotations

import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from conftest import box_room

from experiments.disturbances import KINDS, clearance, disturbance_from_table
from experiments.drive import ScenarioDrive
from experiments.scenario import load_scenario, scenario_from_table
from experiments.tables import ScenarioError, TableReader
from racesim.lidar import LidarConfig
from racesim.messages import Collision, Odometry
from racesim.simulator import SimConfig, Simulator
from racesim.world import DarkSurface, FrictionPatch, Rectangle

SQUARE = {"x": 0.0, "y": 0.0, "length_m": 1.0, "width_m": 1.0}


def build(table):
    return disturbance_from_table(TableReader(table, "d.toml", "disturbances[0]"), 0)


def test_speed_and_steering_overrides():
    accelerate = build({"kind": "accelerate", "at_s": 2.0, "speed_mps": 6.0})
    assert (accelerate.start, accelerate.end) == (2.0, 3.0)
    assert accelerate.command(2.5, 3.0, 0.1) == (6.0, 0.1)
    assert build({"kind": "brake", "at_s": 1.0}).command(1.2, 3.0, -0.1) == (0.0, -0.1)
    turn = build({"kind": "sharp_turn", "at_s": 1.0, "steering_deg": 20.0})
    assert turn.command(1.1, 3.0, 0.0) == (3.0, pytest.approx(math.radians(20.0)))
    swerve = build({"kind": "swerve", "at_s": 1.0, "steering_deg": 10.0, "duration_s": 0.4, "speed_mps": 2.0})
    assert swerve.command(1.1, 3.0, 0.0) == (2.0, pytest.approx(math.radians(10.0)))
    assert swerve.command(1.2, 3.0, 0.0) == (2.0, pytest.approx(-math.radians(10.0)))


def test_occlusion_covers_its_sector_only():
    occlusion = build({"kind": "occlusion", "at_s": 0.0, "from_deg": -30.0, "to_deg": 30.0, "range_m": 0.2})
    angles = np.radians([-45.0, -30.0, 0.0, 30.0, 45.0])
    ranges = np.full(5, 5.0, dtype=np.float32)
    np.testing.assert_array_equal(occlusion.scan(ranges, angles), np.float32([5.0, 0.2, 0.2, 0.2, 5.0]))


def test_simulator_side_effects_begin_and_end():
    sim = SimpleNamespace(odometry_bias=(0.0, 0.0), lidar_blocked=False, obstacles={}, teleported=None)
    sim.add_obstacle = lambda o: sim.obstacles.__setitem__(o.name, o)
    sim.remove_obstacle = lambda name: sim.obstacles.pop(name)
    sim.teleport = lambda pose: setattr(sim, "teleported", pose)
    run = SimpleNamespace(sim=sim)
    slip = build({"kind": "odometry_bias", "at_s": 1.0, "speed_scale": 0.1, "steering_offset_deg": 2.0})
    slip.begin(run)
    assert sim.odometry_bias == (0.1, pytest.approx(math.radians(2.0)))
    slip.finish(run)
    assert sim.odometry_bias == (0.0, 0.0)
    assert build({"kind": "wheel_slip", "at_s": 1.0}).speed_scale == 0.3
    dropout = build({"kind": "lidar_dropout", "at_s": 1.0})
    dropout.begin(run)
    assert sim.lidar_blocked
    dropout.finish(run)
    assert not sim.lidar_blocked
    box = build({"kind": "obstacle", "at_s": 1.0, "pose": {"x": 1.0, "y": 2.0}, "length_m": 1.0, "width_m": 0.5})
    box.begin(run)
    assert sim.obstacles["obstacle0"].size == (1.0, 0.5)
    box.finish(run)
    assert sim.obstacles == {}
    build({"kind": "kidnap", "at_s": 1.0, "to": {"x": 3.0, "y": 4.0, "theta_deg": 90.0}}).begin(run)
    assert sim.teleported == (3.0, 4.0, pytest.approx(math.pi / 2))


def test_reinitialize_uses_the_truth_unless_given_a_pose():
    calls = []
    run = SimpleNamespace(
        reinitialize=lambda pose, std: calls.append((list(pose), std)),
        truth=lambda: np.array([1.0, 2.0, 0.5]),
    )
    build({"kind": "reinitialize", "at_s": 1.0, "position_std_m": 0.3}).begin(run)
    build({"kind": "reinitialize", "at_s": 1.0, "pose": {"x": 0.0, "y": 0.0}}).begin(run)
    assert calls[0] == ([1.0, 2.0, 0.5], (0.3, 0.3, pytest.approx(math.radians(5.0))))
    assert calls[1][0] == [0.0, 0.0, 0.0]


def test_stuck_drives_on_then_backs_out():
    stuck = build({"kind": "stuck", "at_s": 2.0, "steering_deg": 5.0, "approach_s": 1.5, "duration_s": 3.0})
    assert (stuck.start, stuck.end, stuck.pinned_window) == (2.0, 2.0 + 1.5 + 3.0 + 1.0, (3.5, 6.5))
    assert stuck.command(2.1, 3.0, -0.2) == (2.0, pytest.approx(math.radians(5.0)))  # approaching
    assert stuck.command(6.4, 3.0, -0.2) == (2.0, pytest.approx(math.radians(5.0)))  # pinned
    assert stuck.command(6.5, 3.0, -0.2) == (-1.0, 0.0)  # backing out
    defaults = build({"kind": "stuck", "at_s": 0.0})
    assert (defaults.speed, defaults.approach, defaults.pinned, defaults.reverse_speed) == (2.0, 1.0, 5.0, 1.0)
    assert defaults.end == 7.0


def test_a_stuck_car_stands_while_its_odometry_drives_on_then_gets_free():
    # On the project's map: east along the south hallway into the end wall of its south-east corner (x = 28.1 m),
    # reached 1.5 s in; pinned until 3 s, backed out until 4.5 s, then the driver turns north up the east hallway.
    table = {
        "map": "basement_loop",
        "duration_s": 6.0,
        "start": {"x": 25.0, "y": 0.0},
        "driver": {"kind": "pure_pursuit", "speed_mps": 1.5, "loop": False, "waypoints": [[25, 0], [27, 0], [27, 10]]},
        "disturbances": [{"kind": "stuck", "at_s": 0.0, "approach_s": 2.0, "duration_s": 1.0, "reverse_s": 1.5}],
    }
    drive = ScenarioDrive(scenario_from_table(table), sim_seed=0)
    (stuck,) = drive.scenario.disturbances
    pinned, after, collisions = [], [], []
    for _ in range(drive.steps):
        for event in drive.step():
            truth = drive.sim.ground_truth()
            if isinstance(event, Odometry) and stuck.pinned_window[0] <= event.stamp <= stuck.pinned_window[1]:
                pinned.append((np.hypot(*truth.velocity[:2]), event.vx))
            elif isinstance(event, Odometry) and event.stamp > stuck.end:
                after.append(truth.pose)
            elif isinstance(event, Collision):
                collisions.append(event)
    drive.close()
    pinned = np.array(pinned)
    assert len(pinned) >= 50 and pinned[:, 0].max() < 0.1  # stands still for the whole 1 s window, 2.00-3.00 s
    assert pinned[:, 1].min() > 1.9  # while the VESC reports the wheels at the 2 m/s commanded
    assert [c.position[0] for c in collisions] == [pytest.approx(28.1, abs=0.02)]  # one contact: the end wall
    assert after[-1][1] - after[0][1] > 1.0  # free again: 1.5 s later the car drives north


def test_the_shipped_stuck_scenario_pins_the_car_for_its_five_seconds(stata_map):
    scenario = load_scenario(Path(__file__).resolve().parents[2] / "scenarios" / "stata_stuck.toml")
    (stuck,) = scenario.disturbances
    assert stuck.pinned_window == (4.75, 9.75)
    drive = ScenarioDrive(scenario, sim_seed=0)
    speeds, vesc, free = [], [], []
    for _ in range(drive.steps):
        for event in drive.step():
            if isinstance(event, Odometry):
                truth = drive.sim.ground_truth()
                if stuck.pinned_window[0] <= event.stamp <= stuck.pinned_window[1]:
                    speeds.append(np.hypot(*truth.velocity[:2]))
                    vesc.append(event.vx)
                elif event.stamp > stuck.end:
                    free.append(truth.pose[:2])
    drive.close()
    assert len(speeds) >= 250 and max(speeds) < 0.1 and min(vesc) > 1.9  # 50 Hz over the 5 s
    assert np.hypot(*(free[-1] - free[0])) > 10.0  # then on south and east


def test_surface_changes_lie_in_the_world_while_active():
    world = SimpleNamespace(friction_patches={}, dark_surfaces={})
    run = SimpleNamespace(sim=SimpleNamespace(world=world))
    wet = build({"kind": "low_traction", "at_s": 1.0, "region": {"x": 1.0, "y": 2.0, "length_m": 3.0, "width_m": 2.0}})
    assert wet.duration == math.inf
    wet.begin(run)
    assert world.friction_patches == {"low_traction0": FrictionPatch(Rectangle(1.0, 2.0, 3.0, 2.0), 0.2)}
    wet.finish(run)
    assert world.friction_patches == {}
    region = {"x": 0.0, "y": 0.0, "length_m": 1.0, "width_m": 1.0, "theta_deg": 90.0}
    dark = build({"kind": "dark_surface", "at_s": 0.0, "duration_s": 2.0, "region": region})
    dark.begin(run)
    assert world.dark_surfaces == {"dark_surface0": DarkSurface(3.3, Rectangle(0.0, 0.0, 1.0, 1.0, math.pi / 2))}
    dark.finish(run)
    assert world.dark_surfaces == {}
    # Without a region every wall is dark; the default range is a third of the lidar's range_max.
    everywhere = disturbance_from_table(TableReader({"kind": "dark_surface", "at_s": 0.0}, "d.toml"), 0, 30.0)
    assert everywhere.surface == DarkSurface(9.9, None)


def test_a_dark_stretch_of_walls_blanks_the_far_beams():
    room = box_room(10.0)
    noise_free = LidarConfig(sigma_hit_m=0.0, p_short=0.0, p_dropout=0.0, p_random=0.0)
    sim = Simulator(room, SimConfig(lidar=noise_free), start_pose=(-0.275, 0.0, 0.0))  # the laser at (0, 0)
    run = SimpleNamespace(sim=sim)
    region = {"x": 5.0, "y": 0.0, "length_m": 1.0, "width_m": 10.0}
    dark = build({"kind": "dark_surface", "at_s": 0.0, "max_range_m": 4.0, "region": region})
    before = sim.scan().ranges
    dark.begin(run)
    during = sim.scan().ranges
    dark.finish(run)
    sim.close()
    # The east wall's face at x = 5 m, seen half a cell deeper; beams hitting it beyond 4 m (all but the walls'
    # corners, 45 degrees off, which hit at 7.1 m) go blank, the others keep their 5.025 m and more.
    angles = np.radians(np.linspace(-135.0, 135.0, 1081))
    on_east = np.abs(angles) < math.radians(45.0) - 1e-3
    assert before[540] == pytest.approx(5.025, abs=1e-5) and np.all(np.isfinite(before))
    assert np.all(np.isposinf(during[on_east]))
    np.testing.assert_array_equal(during[~on_east], before[~on_east])


def test_a_crowd_walks_in_its_region_in_free_space_out_of_the_cars_way():
    grid = box_room(8.0)
    occupied = grid.occupied.copy()
    occupied[70:90, 100:110] = True  # a 1 m x 0.5 m pillar at x in [1, 1.5], y in [-0.5, 0.5], in the region
    grid = type(grid)(occupied, grid.known, grid.resolution, grid.origin)
    noise_free = LidarConfig(sigma_hit_m=0.0, p_short=0.0, p_dropout=0.0, p_random=0.0)
    sim = Simulator(grid, SimConfig(lidar=noise_free), start_pose=(-3.0, 1.5, 0.0))
    empty = sim.scan().ranges
    run = SimpleNamespace(sim=sim, rng=np.random.default_rng(3))
    table = {"kind": "crowd", "at_s": 0.0, "count": 5, "region": {"x": 0.5, "y": 0.0, "length_m": 5.0, "width_m": 4.0}}
    crowd = build(table)
    crowd.begin(run)

    def positions():
        return np.array([sim.world.obstacle_poses()[p][:2] for p in crowd.people])

    # The lidar sees people where the empty room showed walls: each shortened beam ends on a person's rim.
    ranges = sim.scan().ranges
    shorter = ranges < empty - 0.01
    x, y, theta = sim.laser_pose()
    angles = theta + np.radians(np.linspace(-135.0, 135.0, 1081))[shorter]
    ends = np.column_stack([x + ranges[shorter] * np.cos(angles), y + ranges[shorter] * np.sin(angles)])
    to_centres = np.hypot(*(ends[:, None, :] - positions()[None]).transpose(2, 0, 1)).min(axis=1)
    assert shorter.sum() > 10 and np.abs(to_centres - crowd.radius).max() < 1e-4
    circle = np.column_stack([np.cos(np.linspace(0, 2 * np.pi, 32)), np.sin(np.linspace(0, 2 * np.pi, 32))])
    sim.command(1.5, 0.0)  # the car drives east through the crowd along y = 1.5
    for _ in range(800):
        crowd.update(run, sim.time)
        sim.step()
        now = positions()
        assert crowd.region.contains(now, margin=crowd.radius - 1e-9).all()
        rims = (now[:, None, :] + crowd.radius * circle[None]).reshape(-1, 2)
        assert grid.is_free(rims).all() and (clearance(grid, now) > crowd.radius).all()
    speeds = np.hypot(*np.array(list(sim.world.obstacle_velocities().values())).T)
    assert set(np.round(speeds, 9)) <= {0.0, 1.2}
    assert not sim.collisions  # they stepped out of the car's way
    assert sim.ground_truth().pose[0] > 0.5  # and it drove through
    crowd.finish(run)
    assert sim.world.obstacles == {}
    sim.close()


@pytest.mark.parametrize(("width", "placed"), [(0.5, 1), (0.4, 0)])
def test_a_crowd_too_many_for_its_region_places_those_that_fit_and_warns(width, placed):
    # Radius 0.25 m in a region 1 m long: the centres lie on a segment 0.5 m long (width 0.5 m) or nowhere
    # (width 0.4 m), and two people need more than 0.5 m between centres, so one fits, or none.
    sim = Simulator(box_room(8.0), start_pose=(-3.0, 1.5, 0.0))
    said = []
    run = SimpleNamespace(sim=sim, rng=np.random.default_rng(3), warn=said.append)
    region = {"x": 1.0, "y": -1.0, "length_m": 1.0, "width_m": width}
    crowd = build({"kind": "crowd", "at_s": 0.0, "count": 3, "radius_m": 0.25, "region": region})
    crowd.begin(run)
    assert sorted(sim.world.obstacles) == crowd.people[:placed]
    (message,) = said
    assert message.startswith(f"crowd crowd0: room for only {placed} of its 3 people of radius 0.25 m in Rectangle(")
    for _ in range(40):
        crowd.update(run, sim.time)
        sim.step()
    if placed:
        x, y, _ = sim.world.obstacle_poses()["crowd0.0"]
        assert abs(x - 1.0) <= 0.25 + 1e-9 and y == pytest.approx(-1.0)
    crowd.finish(run)
    assert sim.world.obstacles == {}
    sim.close()


def test_a_crowd_is_the_same_for_the_same_run_seed():
    table = {
        "map": "basement_loop",
        "duration_s": 1.0,
        "start": {"x": 0.0, "y": 0.0},
        "driver": {"kind": "pure_pursuit", "loop": False, "waypoints": [[0, 0], [25, 0]]},
        "disturbances": [
            {"kind": "crowd", "at_s": 0.0, "region": {"x": 6.0, "y": 0.0, "length_m": 6.0, "width_m": 2.2}}
        ],
    }
    scenario = scenario_from_table(table)

    def walk(seed):
        drive = ScenarioDrive(scenario, sim_seed=seed)
        for _ in range(drive.steps):
            drive.step()
        poses = drive.sim.world.obstacle_poses()
        drive.close()
        return np.array([poses[p] for p in scenario.disturbances[0].people])

    first = walk(7)
    np.testing.assert_array_equal(first, walk(7))
    assert not np.allclose(first, walk(8))


@pytest.mark.parametrize(
    ("table", "message"),
    [
        ({"kind": "obstacle", "at_s": 1.0, "pose": {"x": 0.0, "y": 0.0}}, "either radius_m"),
        ({"kind": "occlusion", "at_s": 1.0, "from_deg": 10.0, "to_deg": -10.0}, "to_deg: expected an angle above"),
        ({"kind": "brake", "at_s": -1.0}, "at_s: expected a number >= 0.0"),
        ({"kind": "brake", "at_s": 1.0, "speed": 2.0}, r"unknown key\(s\) \['speed'\]"),
        ({"kind": "kidnap", "at_s": 1.0, "to": {"x": 1.0}}, r"to.y: required key is missing"),
        ({"kind": "stuck", "at_s": 1.0, "speed_mps": -1.0}, r"speed_mps: expected a positive number"),
        ({"kind": "stuck", "at_s": 1.0, "pinned_s": 2.0}, r"unknown key\(s\) \['pinned_s'\]"),
        ({"kind": "low_traction", "at_s": 1.0}, r"disturbances\[0\].region.x: required key is missing"),
        (
            {"kind": "low_traction", "at_s": 1.0, "region": {"x": 0, "y": 0, "length_m": 0.0, "width_m": 1.0}},
            r"region.length_m: expected a positive number",
        ),
        (
            {"kind": "dark_surface", "at_s": 0.0, "region": {"x": 0, "y": 0, "length_m": 1, "width_m": 1, "yaw": 1}},
            r"unknown key\(s\) \['yaw'\] in disturbances\[0\].region",
        ),
        ({"kind": "dark_surface", "at_s": 0.0, "max_range_m": 0.0}, r"max_range_m: expected a positive number"),
        ({"kind": "crowd", "at_s": 0.0, "region": SQUARE, "count": 0}, r"count: expected an integer >= 1"),
        ({"kind": "crowd", "at_s": 0.0, "region": SQUARE, "count": 2.5}, r"count: expected an integer"),
        ({"kind": "crowd", "at_s": 0.0, "region": SQUARE, "radius_m": -0.2}, r"radius_m: expected a positive"),
    ],
)
def test_bad_disturbances_are_explained(table, message):
    with pytest.raises(ScenarioError, match=message):
        build(table)


def test_every_kind_is_documented():
    import experiments.disturbances as module

    for kind in KINDS:
        assert f"``{kind}``" in module.__doc__
