"""Disturbances: timed events a scenario throws at the car, its sensors and the filter.

Each ``[[disturbances]]`` table of a scenario has a ``kind``, a start time ``at_s`` and, for most kinds, a
``duration_s``. The runner calls :meth:`Disturbance.begin` at the start, :meth:`Disturbance.finish` at the end,
and while it is active :meth:`Disturbance.update` before every physics step, and passes the driver's commands
through :meth:`Disturbance.command` and each scan's ranges through :meth:`Disturbance.scan`.

A ``region`` is a rectangle of the map frame, ``{x, y, length_m, width_m, theta_deg}``: its centre, its sides along
and across ``theta_deg`` (default 0), as :func:`rectangle_from_table` reads it.

========================  ==================================================================================
kind                      what happens
========================  ==================================================================================
``accelerate``            the speed command jumps to ``speed_mps`` (the motor's limit spins the wheels)
``brake``                 the speed command drops to ``speed_mps`` (default 0: a hard stop that skids)
``sharp_turn``            the steering command is held at ``steering_deg`` (optionally at ``speed_mps``)
``swerve``                ``steering_deg`` one way for the first half of ``duration_s``, the other way after
``kidnap``                the car is carried to ``to`` ``{x, y, theta_deg}`` at rest; odometry notices nothing
``wheel_slip``            odometry speed reads ``speed_scale`` too high (0.3: 30 % fast), as spinning wheels do
``odometry_bias``         odometry speed scale error ``speed_scale`` and steering offset ``steering_offset_deg``
``lidar_dropout``         every beam returns nothing
``occlusion``             beams between ``from_deg`` and ``to_deg`` (laser frame, -180 to 180, no wrap) read
                          ``range_m`` (something on the sensor)
``obstacle``              an unmapped box (``length_m``, ``width_m``) or circle (``radius_m``) appears at
                          ``pose`` ``{x, y, theta_deg}``, moving at ``velocity_mps`` ``[vx, vy]``; removed after
                          ``duration_s`` (default: stays)
``reinitialize``          the filter is reinitialised, as from /initialpose, around ``pose`` (default: the true
                          pose) with ``position_std_m`` and ``heading_std_deg``
``stuck``                 the car drives at ``speed_mps`` (2) with the steering at ``steering_deg`` (0) into what
                          lies ahead, a wall or a mapped obstacle, which it must reach within ``approach_s`` (1);
                          from then on it is pinned there ``duration_s`` (5) with its wheels spinning (odometry
                          drives on), then backed out straight at ``reverse_speed_mps`` (1) for ``reverse_s`` (1)
                          before the driver resumes
``low_traction``          the floor over ``region`` grips with tyre friction ``friction`` (0.2) instead of the
                          car's; each axle's grip takes the mu under it; removed after ``duration_s`` (default:
                          stays)
``dark_surface``          walls whose lidar hit point lies in ``region`` (default: every wall) return nothing
                          beyond ``max_range_m`` (default 0.33 of the lidar's ``range_max``: black surfaces);
                          until ``duration_s`` (default: stays)
``crowd``                 ``count`` (6) people, circles of ``radius_m`` (0.25), walk at ``speed_mps`` (1.2) in
                          ``region``, turning at its edges, at walls and at each other and stepping out of the
                          car's way; placed from the run's disturbance stream (those that find no room, the
                          car being in the way, stay out, with a warning); gone after ``duration_s`` (default:
                          stay)
========================  ==================================================================================

The world can also differ from the filter's map from the start: see the ``[world]`` section of a scenario
(:mod:`experiments.scenario`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from racesim.lidar import LidarConfig
from racesim.world import DarkSurface, FrictionPatch, Obstacle, Rectangle

DARK_RANGE_FRACTION = 0.33
"""A dark surface's default ``max_range_m`` as a share of the lidar's ``range_max`` (ForzaETH measured the range on
black surfaces falling to 33 % of nominal)."""

OCCLUSION_LIMIT_DEG = 180.0
"""An occlusion's ``from_deg`` and ``to_deg`` lie within +-this: a beam's angle in the laser frame lies in
``[-field_of_view / 2, field_of_view / 2]`` and a field of view is at most 360 deg. The sector is the beams whose
angle lies from ``from_deg`` up to ``to_deg``, without wrapping, so a wider angle never covers more."""

CROWD_LOOKAHEAD_S = 0.1
"""A person of a crowd turns when where it walks to this far ahead is blocked, s."""

CROWD_STEER_PERIOD_S = 0.05
"""The people of a crowd decide where to walk this often, s (less than the look-ahead, so that they turn before they
reach what they look out for)."""

CROWD_YIELD_AHEAD_M = 2.5
"""A person this far ahead of the moving car's front, in its lane, steps sideways out of the way, m."""

