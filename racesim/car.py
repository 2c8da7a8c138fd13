"""The racecar: a pymunk rigid body driven by tyre forces at its axles.

Each axle is tied to a kinematic "contact" body by a pivot joint whose force is capped at ``mu * N`` (the axle's
share of the weight): every physics step the contact body is given the velocity the axle would have if its tyres
rolled without slipping (the wheels' surface speed along the wheel's heading, nothing sideways), and the joint
pulls the axle towards it. Below the cap the tyres grip; past it, in any direction, the axle slides: a friction
circle. The floor may grip less in places (:class:`racesim.world.FrictionPatch`): each axle's cap then takes
the mu under that axle. The wheel speed follows the speed command through a motor with acceleration and braking
limits, whatever the load (the speed controller holds the motor's speed), and the steering follows its command
through a rate-limited servo. So a hard launch spins the wheels (the wheel speed runs ahead of the car), hard
braking skids them, a sharp turn at speed slides the car sideways, and a car pinned against a wall stands with its
wheels spinning at the commanded speed; odometry taken from the wheels drifts from the truth.

The body frame is base_link at the rear axle, x forward. Defaults are the MIT RSS racecar; :data:`F1TENTH` holds
the F1TENTH car's values.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import pymunk

from localization.geometry import wrap_angle
from racesim.world import COLLISION_CAR, box_polygon

GRAVITY = 9.81


@dataclass(frozen=True)
class CarParams:
    """Geometry, mass and actuator limits of the car (MIT RSS racecar by default).

    Attributes
    ----------
    length, width : float
        Body box, m.
    mass : float
        kg.
    wheelbase : float
        Rear to front axle, m.
    cg_ahead_of_rear_axle : float
        Centre of mass ahead of base_link (the rear axle), m.
    body_ahead_of_rear_axle : float
        Centre of the body box ahead of the rear axle, m.
    max_steering : float
        Steering limit, rad.
    steering_rate : float
        Servo slew rate, rad/s.
    max_speed : float
        Speed limit forwards and backwards, m/s.
    max_acceleration, max_braking : float
        Limits on the wheel speed's rate of change when speeding up and slowing down, m/s^2.
    friction : float
        Tyre-floor friction coefficient mu.
    """

    length: float = 0.58
    width: float = 0.31
    mass: float = 3.5
    wheelbase: float = 0.325
    cg_ahead_of_rear_axle: float = 0.16
    body_ahead_of_rear_axle: float = 0.16
    max_steering: float = 0.34
    steering_rate: float = 3.2
    max_speed: float = 10.0
    max_acceleration: float = 9.5
    max_braking: float = 13.0
    friction: float = 0.7

    def __post_init__(self):
        for name in ("length", "width", "mass", "wheelbase", "max_steering", "steering_rate", "max_speed"):
            if not getattr(self, name) > 0:
                raise ValueError(f"car {name}: expected a positive number, got {getattr(self, name)!r}")
        for name in ("max_acceleration", "max_braking", "friction"):
            if not getattr(self, name) > 0:
                raise ValueError(f"car {name}: expected a positive number, got {getattr(self, name)!r}")
        if not 0 < self.cg_ahead_of_rear_axle < self.wheelbase:
            raise ValueError(
                f"car cg_ahead_of_rear_axle: expected a point between the axles, got {self.cg_ahead_of_rear_axle}"
            )


RSS = CarParams()
F1TENTH = replace(
    RSS,
    length=0.51,
    width=0.27,
    mass=3.74,
    wheelbase=0.3302,
    cg_ahead_of_rear_axle=0.17145,
    body_ahead_of_rear_axle=0.165,
    max_steering=0.4189,
    max_speed=20.0,
    friction=1.0489,
)
CAR_PRESETS = {"rss": RSS, "f1tenth": F1TENTH}


class Car:
    """The car in a pymunk space.

    Parameters
    ----------
    space : pymunk.Space
    params : CarParams
    pose : sequence of 3 float
        Initial pose of base_link, m and rad.
    """

    def __init__(self, space, params, pose):
        self.params = params
        self.space = space
        p = params
        polygon = box_polygon(p.length, p.width, p.body_ahead_of_rear_axle - p.cg_ahead_of_rear_axle)
        self.body = pymunk.Body(p.mass, pymunk.moment_for_poly(p.mass, polygon))
        self.shape = pymunk.Poly(self.body, polygon)
        self.shape.collision_type = COLLISION_CAR
        self.shape.elasticity = 0.3
        self.shape.friction = 0.6
        # Body-frame positions relative to the centre of mass (the pymunk body origin).
        self._rear = (-p.cg_ahead_of_rear_axle, 0.0)
        self._front = (p.wheelbase - p.cg_ahead_of_rear_axle, 0.0)
        rear_load = p.mass * GRAVITY * (p.wheelbase - p.cg_ahead_of_rear_axle) / p.wheelbase
        front_load = p.mass * GRAVITY * p.cg_ahead_of_rear_axle / p.wheelbase
        self._loads = (rear_load, front_load)
        self._contacts = []
        joints = []
        for anchor, load in zip((self._rear, self._front), self._loads, strict=True):
            contact = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
            joint = pymunk.PivotJoint(self.body, contact, anchor, (0.0, 0.0))
            # Velocity-level only (no position correction): the joint is friction, not a hinge, so where the
            # contact body sits does not matter and it is placed only when the car is.
            joint.max_bias = 0.0
            joint.max_force = p.friction * load
            joint.collide_bodies = False
            self._contacts.append(contact)
            joints.append(joint)
        self._joints = joints
        space.add(self.body, self.shape, *self._contacts, *joints)
        self.steering = 0.0
        self.wheel_speed = 0.0
        self.place(pose)

    def place(self, pose):
        """Put base_link at ``pose`` at rest, wheels stopped and steering centred (reset or teleport)."""
        x, y, theta = (float(v) for v in pose)
        ahead = self.params.cg_ahead_of_rear_axle
        self.body.position = (x + ahead * math.cos(theta), y + ahead * math.sin(theta))
        self.body.angle = theta
        self.body.velocity = (0.0, 0.0)
        self.body.angular_velocity = 0.0
        self.steering = 0.0
        self.wheel_speed = 0.0
        self._place_contacts()
        self.space.reindex_shapes_for_body(self.body)

    def remove(self):
        """Take the car (body, shape, tyre joints and contact bodies) out of its space."""
        self.space.remove(*self._joints, *self._contacts, self.shape, self.body)

    @property
    def footprint(self):
        """The body box's corners ``(4, 2)`` in the base_link frame, m."""
        p = self.params
        return box_polygon(p.length, p.width, p.body_ahead_of_rear_axle)

    def _place_contacts(self):
        for contact, anchor in zip(self._contacts, (self._rear, self._front), strict=True):
            contact.position = self.body.local_to_world(anchor)

    def axle_points(self):
        """Where the rear and the front axle touch the floor, ``(2, 2)`` map-frame points, m."""
        return np.array([tuple(self.body.local_to_world(anchor)) for anchor in (self._rear, self._front)])

    def set_friction(self, friction):
        """Cap each axle's grip at ``friction * load``: ``friction`` ``(2,)`` is mu under the rear and the front axle.

        The floor under the car sets it every step (:meth:`racesim.world.World.friction_at`); a floor of the car's
        own ``params.friction`` everywhere gives the friction circle of the module docstring.
        """
        for joint, mu, load in zip(self._joints, friction, self._loads, strict=True):
            joint.max_force = float(mu) * load

    def actuate(self, speed_command, steering_command, dt):
        """Move the servo and the motor towards the (already clipped) commands, and set the tyres' grip targets.

        Parameters
        ----------
        speed_command : float
            Wheel surface speed asked of the speed controller, m/s.
        steering_command : float
            Steering angle asked of the servo, rad.
        dt : float
            Physics step, s.
        """
        p = self.params
        max_turn = p.steering_rate * dt
        self.steering += min(max(steering_command - self.steering, -max_turn), max_turn)
        speeding_up = abs(speed_command) > abs(self.wheel_speed) and speed_command * self.wheel_speed >= 0
        max_change = (p.max_acceleration if speeding_up else p.max_braking) * dt
        self.wheel_speed += min(max(speed_command - self.wheel_speed, -max_change), max_change)
        theta = self.body.angle
        rear, front = self._contacts
        # Rolling without slip: the rear axle moves along the heading at the wheel speed, the front axle along
        # its wheels' heading, faster by 1 / cos(steering) (the two axles of a turning car trace two radii).
        rear.velocity = (self.wheel_speed * math.cos(theta), self.wheel_speed * math.sin(theta))
        front_speed = self.wheel_speed / math.cos(self.steering)
        front.velocity = (front_speed * math.cos(theta + self.steering), front_speed * math.sin(theta + self.steering))

    def base_link_pose(self):
        """Pose of base_link (the rear axle) ``(x, y, theta)``, m and rad."""
        theta = self.body.angle
        ahead = self.params.cg_ahead_of_rear_axle
        x, y = self.body.position
        return x - ahead * math.cos(theta), y - ahead * math.sin(theta), wrap_angle(theta)

    def base_link_velocity(self):
        """Velocity of base_link in its own frame ``(vx, vy, omega)``: forward, lateral (slip), yaw rate."""
        omega = self.body.angular_velocity
        v = self.body.velocity_at_local_point(self._rear)
        theta = self.body.angle
        c, s = math.cos(theta), math.sin(theta)
        return c * v.x + s * v.y, -s * v.x + c * v.y, omega
