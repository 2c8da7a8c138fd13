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
    control_hz = 40.0                # commands per second; must divide sim.physics_hz
    # ... the driver's own keys

    [recording]
    particle_snapshot_hz = 5.0       # particle clouds saved for the trajectory figure and the animation (> 0)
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

Reading a scenario also loads its maps (as the run will: :func:`experiments.drive.load_world_map`, cached) and
refuses, before anything is simulated, what would fail or mean nothing later. In the world: a start pose or a
kidnap's ``to`` that puts the car's body in a wall or off the map, an obstacle whose centre is not in a free cell
or that appears on the car at the start, two obstacles (or people of crowds) of one name, a crowd whose region has
no room for its people (a trial placement, :data:`CROWD_TRIAL_SEED`, clear of the walls and, for a crowd at
``at_s = 0``, of the car). In the filter's map: an initial estimate or a ``reinitialize`` pose that is not in a
free cell (what the filter is told is a place the car could be), a waypoint in a wall (the route is drawn on the
filter's map; a world edit across it is an experiment). Also refused: more beams per particle than the lidar has in
the field of view the filter scores, a lidar of more than :data:`LIDAR_BEAM_LIMIT` beams, particle snapshots that
would outgrow :data:`PARTICLE_SNAPSHOT_LIMIT_MB`, and a disturbance that starts after the run's last physics step
begins (``duration_s`` less one step: it would never happen, yet the metrics would count it). A waypoint segment
that crosses a wall is a :class:`ScenarioWarning`: the car will drive into it, which a collision experiment may want.
"""

from __future__ import annotations

import copy
import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import tomli_w

from experiments.disturbances import (
    Crowd,
    Kidnap,
    ObstacleAppears,
    Reinitialize,
    disturbance_from_table,
    place_people,
    rectangle_from_table,
)
from experiments.drive import EPSILON_S, load_world_map, physics_steps
from experiments.drivers import DRIVERS, PurePursuitSettings
from experiments.tables import (
    REQUIRED,
    ScenarioError,
    ScenarioWarning,
    TableReader,
    dataclass_from_table,
    read_toml,
    values_from_table,
)
from localization.config import PRESETS, FilterConfig
from localization.map import MapFileError, OccupancyGrid
from localization.map_search import MapNotFoundError, find_map
from racesim.car import CAR_PRESETS
from racesim.lidar import LidarConfig
from racesim.simulator import SimConfig
from racesim.vesc import VescConfig
from racesim.world import Rectangle, box_polygon, footprint_is_free
from racesim.world_edits import REGION_EDIT_KINDS, RegionEdit, WallShift

STEER_ON = ("truth", "estimate")

PARTICLE_SNAPSHOT_LIMIT_MB = 1000.0
"""The most memory a run's particle snapshots may take, MB: a run holds them all until it ends, so a
``[recording]`` whose snapshots would take more is refused when the scenario is read, not met at the run's end."""

SNAPSHOT_BYTES_PER_PARTICLE = 3 * 4
"""A snapshot keeps each particle as three float32."""

CROWD_TRIAL_SEED = 0
"""Seed of the trial placement that checks a crowd's region has room for its people; the run places them anew from
its own disturbance stream, and should the region be full sooner, leaves the rest out with a warning."""

LIDAR_BEAM_LIMIT = 100_000
"""The most beams a scenario's simulated lidar may have: about 90 times the 1081 of the UST-10LX and the UST-30LX,
already 4 million rays a second to cast at 40 Hz; more is a slip of the keyboard, not a lidar."""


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


def _recording(reader, duration, lidar):
    """The ``[recording]`` section; refused if the snapshots of a ``duration`` s run would outgrow
    :data:`PARTICLE_SNAPSHOT_LIMIT_MB` (a snapshot is taken at most once per scan)."""
    rate = reader.number("particle_snapshot_hz", Recording.particle_snapshot_hz, positive=True)
    count = reader.integer("particle_snapshot_count", Recording.particle_snapshot_count, minimum=1)
    reader.finish()
    snapshots = math.floor(duration * min(rate, lidar.rate_hz)) + 1
    size = snapshots * count * SNAPSHOT_BYTES_PER_PARTICLE  # an int: a count of any size cannot overflow it
    if size > PARTICLE_SNAPSHOT_LIMIT_MB * 1e6:
        reader.fail(
            "particle_snapshot_count",
            f"snapshots within {PARTICLE_SNAPSHOT_LIMIT_MB:g} MB, not {snapshots} snapshots of {count} particles "
            f"({size // 10**6} MB at particle_snapshot_hz = {rate:g} over duration_s = {duration:g})",
            count,
        )
    return Recording(rate, count)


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
    if lidar.num_beams > LIDAR_BEAM_LIMIT:
        raise ScenarioError(
            f"{top.source}: lidar.num_beams: expected at most {LIDAR_BEAM_LIMIT} beams, got {lidar.num_beams}"
        )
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
    try:
        sim.physics_steps_per_control(driver.control_hz)
    except ValueError as exc:
        raise ScenarioError(f"{source}: driver.{exc} (sim.physics_hz = {sim.physics_hz:g})") from None
    recording = _recording(top.section("recording"), duration, sim.lidar)
    disturbances = [
        disturbance_from_table(d, i, lidar_range_max=sim.lidar.range_max)
        for i, d in enumerate(top.tables("disturbances"))
    ]
    world = _world(top.section("world"), base_dir, map_path)
    top.finish()
    last_step_s = (physics_steps(duration, sim.physics_hz) - 1) / sim.physics_hz
    for i, item in enumerate(disturbances):
        if item.start > last_step_s + EPSILON_S:
            raise ScenarioError(
                f"{source}: disturbances[{i}].at_s: a {item.kind} at {item.start} s starts after the run ends "
                f"(duration_s = {duration}; its last physics step begins at {last_step_s:g} s at sim.physics_hz = "
                f"{sim.physics_hz:g}): it would never happen"
            )
    scan_period_s = 1.0 / sim.lidar.rate_hz
    if duration < scan_period_s:
        raise ScenarioError(
            f"{source}: duration_s: expected at least one lidar scan period ({scan_period_s:g} s at "
            f"{sim.lidar.rate_hz:g} Hz), got {duration:g}: the run would have no scan to measure"
        )
    _check_beams(source, filter_config, sim.lidar)
    known = _Map(_map_grid(source, "map", map_path), f"the filter's map (map = {map_path})")
    edited = ", with the world.edits" if world.edits else ""
    real = _Map(_world_grid(source, world), f"the world's map (world.map = {world.map_path}{edited})")
    _check_car_pose(source, "start", real, sim.car, start_pose)
    if initial.mode == "pose":
        guess = np.add(start_pose, initial.offset)
        _check_guess(source, "initial_estimate.offset", known, guess, "the start pose plus the offset ")
    _check_route(source, top.resolved["driver"], known, driver.settings)
    for i, item in enumerate(disturbances):
        _check_disturbance(source, f"disturbances[{i}]", known, real, sim.car, start_pose, item)
    _check_obstacle_names(source, disturbances)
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


def _map_grid(source, key, map_path):
    """The grid of a scenario's map, as the run loads it; ScenarioError naming ``key`` for one that cannot be used."""
    try:
        return load_world_map(map_path)[0]
    except MapFileError as exc:
        raise ScenarioError(f"{source}: {key}: {exc}") from None


def _world_grid(source, world):
    """The world's grid with its edits applied, as the run builds it; an edit that fails is named by its key."""
    grid = _map_grid(source, "world.map", world.map_path)
    try:
        return load_world_map(world.map_path, world.edits)[0]
    except ValueError:
        for i, edit in enumerate(world.edits):  # the error does not say which edit: apply them one by one
            try:
                grid = edit.apply(grid)
            except ValueError as exc:
                raise ScenarioError(f"{source}: world.edits[{i}]: {exc}") from None
        raise


def _pose_text(pose):
    return f"x = {pose[0]:g} m, y = {pose[1]:g} m, theta_deg = {math.degrees(pose[2]):g}"


@dataclass(frozen=True)
class _Map:
    """A grid a scenario's poses are checked in, and how a message names it."""

    grid: OccupancyGrid
    label: str

    def where(self, points):
        """Where points ``(N, 2)`` that are not all in free cells are: off the map, or else inside a wall."""
        cells = self.grid.world_to_grid(np.atleast_2d(points))
        inside = np.all((cells >= 0) & (cells < [self.grid.width, self.grid.height]), axis=-1)  # NaN: outside
        return f"inside a wall of {self.label}" if inside.all() else f"off {self.label}"


def _car_body(car, pose):
    """The car's body at base_link pose ``pose`` (m, rad) as a Rectangle of the map frame."""
    ahead = car.body_ahead_of_rear_axle
    return Rectangle(
        pose[0] + ahead * math.cos(pose[2]), pose[1] + ahead * math.sin(pose[2]), car.length, car.width, pose[2]
    )


def _check_car_pose(source, key, world, car, pose):
    """ScenarioError unless the car's body at ``pose`` lies in free cells of the world, as the simulator checks it."""
    if not footprint_is_free(world.grid, pose, box_polygon(car.length, car.width, car.body_ahead_of_rear_axle)):
        raise ScenarioError(
            f"{source}: {key}: expected a pose where the car's body (car.length {car.length} m x car.width "
            f"{car.width} m) lies in free cells, got {_pose_text(pose)}, which puts it "
            f"{world.where(_car_body(car, pose).corners())}"
        )


def _check_guess(source, key, known, pose, what=""):
    """ScenarioError unless a pose the filter is told the car is at lies in a free cell of the filter's map."""
    if not known.grid.is_free(pose[:2]):
        raise ScenarioError(
            f"{source}: {key}: expected a pose in a free cell (the filter is told the car is there), got "
            f"{what}{_pose_text(pose)}, {known.where(pose[:2])}"
        )


def _check_route(source, driver_table, known, settings):
    """A pure pursuit route on the filter's map: a waypoint in a wall is refused, a segment across one warned of."""
    if not isinstance(settings, PurePursuitSettings):
        return
    key = "driver.path" if "path" in driver_table else "driver.waypoints"
    grid = known.grid
    points = np.array(settings.waypoints)
    free = grid.is_free(points)
    if not free.all():
        k = int(np.argmin(free))
        raise ScenarioError(
            f"{source}: {key}: expected waypoints in free cells, got waypoint {k} "
            f"({points[k, 0]:g}, {points[k, 1]:g}) {known.where(points[k])}"
        )
    ends = [*range(1, len(points)), *([0] if settings.loop else [])]
    for a, b in enumerate(ends):
        length = float(np.hypot(*(points[b] - points[a])))
        along = np.linspace(0.0, 1.0, math.ceil(4 * length / grid.resolution) + 1)
        samples = points[a] + along[:, None] * (points[b] - points[a])
        blocked = ~grid.is_free(samples)
        if blocked.any():
            x, y = samples[np.argmax(blocked)]
            warnings.warn(
                ScenarioWarning(
                    f"{source}: {key}: the segment from waypoint {a} ({points[a, 0]:g}, {points[a, 1]:g}) to waypoint "
                    f"{b} ({points[b, 0]:g}, {points[b, 1]:g}) crosses a wall of {known.label} at "
                    f"({x:.2f}, {y:.2f}): the car will drive into it"
                ),
                stacklevel=4,
            )


def _overlaps_car(body, obstacle):
    """Whether an Obstacle at its pose overlaps the car's ``body`` (a Rectangle)."""
    if obstacle.radius is not None:
        return bool(body.distance(obstacle.pose[:2]) <= obstacle.radius)
    return body.overlaps(Rectangle(*obstacle.pose[:2], *obstacle.size, obstacle.pose[2]))


def _check_disturbance(source, key, known, real, car, start_pose, item):
    """Where a disturbance puts the car, an obstacle or the filter's guess must make sense: see the module."""
    if isinstance(item, Kidnap):
        _check_car_pose(source, f"{key}.to", real, car, item.to)
    elif isinstance(item, Reinitialize) and item.pose is not None:
        _check_guess(source, f"{key}.pose", known, np.array(item.pose))
    elif isinstance(item, Crowd):
        _check_crowd(source, key, real, car, start_pose, item)
    elif isinstance(item, ObstacleAppears):
        obstacle = item.obstacle
        pose = obstacle.pose
        if not real.grid.is_free(pose[:2]):
            raise ScenarioError(
                f"{source}: {key}.pose: expected an obstacle centred in a free cell, got "
                f"{_pose_text(pose)}, {real.where(pose[:2])}"
            )
        if item.start == 0.0 and _overlaps_car(_car_body(car, start_pose), obstacle):
            if obstacle.radius is not None:
                shape = f"radius_m = {obstacle.radius:g}"
            else:
                shape = f"length_m = {obstacle.size[0]:g}, width_m = {obstacle.size[1]:g}"
            raise ScenarioError(
                f"{source}: {key}.pose: expected an obstacle clear of the car's body (car.length x car.width), which "
                f"stands at the start pose when the obstacle appears (at_s = 0), got {_pose_text(pose)} ({shape}), "
                "on the car"
            )


def _check_obstacle_names(source, disturbances):
    """ScenarioError for two disturbances whose obstacles share a name: the world keeps one obstacle per name, so the
    later one would replace the earlier, and the earlier's end would take the later one away."""
    owners = {}
    for i, item in enumerate(disturbances):
        if isinstance(item, ObstacleAppears):
            own, names = item.obstacle.name, [item.obstacle.name]
        elif isinstance(item, Crowd):
            own, names = item.name, item.people
        else:
            continue
        for name in names:
            if name in owners:
                raise ScenarioError(
                    f"{source}: disturbances[{i}].name: expected a name no other disturbance's obstacles take, got "
                    f"{own!r}, which puts an obstacle {name!r} in the world as disturbances[{owners[name]}] does"
                )
            owners[name] = i


def _check_crowd(source, key, real, car, start_pose, crowd):
    """ScenarioError unless a trial placement (:data:`CROWD_TRIAL_SEED`) fits all of a crowd's people in its region,
    clear of the world's walls and, when the crowd is there from the start, of the car at its start pose."""
    body = _car_body(car, start_pose)
    at_start = ((body.x, body.y), crowd.car_reach(car)) if crowd.start == 0.0 else None
    rng = np.random.default_rng(CROWD_TRIAL_SEED)
    fits = len(place_people(real.grid, crowd.region, crowd.count, crowd.radius, rng, at_start))
    if fits < crowd.count:
        clear_of = "the walls and the car at the start pose" if at_start else "the walls"
        raise ScenarioError(
            f"{source}: {key}.count: expected a crowd that fits in its region, got {crowd.count} people of radius_m = "
            f"{crowd.radius:g}, of whom {fits} found room in the region (x = {crowd.region.x:g} m, y = "
            f"{crowd.region.y:g} m, length_m = {crowd.region.length:g}, width_m = {crowd.region.width:g}), clear of "
            f"{clear_of} in {real.label}"
        )


def _beams_to_score(lidar, field_of_view):
    """How many of the lidar's beams the filter can take when it spreads its beams over ``field_of_view`` (rad):
    each of its angles takes the beam nearest to it, so those within half a step of the span the angles cover."""
    step, first = lidar.angle_increment, lidar.angle_min
    if step == 0.0:  # a field of view below float32's resolution: every beam has the same angle
        return 1
    low = max(-field_of_view / 2, first) - step / 2
    high = min(field_of_view / 2, first + (lidar.num_beams - 1) * step) + step / 2
    return min(lidar.num_beams - 1, math.floor((high - first) / step)) - max(0, math.ceil((low - first) / step)) + 1


def _check_beams(source, config, lidar):
    """Refuse more beams per particle than the lidar has where the filter takes them: some would count twice."""
    sensor = config.sensor
    available = _beams_to_score(lidar, sensor.scan_field_of_view)
    if sensor.num_beams_per_particle > available:
        scored = math.degrees(min(sensor.scan_field_of_view, lidar.field_of_view))
        raise ScenarioError(
            f"{source}: filter.num_beams_per_particle: expected at most {available}, the lidar's beams in the "
            f"{scored:g} deg the filter scores (filter.scan_field_of_view and lidar.field_of_view; lidar.num_beams = "
            f"{lidar.num_beams} over {math.degrees(lidar.field_of_view):g} deg); more would count some beams twice, "
            f"got {sensor.num_beams_per_particle}"
        )