CROWD_CLEARANCE_M = 0.3
"""Room a person keeps from the car's sides when stepping out of its way, and from its corners, m."""

CROWD_PLACEMENT_TRIES = 1000
"""Random places tried for each person of a crowd before the region is declared too full."""


@dataclass(frozen=True)
class Disturbance:
    """Base of the disturbance kinds: a kind name, a start and a duration (s)."""

    kind: str
    start: float
    duration: float

    @property
    def end(self):
        return self.start + self.duration

    def begin(self, run):
        """Called once at ``start`` with the running :class:`~experiments.drive.ScenarioDrive` (``run.sim``,
        ``run.truth()``, ``run.reinitialize(pose, std)``, ``run.warn(message)``)."""

    def finish(self, run):
        """Called once at ``end``."""

    def update(self, run, time):
        """Called before every physics step while active, at ``time`` (s)."""

    def command(self, time, speed, steering):
        """The ``(speed, steering)`` command while active, given the driver's."""
        return speed, steering

    def scan(self, ranges, angles):
        """The ranges ``(B,)`` of a scan taken while active, given the true sensor's."""
        return ranges


@dataclass(frozen=True)
class SpeedChange(Disturbance):
    """``accelerate`` or ``brake``: the speed command is replaced."""

    speed: float = 0.0

    def command(self, time, speed, steering):
        return self.speed, steering


@dataclass(frozen=True)
class SteeringChange(Disturbance):
    """``sharp_turn`` (steering held) or ``swerve`` (steering one way, then the other)."""

    steering: float = 0.0
    speed: float | None = None

    def command(self, time, speed, steering):
        sign = -1.0 if self.kind == "swerve" and time >= self.start + self.duration / 2 else 1.0
        return (speed if self.speed is None else self.speed), sign * self.steering


@dataclass(frozen=True)
class Kidnap(Disturbance):
    """The car is teleported to ``to``."""

    to: tuple = (0.0, 0.0, 0.0)

    def begin(self, run):
        run.sim.teleport(self.to)


@dataclass(frozen=True)
class OdometryBias(Disturbance):
    """``wheel_slip`` or ``odometry_bias``: the VESC's speed scale and steering offset are off while active."""

    speed_scale: float = 0.0
    steering_offset: float = 0.0

    def begin(self, run):
        run.sim.odometry_bias = (self.speed_scale, self.steering_offset)

    def finish(self, run):
        run.sim.odometry_bias = (0.0, 0.0)


@dataclass(frozen=True)
class LidarDropout(Disturbance):
    """No lidar returns at all while active."""

    def begin(self, run):
        run.sim.lidar_blocked = True

    def finish(self, run):
        run.sim.lidar_blocked = False


@dataclass(frozen=True)
class Occlusion(Disturbance):
    """Beams in a sector read a short range while active."""

    sector: tuple = (0.0, 0.0)
    range: float = 0.25

    def scan(self, ranges, angles):
        covered = (angles >= self.sector[0]) & (angles <= self.sector[1])
        return np.where(covered, np.float32(self.range), ranges)


@dataclass(frozen=True)
class ObstacleAppears(Disturbance):
    """An unmapped obstacle is placed at ``start`` and removed at ``end``."""

    obstacle: Obstacle = None

    def begin(self, run):
        run.sim.add_obstacle(self.obstacle)

    def finish(self, run):
        run.sim.remove_obstacle(self.obstacle.name)


@dataclass(frozen=True)
class Reinitialize(Disturbance):
    """The filter restarts around a pose, as when someone clicks "2D Pose Estimate" in RViz."""

    pose: tuple | None = None
    std: tuple = (0.1, 0.1, 0.1)

    def begin(self, run):
        run.reinitialize(run.truth() if self.pose is None else np.array(self.pose), self.std)


