"""Disturbances: timed events a scenario throws at the car, its sensors and the filter.

Each ``[[disturbances]]`` table of a scenario has a ``kind``, a start time ``at_s`` and, for most kinds, a
``duration_s``. The runner calls :meth:`Disturbance.begin` at the start, :meth:`Disturbance.finish` at the end,
and while it is active passes the driver's commands through :meth:`Disturbance.command` and each scan's ranges
through :meth:`Disturbance.scan`.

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
``occlusion``             beams between ``from_deg`` and ``to_deg`` (laser frame) read ``range_m`` (something on
                          the sensor)
``obstacle``              an unmapped box (``length_m``, ``width_m``) or circle (``radius_m``) appears at
                          ``pose`` ``{x, y, theta_deg}``, moving at ``velocity_mps`` ``[vx, vy]``; removed after
                          ``duration_s`` (default: stays)
``reinitialize``          the filter is reinitialised, as from /initialpose, around ``pose`` (default: the true
                          pose) with ``position_std_m`` and ``heading_std_deg``
========================  ==================================================================================
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from racesim.world import Obstacle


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
        ``run.truth()``, ``run.reinitialize(pose, std)``)."""

    def finish(self, run):
        """Called once at ``end``."""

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


def disturbance_from_table(reader, index):
    """Build one disturbance from its ``[[disturbances]]`` table (a TableReader); all keys are checked."""
    kind = reader.string("kind", choices=KINDS)
    start = reader.number("at_s", minimum=0.0)

    def duration(default):
        return reader.number("duration_s", default, minimum=0.0)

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
        sector = (math.radians(reader.number("from_deg")), math.radians(reader.number("to_deg")))
        if not sector[0] < sector[1]:
            reader.fail("to_deg", "an angle above from_deg", math.degrees(sector[1]))
        item = Occlusion(kind, start, duration(1.0), sector=sector, range=reader.number("range_m", 0.25, positive=True))
    elif kind == "obstacle":
        stays = reader.number("duration_s", None, minimum=0.0)
        item = _obstacle(reader, start, index, math.inf if stays is None else stays)
    else:  # reinitialize
        position_std = reader.number("position_std_m", 0.1, minimum=0.0)
        std = (position_std, position_std, math.radians(reader.number("heading_std_deg", 5.0, minimum=0.0)))
        item = Reinitialize(kind, start, 0.0, pose=reader.pose("pose", None), std=std)
    reader.finish()
    return item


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
)
