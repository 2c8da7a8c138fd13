"""The simulator: fixed-rate physics, sensors at their own rates, one clock, ground truth on the side.

>>> sim = Simulator(load_map("basement_loop"), seed=0)
>>> sim.command(speed=2.0, steering=0.1)
>>> for event in sim.advance(1.0):   # Odometry, LaserScan and Collision events in time order
...     ...
>>> sim.ground_truth().pose

No gymnasium here (see ``racesim.envs``); the experiments and the ROS bridge drive this class directly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from racesim.car import RSS, Car, CarParams
from racesim.lidar import Lidar, LidarConfig
from racesim.messages import Collision, GroundTruth, ros_stamp
from racesim.raycaster import SegmentRaycaster
from racesim.vesc import VescConfig, VescOdometry
from racesim.world import COLLISION_CAR, COLLISION_OBSTACLE, COLLISION_WALL, World, box_polygon, footprint_is_free


@dataclass(frozen=True)
class SimConfig:
    """Physics rate and the car's, lidar's and VESC's settings.

    Attributes
    ----------
    physics_hz : float
        Fixed physics rate, 200 Hz or more.
    car : CarParams
    lidar : LidarConfig
        Its ``rate_hz`` at most ``physics_hz``.
    vesc : VescConfig
        Its ``rate_hz`` at most ``physics_hz``: the simulator takes at most one scan and one odometry message a
        physics step, so a faster sensor would silently run at the physics rate.
    """

    physics_hz: float = 200.0
    car: CarParams = RSS
    lidar: LidarConfig = field(default_factory=LidarConfig)
    vesc: VescConfig = field(default_factory=VescConfig)

    def __post_init__(self):
        if not self.physics_hz >= 200.0:
            raise ValueError(f"physics_hz: expected 200 Hz or more, got {self.physics_hz!r}")
        for key, rate in (("lidar.rate_hz", self.lidar.rate_hz), ("vesc.rate_hz", self.vesc.rate_hz)):
            if rate > self.physics_hz:
                raise ValueError(
                    f"{key}: expected at most physics_hz ({self.physics_hz:g} Hz), the simulator measures at most once "
                    f"a physics step, got {rate!r}"
                )

    def physics_steps_per_control(self, control_hz):
        """The physics steps between two commands of a driver at ``control_hz`` (Hz).

        Raises
        ------
        ValueError
            Unless ``control_hz`` is a positive rate that divides ``physics_hz`` a whole number of times (a driver
            commands at most once a physics step, so any other rate would silently run at another).
        """
        if not (isinstance(control_hz, (int, float)) and math.isfinite(control_hz) and control_hz > 0):
            raise ValueError(f"control_hz: expected a positive rate, Hz, got {control_hz!r}")
        ratio = self.physics_hz / control_hz
        if ratio < 1 - 1e-9 or abs(ratio - round(ratio)) > 1e-9 * ratio:
            raise ValueError(
                f"control_hz: expected a rate that divides the physics rate ({self.physics_hz:g} Hz) a whole number "
                f"of times, got {control_hz!r}"
            )
        return round(ratio)


def _noise_generators(seed):
    """Independent generators for the lidar and the odometry noise, from one seed."""
    return tuple(np.random.default_rng(stream) for stream in np.random.SeedSequence(seed).spawn(2))


@dataclass(frozen=True)
class CommandReport:
    """What :meth:`Simulator.command` did to a command: the values used and whether each was clipped."""

    speed: float
    steering: float
    speed_clipped: bool
    steering_clipped: bool


class Simulator:
    """A racecar in a map, stepping pymunk physics at a fixed rate and emitting VESC odometry and lidar scans.

    Parameters
    ----------
    grid : OccupancyGrid
        The world's map (its walls are the faces of its blocked cells).
    config : SimConfig
    seed : int
        Seeds the lidar and odometry noise streams (``SeedSequence(seed).spawn``); same seed, same run.
        One world hosts one simulator at a time: :meth:`close` the last one before building another on it.
    start_pose : sequence of 3 float
        Initial base_link pose, m and rad.
    world : World, optional
        A world already built for ``grid`` (the Stata basement's takes about 0.1 s).
    """

    def __init__(self, grid, config=None, seed=0, start_pose=(0.0, 0.0, 0.0), world=None):
        self.config = config or SimConfig()
        self.grid = grid
        self.world = world or World(grid)
        self.dt = 1.0 / self.config.physics_hz
        self.raycaster = SegmentRaycaster(self.world.segments, depth=self.world.wall_depth)
        car = self.config.car
        self._footprint = box_polygon(car.length, car.width, car.body_ahead_of_rear_axle)
        self.check_pose(start_pose, "start pose")
        lidar_rng, vesc_rng = _noise_generators(seed)
        self.lidar = Lidar(self.config.lidar, self.raycaster, lidar_rng)
        self.vesc = VescOdometry(self.config.vesc, car.wheelbase, vesc_rng)
        self._odometry_period = 1.0 / self.config.vesc.rate_hz
        self._scan_period = 1.0 / self.config.lidar.rate_hz
        self.car = None
        self.reset(start_pose)
        for other in (COLLISION_WALL, COLLISION_OBSTACLE):
            self.world.space.on_collision(COLLISION_CAR, other, begin=self._on_contact)

    def check_pose(self, pose, what="pose"):
        """Raise ValueError unless ``pose`` puts the car's footprint entirely in free cells of the map."""
        try:
            pose = np.asarray(pose, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"{what} must be three numbers (x, y, theta), got {pose!r}") from None
        if pose.shape != (3,) or not np.all(np.isfinite(pose)):
            raise ValueError(f"{what} must be three finite numbers (x, y, theta), got {pose!r}")
        if not footprint_is_free(self.grid, pose, self._footprint):
            car = self.config.car
            raise ValueError(
                f"{what} {pose.tolist()} puts the car inside a wall or off the map {self.grid.name}; "
                f"choose a pose whose {car.length} m x {car.width} m footprint lies in free cells"
            )

    def _on_contact(self, arbiter, space, data):
        car_shape, other_shape = arbiter.shapes
        points = arbiter.contact_point_set.points
        point = points[0].point_a if points else car_shape.body.position
        speed = math.hypot(*self.car.body.velocity)
        event = Collision(self.time, (point.x, point.y), self.world.obstacle_name(other_shape), speed)
        self.collisions.append(event)
        self._new_events.append(event)

    def command(self, speed, steering):
        """Set the speed (m/s) and steering (rad) commands, clipped to the car's limits.

        Raises
        ------
        ValueError
            For a NaN or infinite command, which never reaches the physics.
        """
        if not (math.isfinite(speed) and math.isfinite(steering)):
            raise ValueError(f"commands must be finite numbers, got speed={speed!r}, steering={steering!r}")
        p = self.config.car
        clipped_speed = min(max(float(speed), -p.max_speed), p.max_speed)
        clipped_steering = min(max(float(steering), -p.max_steering), p.max_steering)
        self._speed_command, self._steering_command = clipped_speed, clipped_steering
        return CommandReport(clipped_speed, clipped_steering, clipped_speed != speed, clipped_steering != steering)

    def step(self):
        """Advance one physics step; returns the events (Odometry, LaserScan, Collision) of that step in time order."""
        self.car.set_friction(self.world.friction_at(self.car.axle_points(), self.config.car.friction))
        self.car.actuate(self._speed_command, self._steering_command, self.dt)
        self.world.space.step(self.dt)
        self._steps += 1
        self.time = self._steps * self.dt
        events, self._new_events = self._new_events, []
        # A small tolerance keeps sensors on their own rate despite float steps (0.025 s is not a multiple of dt).
        epsilon = 1e-9
        if self.time + epsilon >= self._next_odometry:
            message = self.vesc.measure(self.time, self.car.wheel_speed, self._steering_command, self.odometry_bias)
            if message is not None:
                events.append(message)
            self._next_odometry += self._odometry_period
        if self.time + epsilon >= self._next_scan:
            events.append(self.scan())
            self._next_scan += self._scan_period
        return events

    def advance(self, duration):
        """Step for ``duration`` seconds; returns every event, in time order."""
        events = []
        end_step = self._steps + round(duration / self.dt)
        while self._steps < end_step:
            events.extend(self.step())
        return events

    def laser_pose(self):
        """World pose ``(3,)`` of the laser frame, ``lidar.offset_x`` ahead of base_link."""
        return np.array(self._laser_pose_values())

    def _laser_pose_values(self):
        x, y, theta = self.car.base_link_pose()
        offset = self.config.lidar.offset_x
        return x + offset * math.cos(theta), y + offset * math.sin(theta), theta

    def scan(self):
        """Take a lidar scan now (also taken automatically at the lidar's rate)."""
        laser_velocity = None
        if self.config.lidar.motion_skew:  # only a skewed sweep needs the laser's motion
            vx, vy, omega = self.car.base_link_velocity()
            laser_velocity = (vx, vy + omega * self.config.lidar.offset_x, omega)
        circles, edges = self.world.obstacle_geometry() if self.world.obstacles else (None, None)
        stamp = ros_stamp(self.time)
        laser = self._laser_pose_values()
        dark = tuple(self.world.dark_surfaces.values())
        scan = self.lidar.scan(stamp, laser, laser_velocity, circles=circles, extra_segments=edges, dark_surfaces=dark)
        if self.lidar_blocked:
            return type(scan)(**{**scan.__dict__, "ranges": np.full_like(scan.ranges, np.inf)})
        return scan

    def ground_truth(self):
        """The true pose (map frame) and body-frame velocity of base_link now."""
        return GroundTruth(self.time, np.array(self.car.base_link_pose()), np.array(self.car.base_link_velocity()))

    def teleport(self, pose):
        """Carry the car to ``pose`` at rest (a kidnapping: odometry keeps integrating and notices nothing)."""
        self.check_pose(pose, "teleport pose")
        self.car.place(pose)

    def reset(self, pose=(0.0, 0.0, 0.0), seed=None):
        """Start over: a fresh car at rest at ``pose``, the clock and the odometry at 0, no collisions.

        Parameters
        ----------
        pose : sequence of 3 float
        seed : int, optional
            Reseeds the lidar and odometry noise (``SeedSequence(seed).spawn(2)``); the streams go on otherwise.
            A reset with a seed does not depend on anything that happened before it.
        """
        self.check_pose(pose, "reset pose")
        if seed is not None:
            self.lidar.rng, self.vesc.rng = _noise_generators(seed)
        if self.car is not None:
            self.car.remove()  # a new car also means new tyre joints, with no impulses left from the last run
        self.car = Car(self.world.space, self.config.car, pose)
        self.vesc.reset()
        self.time, self._steps = 0.0, 0
        self._next_odometry, self._next_scan = self._odometry_period, self._scan_period
        self._speed_command = self._steering_command = 0.0
        self.odometry_bias = (0.0, 0.0)
        self.lidar_blocked = False
        self.collisions, self._new_events = [], []

    def close(self):
        """Take the car out of the world, so that the world can host another simulator."""
        if self.car is not None:
            self.car.remove()
            self.car = None

    def add_obstacle(self, obstacle):
        """Place an unmapped obstacle (:class:`racesim.world.Obstacle`) in the world now."""
        self.world.add_obstacle(obstacle)

    def remove_obstacle(self, name):
        """Take an obstacle out of the world."""
        self.world.remove_obstacle(name)