@dataclass(frozen=True)
class Stuck(Disturbance):
    """``stuck``: driven into what lies ahead, pinned there with the wheels spinning, then backed out.

    The commands are ``(speed, steering)`` from ``start`` to the end of the pinned window (the approach, then
    ``pinned`` s against the wall: the tyres at their grip limit, the motor at ``speed``, so the VESC reports
    ``speed`` while the car stands), then ``(-reverse_speed, 0)`` until ``end``.

    Attributes
    ----------
    speed, reverse_speed : float
        m/s.
    steering : float
        rad.
    approach, pinned : float
        Time to reach the wall and time held against it, s.
    """

    speed: float = 2.0
    steering: float = 0.0
    approach: float = 1.0
    pinned: float = 5.0
    reverse_speed: float = 1.0

    @property
    def pinned_window(self):
        """``(from, to)``: when the car is held against the wall, s."""
        return self.start + self.approach, self.start + self.approach + self.pinned

    def command(self, time, speed, steering):
        if time < self.pinned_window[1]:
            return self.speed, self.steering
        return -self.reverse_speed, 0.0


@dataclass(frozen=True)
class SurfaceChange(Disturbance):
    """``low_traction`` (a :class:`~racesim.world.FrictionPatch`) or ``dark_surface`` (a
    :class:`~racesim.world.DarkSurface`) in the world while active, under ``name``."""

    name: str = ""
    surface: object = None

    def _surfaces(self, run):
        world = run.sim.world
        return world.friction_patches if self.kind == "low_traction" else world.dark_surfaces

    def begin(self, run):
        self._surfaces(run)[self.name] = self.surface

    def finish(self, run):
        self._surfaces(run).pop(self.name, None)


def clearance(grid, points):
    """A lower bound on the distance from points ``(N, 2)`` (m) to the nearest blocked cell of ``grid``, m.

    The distance between the centres of the points' cells and of the nearest blocked one, less a cell's diagonal;
    negative in a blocked cell or off the map.
    """
    cells = grid.world_to_cell(points)
    inside = grid.contains_cell(cells)
    col, row = np.where(inside, cells[:, 0], 0), np.where(inside, cells[:, 1], 0)
    return np.where(inside, grid.distance_field[row, col] - math.sqrt(2.0) * grid.resolution, -math.inf)


def place_people(grid, region, count, radius, rng, car=None):
    """Places for up to ``count`` people, circles of ``radius`` (m), drawn uniformly over ``region`` from ``rng``.

    Each is clear of the walls of ``grid`` (:func:`clearance`) and of the people placed before it and, when ``car``
    ``(centre (2,), reach)`` is given, farther than ``reach`` (m) from the car's centre. The first person that finds
    no place in :data:`CROWD_PLACEMENT_TRIES` draws ends the placement: the region is full.

    Returns
    -------
    ndarray, shape (K, 2)
        Map frame, m; ``K < count`` when the region is full, 0 when it is narrower than ``2 * radius``.
    """
    placed = []
    if min(region.length, region.width) >= 2 * radius:
        for _ in range(count):
            for _ in range(CROWD_PLACEMENT_TRIES):
                point = region.sample(1, rng, margin=radius)[0]
                fits = clearance(grid, point[None])[0] > radius
                fits = fits and (car is None or np.hypot(*(point - car[0])) > car[1])
                if fits and all(np.hypot(*(point - other)) > 2 * radius for other in placed):
                    placed.append(point)
                    break
            else:
                break
    return np.array(placed, dtype=float).reshape(-1, 2)


