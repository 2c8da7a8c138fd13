"""A scripted command timeline: piecewise-constant speed and steering, each held from its time to the next."""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass


@dataclass(frozen=True)
class ScriptedSettings:
    """Settings of the scripted driver.

    Attributes
    ----------
    commands : tuple of (time s, speed m/s, steering rad)
        In increasing time; before the first command the car stands still.
    """

    commands: tuple

    @classmethod
    def from_table(cls, reader, base_dir):
        commands = []
        for entry in reader.tables("commands"):
            commands.append(
                (
                    entry.number("at_s", minimum=0.0),
                    entry.number("speed_mps"),
                    math.radians(entry.number("steering_deg", 0.0)),
                )
            )
            entry.finish()
        if not commands:
            reader.fail("commands", "at least one [[driver.commands]] table with at_s and speed_mps", [])
        times = [c[0] for c in commands]
        if times != sorted(times):
            reader.fail("commands", "commands in increasing at_s", times)
        return cls(commands=tuple(commands))


class Scripted:
    """Replays :class:`ScriptedSettings` commands (pose and scan are not used)."""

    uses_scan = False

    def __init__(self, settings, car):
        self.settings = settings
        self._times = [c[0] for c in settings.commands]

    def command(self, time, pose, scan):
        """``(speed, steering)`` of the latest command at or before ``time``."""
        index = bisect.bisect_right(self._times, time) - 1
        if index < 0:
            return 0.0, 0.0
        _, speed, steering = self.settings.commands[index]
        return speed, steering
