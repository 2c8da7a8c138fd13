"""Drivers: what turns the car's pose (true or estimated) or its scan into speed and steering commands.

Every driver has ``command(time, pose, scan) -> (speed m/s, steering rad)``, called at the driver's control rate
with the pose it steers on and the latest LaserScan (or None before the first).
"""

from __future__ import annotations

from experiments.drivers.pure_pursuit import PurePursuit, PurePursuitSettings
from experiments.drivers.scripted import Scripted, ScriptedSettings
from experiments.drivers.wall_follower import WallFollower, WallFollowerSettings

DRIVERS = {
    "pure_pursuit": (PurePursuitSettings, PurePursuit),
    "wall_follower": (WallFollowerSettings, WallFollower),
    "scripted": (ScriptedSettings, Scripted),
}
"""Driver kind (the scenario's ``driver.kind``) -> (settings class, driver class)."""


def build_driver(settings, car):
    """The driver for a settings object from :data:`DRIVERS`."""
    for settings_class, driver_class in DRIVERS.values():
        if isinstance(settings, settings_class):
            return driver_class(settings, car)
    raise TypeError(f"no driver takes settings of type {type(settings).__name__}")