@dataclass(frozen=True)
class Crowd(Disturbance):
    """``crowd``: people walking in a region, kinematic circles that the car hits and the lidar sees.

    At ``start`` ``count`` people are placed uniformly at random in ``region`` where they fit (clear of walls, each
    other and the car: :func:`place_people`) with random headings, from the run's disturbance stream
    (``run.rng``); if the region is full before all are placed, the rest stay out, with a warning (``run.warn``). Every
    :data:`CROWD_STEER_PERIOD_S` each one looks :data:`CROWD_LOOKAHEAD_S` ahead: one in the moving car's lane within
    :data:`CROWD_YIELD_AHEAD_M` ahead of its front steps sideways out of it (or stands, if it cannot); one whose
    path leaves the region, meets a wall or closes in on another person or the car turns back in a random
    direction (or exactly back, or stands, whichever first is clear).

    Attributes
    ----------
    name : str
        The people are the obstacles ``name.0`` ... ``name.<count - 1>``.
    region : racesim.world.Rectangle
    count : int
    speed, radius : float
        m/s, m.
    """

    name: str = "crowd"
    region: Rectangle = None
    count: int = 6
    speed: float = 1.2
    radius: float = 0.25

    @property
    def people(self):
        """The obstacle names of the people."""
        return [f"{self.name}.{k}" for k in range(self.count)]

    def car_reach(self, car):
        """How close a person's centre may come to the centre of the car's body (``car``: CarParams), m."""
        return math.hypot(car.length, car.width) / 2 + self.radius + CROWD_CLEARANCE_M

    def begin(self, run):
        centre, _, _, car = self._car(run)
        positions = place_people(
            run.sim.grid, self.region, self.count, self.radius, run.rng, (centre, self.car_reach(car))
        )
        if len(positions) < self.count:
            run.warn(
                f"crowd {self.name}: room for only {len(positions)} of its {self.count} people of radius "
                f"{self.radius} m in {self.region}, clear of the walls, each other and the car; the others stay out"
            )
        headings = run.rng.uniform(-math.pi, math.pi, len(positions))
        for person, position, heading in zip(self.people[: len(positions)], positions, headings, strict=True):
            velocity = (self.speed * math.cos(heading), self.speed * math.sin(heading), 0.0)
            run.sim.add_obstacle(Obstacle(person, (*position, 0.0), radius=self.radius, velocity=velocity))

    def finish(self, run):
        for person in self.people:
            run.sim.remove_obstacle(person)

    def update(self, run, time):
        if round((time - self.start) / run.sim.dt) % max(1, round(CROWD_STEER_PERIOD_S / run.sim.dt)):
            return
        world = run.sim.world
        poses, velocities = world.obstacle_poses(), world.obstacle_velocities()
        people = [p for p in self.people if p in poses]  # those placed
        if not people:
            return
        positions = np.array([poses[p][:2] for p in people])
        old = np.array([velocities[p] for p in people])
        new = self._steer(run, positions, old)
        for person, before, after in zip(people, old, new, strict=True):
            if not np.array_equal(before, after):
                world.set_obstacle_velocity(person, after)

    def _car(self, run):
        """The car's body centre ``(2,)``, heading unit vector ``(2,)``, forward speed and parameters."""
        truth = run.sim.ground_truth()
        car = run.sim.config.car
        forward = np.array([math.cos(truth.pose[2]), math.sin(truth.pose[2])])
        return truth.pose[:2] + car.body_ahead_of_rear_axle * forward, forward, truth.velocity[0], car

    def _clear(self, run, positions, velocities, car_centre, car_reach):
        """Whether each person ``(K,)`` may walk on at its velocity: where it gets to in the look-ahead stays in the
        region and clear of walls, and comes no closer to another person or the car than it may."""
        ahead = positions + velocities * CROWD_LOOKAHEAD_S
        clear = self.region.contains(ahead, margin=self.radius) & (clearance(run.sim.grid, ahead) > self.radius)
        others = np.concatenate([positions, car_centre[None]])
        reach = np.append(np.full(len(positions), 2 * self.radius), car_reach)
        gap_ahead = np.hypot(*(ahead[:, None, :] - others[None]).transpose(2, 0, 1))
        gap_now = np.hypot(*(positions[:, None, :] - others[None]).transpose(2, 0, 1))
        closing = (gap_ahead < reach) & (gap_ahead < gap_now)
        closing[np.arange(len(positions)), np.arange(len(positions))] = False
        return clear & ~closing.any(axis=1)

    def _steer(self, run, positions, velocities):
        """The people's velocities ``(K, 2)`` for the next step (see the class docstring)."""
        centre, forward, car_speed, car = self._car(run)
        left = np.array([-forward[1], forward[0]])
        car_reach = self.car_reach(car)
        offset = positions - centre
        along = np.sign(car_speed) * (offset @ forward)  # ahead of the car's centre, the way it moves
        across = offset @ left
        lane = car.width / 2 + self.radius + CROWD_CLEARANCE_M
        in_the_way = (along > 0.0) & (along < car.length / 2 + CROWD_YIELD_AHEAD_M) & (np.abs(across) < lane)
        yielding = in_the_way & (abs(car_speed) > 0.1)
        side = np.where(across >= 0.0, 1.0, -1.0)
        velocities = np.where(yielding[:, None], self.speed * side[:, None] * left, velocities)
        clear = self._clear(run, positions, velocities, centre, car_reach)
        velocities[yielding & ~clear] = 0.0
        standing = ~velocities.any(axis=1)
        turn = ~yielding & (~clear | standing)
        if turn.any():
            heading = np.arctan2(velocities[turn, 1], velocities[turn, 0])
            back = np.where(standing[turn], 0.0, math.pi)
            spread = np.where(standing[turn], math.pi, math.pi / 2)
            heading = heading + back + spread * run.rng.uniform(-1.0, 1.0, turn.sum())
            rows = np.flatnonzero(turn)
            for candidate in (self.speed * np.column_stack([np.cos(heading), np.sin(heading)]), -velocities[rows]):
                trial = velocities.copy()
                trial[rows] = candidate
                take = turn & self._clear(run, positions, trial, centre, car_reach)
                velocities[take] = trial[take]
                turn &= ~take
            velocities[turn] = 0.0  # nowhere clear to go (it stands where it is)
        return velocities


