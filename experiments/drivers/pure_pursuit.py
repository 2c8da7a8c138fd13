"""Pure pursuit along a path of waypoints, slowing in turns so that the tyres keep their grip.

The car's pose is its rear axle (base_link). Each call finds the nearest path point a little ahead of the last one
(so the car never skips part of a loop that passes near itself), picks the goal point ``lookahead`` further along
the path, and steers on the arc through it: ``delta = atan(2 L sin(alpha) / lookahead)``.

The speed follows a profile planned once along the path: at each point the path's curvature, taken as the change
of heading over a window of two lookaheads (the car cuts a corner on an arc about that long), caps the speed at
``sqrt(max_lateral_acceleration / curvature)``; a backward pass then limits each point to what braking at
``max_braking`` can reach by the next, so the car slows before a corner rather than in it, and a forward pass to
what ``max_acceleration`` can reach from the previous one, so that the car speeds up without spinning its wheels
(an open path starts at ``START_SPEED_MPS``).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from experiments.tables import ScenarioError
from localization.geometry import wrap_angle

PATH_SPACING_M = 0.05
SEARCH_AHEAD_M = 3.0
"""The nearest path point is looked for this far ahead of the last one."""
LOST_PATH_M = 2.0
"""Farther than this from that stretch of path, the whole path is searched."""
START_SPEED_MPS = 1.0
"""Planned speed at the first point of an open path."""


@dataclass(frozen=True)
class PurePursuitSettings:
    """Settings of the pure pursuit driver.

    Attributes
    ----------
    waypoints : tuple of (x, y)
        Path corners in the map frame, m.
    speed : float
        Set speed on straights, m/s.
    lookahead : float
        Distance from the rear axle to the goal point, m.
    max_lateral_acceleration : float
        Cap on ``v^2 * curvature``, m/s^2 (the RSS car's tyres give about ``mu g = 6.9``).
    max_braking, max_acceleration : float
        Deceleration and acceleration the speed profile plans with, m/s^2.
    loop : bool
        Whether the path closes (the last waypoint joins the first) and is driven round and round.
    """

    waypoints: tuple
    speed: float = 2.5
    lookahead: float = 1.2
    max_lateral_acceleration: float = 4.0
    max_braking: float = 4.0
    max_acceleration: float = 3.0
    loop: bool = True

    @classmethod
    def from_table(cls, reader, base_dir):
        """Read ``waypoints`` (or ``path``, a CSV file of ``x,y`` rows relative to ``base_dir``) and the rest; a route
        shorter than :data:`PATH_SPACING_M` (all its points in one place) is refused: it has no points to follow."""
        path = reader.string("path", None)
        if path is not None:
            if "waypoints" in reader.table:
                reader.fail("path", "either path or waypoints, not both", path)
            waypoints = read_path_file(Path(base_dir) / path, f"{reader.source}: {reader.key_path('path')}")
        else:
            waypoints = reader.points("waypoints")
        settings = cls(
            waypoints=waypoints,
            speed=reader.number("speed_mps", cls.speed, positive=True),
            lookahead=reader.number("lookahead_m", cls.lookahead, positive=True),
            max_lateral_acceleration=reader.number(
                "max_lateral_acceleration_mps2", cls.max_lateral_acceleration, positive=True
            ),
            max_braking=reader.number("max_braking_mps2", cls.max_braking, positive=True),
            max_acceleration=reader.number("max_acceleration_mps2", cls.max_acceleration, positive=True),
            loop=reader.boolean("loop", cls.loop),
        )
        if settings.length_m < PATH_SPACING_M:
            reader.fail(
                "waypoints" if path is None else "path",
                f"a route at least {PATH_SPACING_M:g} m long (the driver follows points every {PATH_SPACING_M:g} m "
                "along it)",
                [list(point) for point in waypoints],
            )
        return settings

    @property
    def length_m(self):
        """The route's length through the waypoints, closed if ``loop``, m."""
        corners = np.array(self.waypoints + self.waypoints[:1] if self.loop else self.waypoints)
        return float(np.hypot(*np.diff(corners, axis=0).T).sum())


def read_path_file(path, what):
    """Waypoints from a CSV file of ``x,y`` rows in metres (a header row and ``#`` comments allowed)."""
    try:
        rows = [line.split("#")[0].strip() for line in Path(path).read_text().splitlines()]
    except OSError as exc:
        raise ScenarioError(f"{what}: cannot read path file {path}: {exc.strerror}") from None
    points = []
    for number, row in enumerate(rows, start=1):
        if not row:
            continue
        fields = row.split(",")
        try:
            x, y = (float(v) for v in fields)
        except ValueError:
            if not points and number == 1:
                continue  # a header
            raise ScenarioError(f"{path}: line {number}: expected two numbers x,y in metres, got {row!r}") from None
        points.append((x, y))
    if len(points) < 2:
        raise ScenarioError(f"{path}: expected at least two x,y rows, found {len(points)}")
    return tuple(points)


def densify(waypoints, loop, spacing_m=PATH_SPACING_M):
    """Points ``(K, 2)`` every ``spacing_m`` along the polyline through ``waypoints`` (closed if ``loop``)."""
    corners = np.asarray(waypoints, dtype=float)
    if loop:
        corners = np.vstack([corners, corners[:1]])
    points = []
    for a, b in itertools.pairwise(corners):
        count = max(1, round(np.hypot(*(b - a)) / spacing_m))
        points.append(a + np.arange(count)[:, None] / count * (b - a))
    if not loop:
        points.append(corners[-1:])
    return np.vstack(points)


class PurePursuit:
    """Pure pursuit driver.

    Parameters
    ----------
    settings : PurePursuitSettings
    car : racesim.car.CarParams
        Wheelbase and steering limit.
    """

    uses_scan = False

    def __init__(self, settings, car):
        self.settings = settings
        self.wheelbase = car.wheelbase
        self.max_steering = car.max_steering
        self.path = densify(settings.waypoints, settings.loop)
        steps = np.hypot(*np.diff(self.path, axis=0).T)
        self.spacing_m = float(np.mean(steps))
        self.length_m = settings.length_m
        self.speed_profile = speed_profile(self.path, settings, self.spacing_m)
        self._search_points = round(SEARCH_AHEAD_M / self.spacing_m)
        self._goal_points = round(3 * settings.lookahead / self.spacing_m)
        # The path continued past its end (round the loop, or held at the last point), so that the stretches
        # searched ahead of any index are plain slices.
        extra = max(self._search_points, self._goal_points)
        tail = np.resize(self.path, (extra, 2)) if settings.loop else np.repeat(self.path[-1:], extra, axis=0)
        self._padded = np.vstack([self.path, tail])
        self.index = 0
        self.laps = 0

    @property
    def progress_m(self):
        """Distance driven along the path since the start, m."""
        return (self.laps * len(self.path) + self.index) * self.spacing_m

    def _advance_nearest(self, x, y):
        n = len(self.path)
        stretch = self._padded[self.index : self.index + self._search_points]
        squared = (stretch[:, 0] - x) ** 2 + (stretch[:, 1] - y) ** 2
        k = int(np.argmin(squared))
        if squared[k] > LOST_PATH_M**2:
            # The car is far from where it was on the path (kidnapped, or pushed off): look along all of it.
            self.index = int(np.argmin((self.path[:, 0] - x) ** 2 + (self.path[:, 1] - y) ** 2))
            return
        nearest = (self.index + k) % n if self.settings.loop else min(self.index + k, n - 1)
        if nearest < self.index:
            self.laps += 1
        self.index = nearest

    def steering(self, pose):
        """Steering angle, rad, towards the goal point for base_link ``pose`` ``(3,)``."""
        x, y, theta = float(pose[0]), float(pose[1]), float(pose[2])
        self._advance_nearest(x, y)
        stretch = self._padded[self.index : self.index + self._goal_points]
        beyond = np.flatnonzero((stretch[:, 0] - x) ** 2 + (stretch[:, 1] - y) ** 2 >= self.settings.lookahead**2)
        goal = stretch[beyond[0] if beyond.size else -1]
        alpha = wrap_angle(math.atan2(goal[1] - y, goal[0] - x) - theta)
        steering = math.atan2(2.0 * self.wheelbase * math.sin(alpha), self.settings.lookahead)
        return min(max(steering, -self.max_steering), self.max_steering)

    def command(self, time, pose, scan):
        """``(speed m/s, steering rad)`` for the car at ``pose`` ``(3,)``; stops at the end of an open path."""
        steering = self.steering(pose)
        if not self.settings.loop and self.index >= len(self.path) - 1:
            return 0.0, steering
        return float(self.speed_profile[self.index]), steering


def speed_profile(path, settings, spacing_m):
    """Planned speed ``(K,)`` m/s at each point of ``path`` ``(K, 2)`` (see the module docstring)."""
    n, loop = len(path), settings.loop
    following = np.roll(path, -1, axis=0) if loop else np.vstack([path[1:], 2 * path[-1:] - path[-2:-1]])
    step = following - path
    headings = np.arctan2(step[:, 1], step[:, 0])
    turn = np.abs(wrap_angle(np.diff(headings, append=headings[:1] if loop else headings[-1:])))
    window = max(1, min(round(settings.lookahead / spacing_m), n // 3))
    padded = np.concatenate([turn, turn, turn]) if loop else np.concatenate([np.zeros(n), turn, np.zeros(n)])
    cumulative = np.concatenate([[0.0], np.cumsum(padded)])
    centre = np.arange(n) + n
    curvature = (cumulative[centre + window] - cumulative[centre - window]) / (2 * window * spacing_m)
    with np.errstate(divide="ignore"):
        speed = np.minimum(settings.speed, np.sqrt(settings.max_lateral_acceleration / curvature))
    if not loop:
        speed[-1] = 0.0
    braking = 2 * settings.max_braking * spacing_m
    for i in list(range(n - 1, -1, -1)) * (2 if loop else 1):
        if loop or i < n - 1:
            speed[i] = min(speed[i], math.sqrt(speed[(i + 1) % n] ** 2 + braking))
    # From a walking pace at the start of an open path; round a loop, from the speed at its end.
    acceleration = 2 * settings.max_acceleration * spacing_m
    previous = speed[-1] if loop else START_SPEED_MPS
    for i in range(n):
        speed[i] = min(speed[i], math.sqrt(previous**2 + acceleration))
        previous = speed[i]
    return speed
