"""Scenarios: declarative TOML files that say what one experiment runs, read strictly into frozen dataclasses.

A scenario file (``scenarios/*.toml``) has these parts; every key is optional unless marked, and an unknown key or a
wrong type is an error naming the file, the key and what was expected.

.. code-block:: toml

    name = "default"                 # default: the file's stem
    description = "..."
    map = "basement_loop"            # required: a map name on the search path, or a YAML path (relative to the file)
    duration_s = 60.0                # required
    seed = 0                         # the run's seed when none is given on the command line

    [start]                          # required: the true start pose of base_link
    x = 0.0
    y = 0.0
    theta_deg = 0.0

    [initial_estimate]               # what the filter is told at the start
    mode = "pose"                    # "pose" (a cloud around start + offset) or "global" (uniform over free space)
    offset = { x = 0.0, y = 0.0, theta_deg = 0.0 }   # error of the initial estimate, map frame
    position_std_m = 0.1
    heading_std_deg = 5.7

    [sim]                            # racesim.simulator.SimConfig: physics_hz
    [car]                            # preset = "rss" | "f1tenth", then any racesim.car.CarParams field (SI units)
    [lidar]                          # any racesim.lidar.LidarConfig field (SI units)
    [vesc]                           # any racesim.vesc.VescConfig field (SI units)
    [filter]                         # any localization.config.FilterConfig setting by its flat name (see the
                                     # README's table for each one's unit); the filter's defaults when omitted,
                                     # except lidar_offset_x, body_front and body_rear, which default
                                     # to the car's lidar mount and body;
                                     # preset = "rss_lab" starts from the lab's own filter instead

    [driver]                         # required
    kind = "pure_pursuit"            # pure_pursuit | wall_follower | scripted (see experiments.drivers)
    steer_on = "truth"               # the pose the driver steers on: "truth" or "estimate"
    control_hz = 40.0
    # ... the driver's own keys

    [recording]
    particle_snapshot_hz = 5.0       # particle clouds saved for the trajectory figure and the animation
    particle_snapshot_count = 200    # at most this many particles per snapshot

    [[disturbances]]                 # any number, see experiments.disturbances
    kind = "accelerate"
    at_s = 12.0

    [world]                          # the world the simulator builds, when it is not the filter's map
    map = "stata_basement"           # its map (name or YAML path, as the top-level map); default: the filter's
    [[world.edits]]                  # any number, applied in order to the world's grid before its walls are traced
    kind = "fill"                    # "fill": the cells whose centres lie in the rectangle become occupied (a closed
    x = -20.3                        # door, a box); "clear": they become free (an opened door, a removed box)
    y = 30.0                         # the rectangle's centre, map frame, m
    length_m = 0.5                   # its side along theta_deg, m
    width_m = 0.5                    # its side across, m
    theta_deg = 0.0
    [[world.edits]]
    kind = "shift_walls"             # a seeded random set of wall pieces totalling `fraction` of the wall length
    fraction = 0.1                   # (0 to 1), cut in pieces of at most piece_m (1.0 m), each moved shift_m along
    shift_m = 0.3                    # its normal: into the free space if positive, back if negative (whole cells)
    seed = 0                         # the same world whatever the run's seed

:func:`load_scenario` reads a file; :func:`scenario_from_table` reads a table (a sweep's base scenario with its
grid values applied); :attr:`Scenario.table` is the resolved table (every default filled in), written next to each
run as ``scenario.resolved.toml``. The top-level ``map`` is the filter's; the simulator's walls and lidar use
``world.map`` with its edits (:attr:`Scenario.world`), so that the world can differ from what the filter knows.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field
from pathlib import Path

import tomli_w

from experiments.disturbances import disturbance_from_table, rectangle_from_table
from experiments.drivers import DRIVERS
from experiments.tables import (
    REQUIRED,
    ScenarioError,
    TableReader,
    dataclass_from_table,
    read_toml,
    values_from_table,
)
from localization.config import PRESETS, FilterConfig
from localization.map_search import MapNotFoundError, find_map
from racesim.car import CAR_PRESETS
from racesim.lidar import LidarConfig
from racesim.simulator import SimConfig
from racesim.vesc import VescConfig
from racesim.world_edits import REGION_EDIT_KINDS, RegionEdit, WallShift

STEER_ON = ("truth", "estimate")


@dataclass(frozen=True)
class InitialEstimate:
    """How the filter is initialised.

    Attributes
    ----------
    mode : str
        ``"pose"``: a Gaussian cloud around the start pose plus ``offset``; ``"global"``: uniform over free space.
    offset : tuple of 3 float
        Error of the initial estimate in the map frame, m and rad.
    std : tuple of 3 float
        Standard deviations of the cloud in x, y, theta, m and rad.
    """

    mode: str = "pose"
    offset: tuple = (0.0, 0.0, 0.0)
    std: tuple = (0.1, 0.1, 0.1)


@dataclass(frozen=True)
class DriverSpec:
    """The driver: its settings (one of the classes in :data:`experiments.drivers.DRIVERS`), pose source, rate."""

    kind: str
    settings: object
    steer_on: str = "truth"
    control_hz: float = 40.0


@dataclass(frozen=True)
class Recording:
    """What a run keeps besides its time series: particle snapshots at ``particle_snapshot_hz``."""

    particle_snapshot_hz: float = 5.0
    particle_snapshot_count: int = 200


@dataclass(frozen=True)
class WorldSpec:
    """The world the simulator builds: a map, and edits that make it differ from the filter's.

    Attributes
    ----------
    map_path : pathlib.Path
        The world's map YAML file (the filter's unless the ``[world]`` section names another).
    edits : tuple
        :class:`~racesim.world_edits.RegionEdit` and :class:`~racesim.world_edits.WallShift` edits, in order.
    """

    map_path: Path
    edits: tuple = ()


@dataclass(frozen=True)
class Scenario:
    """One experiment, read from a scenario file.

    Attributes
    ----------
    name, description : str
    map_path : pathlib.Path
        The filter's map YAML file.
    world : WorldSpec
        The simulated world's map and its edits.
    duration : float
        s.
    seed : int
    start_pose : tuple of 3 float
        m, rad.
    initial_estimate : InitialEstimate
    sim : racesim.simulator.SimConfig
    filter : localization.config.FilterConfig
    driver : DriverSpec
    disturbances : tuple of experiments.disturbances.Disturbance
        In order of start time.
    recording : Recording
    table : dict
        The resolved table: the file with every default filled in (map as its resolved path).
    source : str
        Where the scenario came from.
    """

    name: str
    description: str
    map_path: Path
    world: WorldSpec
    duration: float
    seed: int
    start_pose: tuple
    initial_estimate: InitialEstimate
    sim: SimConfig
    filter: FilterConfig
    driver: DriverSpec
    disturbances: tuple
    recording: Recording
    table: dict = field(compare=False, repr=False)
    source: str = field(default="<table>", compare=False)

    def resolved_toml(self):
        """The resolved table as TOML text."""
        return tomli_w.dumps(self.table)


def load_scenario(path, map_override=None):
    """Read a scenario file; ``map_override`` (a name or path) replaces its ``map``.

    Raises
    ------
    ScenarioError
        For a missing or malformed file, naming the file, the key and what was expected.
    """
    path = Path(path)
    table = read_toml(path)
    if map_override is not None:
        table = {**table, "map": str(Path(map_override).resolve()) if Path(map_override).exists() else map_override}
    return scenario_from_table(table, source=str(path), base_dir=path.parent, default_name=path.stem)


def _resolve_map(reader, base_dir, default=REQUIRED):
    value = reader.string("map", default)
    candidate = Path(value)
    if candidate.suffix in (".yaml", ".yml") or len(candidate.parts) > 1:
        candidate = candidate if candidate.is_absolute() else Path(base_dir) / candidate
        if not candidate.is_file():
            raise ScenarioError(f"{reader.source}: {reader.key_path('map')}: no map file {candidate}")
        found = candidate.resolve()
    else:
        try:
            found = find_map(value).resolve()  # resolved as a path is, so that the resolved table reads the same
        except MapNotFoundError as exc:
            raise ScenarioError(f"{reader.source}: {reader.key_path('map')}: {exc}") from None
    reader.resolved["map"] = str(found)
    return found


def _world(reader, base_dir, filter_map):
    """The ``[world]`` section: the world's map (default: the filter's) and its ``[[world.edits]]``."""
    map_path = _resolve_map(reader, base_dir, default=str(filter_map))
    edits = tuple(_world_edit(edit) for edit in reader.tables("edits"))
    reader.finish()
    return WorldSpec(map_path, edits)


def _world_edit(reader):
    kind = reader.string("kind", choices=(*REGION_EDIT_KINDS, "shift_walls"))
    if kind == "shift_walls":
        fraction = reader.number("fraction", minimum=0.0)
        if fraction > 1.0:
            reader.fail("fraction", "a share of the wall length, from 0 to 1", fraction)
        shift = reader.number("shift_m")
        if shift == 0.0:
            reader.fail("shift_m", "a non-zero distance (positive: into the free space, negative: back)", shift)
        seed = reader.integer("seed", 0, minimum=0)
        edit = WallShift(fraction, shift, seed, reader.number("piece_m", WallShift.piece, positive=True))
    else:
        edit = RegionEdit(kind, rectangle_from_table(reader))
    reader.finish()
    return edit


def _initial_estimate(reader):
    mode = reader.string("mode", "pose", choices=("pose", "global"))
    offset = reader.pose("offset", (0.0, 0.0, 0.0))
    position_std = reader.number("position_std_m", 0.1, minimum=0.0)
    heading_std = math.radians(reader.number("heading_std_deg", math.degrees(0.1), minimum=0.0))
    reader.finish()
    return InitialEstimate(mode, offset, (position_std, position_std, heading_std))


def _sim_config(top):
    sim = top.section("sim")
    physics_hz = sim.number("physics_hz", SimConfig.physics_hz)
    sim.finish()
    car_section = top.section("car")
    preset = car_section.string("preset", "rss", choices=tuple(CAR_PRESETS))
    car = dataclass_from_table(CAR_PRESETS[preset], car_section)
    lidar = dataclass_from_table(LidarConfig(), top.section("lidar"))
    vesc = dataclass_from_table(VescConfig(), top.section("vesc"))
    try:
        return SimConfig(physics_hz=physics_hz, car=car, lidar=lidar, vesc=vesc)
    except ValueError as exc:
        raise ScenarioError(f"{top.source}: sim: {exc}") from None


def _filter_config(reader, sim):
    """The ``[filter]`` section; the filter's lidar offset is the car's lidar mount and its body's front and back
    are the car's, unless the section sets them.

    A ``preset`` key (:data:`localization.config.PRESETS`) sets the defaults the section's other keys change.
    """
    source = f"{reader.source}: {reader.prefix}"
    preset = reader.string("preset", None, choices=tuple(PRESETS))
    try:
        base = FilterConfig() if preset is None else FilterConfig.preset(preset, source)
        car = sim.car
        defaults = {
            **base.flat(),
            "lidar_offset_x": sim.lidar.offset_x,
            "body_front": car.body_ahead_of_rear_axle + car.length / 2,
            "body_rear": max(car.length / 2 - car.body_ahead_of_rear_axle, 0.0),
        }
        values = values_from_table(defaults, reader)
        return FilterConfig.from_mapping(values, source=source)
    except ValueError as exc:
        raise ScenarioError(str(exc)) from None


def _driver(reader, base_dir, car):
    kind = reader.string("kind", choices=tuple(DRIVERS))
    steer_on = reader.string("steer_on", "truth", choices=STEER_ON)
    control_hz = reader.number("control_hz", 40.0, positive=True)
    settings = DRIVERS[kind][0].from_table(reader, base_dir)
    reader.finish()
    return DriverSpec(kind, settings, steer_on, control_hz)


def scenario_from_table(table, source="<table>", base_dir=".", default_name="scenario"):
    """Build a Scenario from a parsed TOML table (see the module docstring); raises ScenarioError."""
    top = TableReader(copy.deepcopy(table), source)
    name = top.string("name", default_name)
    description = top.string("description", "")
    map_path = _resolve_map(top, base_dir)
    duration = top.number("duration_s", positive=True)
    seed = top.integer("seed", 0, minimum=0)
    start = top.section("start")
    start_pose = (start.number("x"), start.number("y"), math.radians(start.number("theta_deg", 0.0)))
    start.finish()
    initial = _initial_estimate(top.section("initial_estimate"))
    sim = _sim_config(top)
    filter_config = _filter_config(top.section("filter"), sim)
    driver = _driver(top.section("driver"), base_dir, sim.car)
    recording_section = top.section("recording")
    recording = Recording(
        recording_section.number("particle_snapshot_hz", Recording.particle_snapshot_hz, minimum=0.0),
        recording_section.integer("particle_snapshot_count", Recording.particle_snapshot_count, minimum=1),
    )
    recording_section.finish()
    disturbances = [
        disturbance_from_table(d, i, lidar_range_max=sim.lidar.range_max)
        for i, d in enumerate(top.tables("disturbances"))
    ]
    world = _world(top.section("world"), base_dir, map_path)
    top.finish()
    for item in disturbances:
        if item.start > duration:
            raise ScenarioError(
                f"{source}: disturbances: a {item.kind} at {item.start} s starts after the run ends ({duration} s)"
            )
    return Scenario(
        name=name,
        description=description,
        map_path=map_path,
        world=world,
        duration=duration,
        seed=seed,
        start_pose=start_pose,
        initial_estimate=initial,
        sim=sim,
        filter=filter_config,
        driver=driver,
        disturbances=tuple(sorted(disturbances, key=lambda d: d.start)),
        recording=recording,
        table=top.resolved,
        source=source,
    )