def rectangle_from_table(reader):
    """A :class:`~racesim.world.Rectangle` from the keys ``x``, ``y`` (its centre, m), ``length_m``, ``width_m``
    (its sides, m) and ``theta_deg`` (the heading of its length, default 0) of a table (a TableReader)."""
    return Rectangle(
        reader.number("x"),
        reader.number("y"),
        reader.number("length_m", positive=True),
        reader.number("width_m", positive=True),
        math.radians(reader.number("theta_deg", 0.0)),
    )


def _region(reader):
    section = reader.section("region")
    region = rectangle_from_table(section)
    section.finish()
    return region


def disturbance_from_table(reader, index, lidar_range_max=LidarConfig.range_max):
    """Build one disturbance from its ``[[disturbances]]`` table (a TableReader); all keys are checked.

    ``index`` names what the disturbance adds to the world; ``lidar_range_max`` (m) is the lidar's, which a
    ``dark_surface``'s default ``max_range_m`` is a share of.
    """
    kind = reader.string("kind", choices=KINDS)
    start = reader.number("at_s", minimum=0.0)

    def duration(default):
        return reader.number("duration_s", default, minimum=0.0)

    def lasting():
        stays = reader.number("duration_s", None, minimum=0.0)
        return math.inf if stays is None else stays

    if kind in ("accelerate", "brake"):
        speed = reader.number("speed_mps") if kind == "accelerate" else reader.number("speed_mps", 0.0)
        item = SpeedChange(kind, start, duration(1.0), speed=speed)
    elif kind in ("sharp_turn", "swerve"):
        item = SteeringChange(
            kind,
            start,
            duration(0.5 if kind == "sharp_turn" else 1.0),
            steering=math.radians(reader.number("steering_deg")),
            speed=reader.number("speed_mps", None),
        )
    elif kind == "kidnap":
        item = Kidnap(kind, start, 0.0, to=reader.pose("to"))
    elif kind in ("wheel_slip", "odometry_bias"):
        scale = reader.number("speed_scale", 0.3 if kind == "wheel_slip" else 0.0)
        offset = math.radians(reader.number("steering_offset_deg", 0.0)) if kind == "odometry_bias" else 0.0
        item = OdometryBias(kind, start, duration(1.0), speed_scale=scale, steering_offset=offset)
    elif kind == "lidar_dropout":
        item = LidarDropout(kind, start, duration(0.5))
    elif kind == "occlusion":
        sector = _sector(reader)
        item = Occlusion(kind, start, duration(1.0), sector=sector, range=reader.number("range_m", 0.25, positive=True))
    elif kind == "obstacle":
        item = _obstacle(reader, start, index, lasting())
    elif kind == "stuck":
        item = _stuck(reader, start)
    elif kind == "low_traction":
        patch = FrictionPatch(_region(reader), reader.number("friction", 0.2, positive=True))
        item = SurfaceChange(kind, start, lasting(), name=f"{kind}{index}", surface=patch)
    elif kind == "dark_surface":
        region = _region(reader) if "region" in reader.table else None
        # Rounded to the micrometre, so that the resolved file reads 3.3, not 3.3000000000000003.
        default_range = round(DARK_RANGE_FRACTION * lidar_range_max, 6)
        max_range = reader.number("max_range_m", default_range, positive=True)
        item = SurfaceChange(kind, start, lasting(), name=f"{kind}{index}", surface=DarkSurface(max_range, region))
    elif kind == "crowd":
        item = Crowd(
            kind,
            start,
            lasting(),
            name=reader.string("name", f"crowd{index}"),
            region=_region(reader),
            count=reader.integer("count", 6, minimum=1),
            speed=reader.number("speed_mps", 1.2, positive=True),
            radius=reader.number("radius_m", 0.25, positive=True),
        )
    else:  # reinitialize
        position_std = reader.number("position_std_m", 0.1, minimum=0.0)
        std = (position_std, position_std, math.radians(reader.number("heading_std_deg", 5.0, minimum=0.0)))
        item = Reinitialize(kind, start, 0.0, pose=reader.pose("pose", None), std=std)
    reader.finish()
    return item


def _sector(reader):
    """An occlusion's ``(from, to)``, rad: each of ``from_deg`` < ``to_deg`` within +-:data:`OCCLUSION_LIMIT_DEG`."""
    sector = []
    for key in ("from_deg", "to_deg"):
        angle = reader.number(key)
        if abs(angle) > OCCLUSION_LIMIT_DEG:
            expected = f"a laser-frame angle from -{OCCLUSION_LIMIT_DEG:g} to {OCCLUSION_LIMIT_DEG:g} degrees"
            reader.fail(key, f"{expected} (the sector runs from from_deg up to to_deg; angles do not wrap)", angle)
        sector.append(angle)
    if not sector[0] < sector[1]:
        reader.fail("to_deg", "an angle above from_deg", sector[1])
    return math.radians(sector[0]), math.radians(sector[1])


def _obstacle(reader, start, index, duration):
    pose = reader.pose("pose")
    radius = reader.number("radius_m", None, positive=True)
    length = reader.number("length_m", None, positive=True)
    width = reader.number("width_m", None, positive=True)
    if (radius is None) == (length is None or width is None):
        reader.fail("radius_m", "either radius_m (a circle) or both length_m and width_m (a box)", radius)
    velocity = reader.numbers("velocity_mps", 2, (0.0, 0.0))
    obstacle = Obstacle(
        name=reader.string("name", f"obstacle{index}"),
        pose=pose,
        size=None if radius is not None else (length, width),
        radius=radius,
        velocity=(*velocity, 0.0),
    )
    return ObstacleAppears("obstacle", start, duration, obstacle=obstacle)


def _stuck(reader, start):
    approach = reader.number("approach_s", 1.0, minimum=0.0)
    pinned = reader.number("duration_s", 5.0, minimum=0.0)
    reverse = reader.number("reverse_s", 1.0, minimum=0.0)
    return Stuck(
        "stuck",
        start,
        approach + pinned + reverse,
        speed=reader.number("speed_mps", 2.0, positive=True),
        steering=math.radians(reader.number("steering_deg", 0.0)),
        approach=approach,
        pinned=pinned,
        reverse_speed=reader.number("reverse_speed_mps", 1.0, minimum=0.0),
    )


KINDS = (
    "accelerate",
    "brake",
    "sharp_turn",
    "swerve",
    "kidnap",
    "wheel_slip",
    "odometry_bias",
    "lidar_dropout",
    "occlusion",
    "obstacle",
    "reinitialize",
    "stuck",
    "low_traction",
    "dark_surface",
    "crowd",
)
