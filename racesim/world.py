"""The physical world: static walls from the occupancy map, and unmapped obstacles, in a pymunk Space.

Walls are the faces of the map's blocked cells (occupied, and unknown by default) that border free cells, merged
into straight runs (:func:`wall_segments`), so the car collides with what the map shows. The lidar casts against
the same segments and reports a wall :attr:`World.wall_depth` (half a cell) past its face along the beam, the
filter's ray convention (``localization.raycast``): a range reaches half a cell past the beam's entry into the
first blocked cell, as in the lab's ScanSimulator2D and f1tenth_gym. So the simulated lidar with its noise off
returns the filter's ``exact`` ranges on the same map. Obstacles are boxes and circles that exist in the world
(they collide and are seen where they are) but not in the map the filter uses; they can appear, move and vanish.
The floor and the surfaces can differ from place to place too: :class:`FrictionPatch` es of another tyre friction
and :class:`DarkSurface` s that return no lidar echo from afar, both over a :class:`Rectangle` of the map frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pymunk

WALL_RADIUS_M = 0.01
COLLISION_CAR, COLLISION_WALL, COLLISION_OBSTACLE = 1, 2, 3


def wall_segments(grid):
    """The edges between the free and the blocked cells of a grid, merged into straight runs, as world segments.

    Every cell edge with a free cell on one side and a blocked one (or the map's outside) on the other is a wall;
    the edges along one grid line that touch form one segment. These are the faces where the filter's ray casting
    enters the first blocked cell, corners and staircases included (the Stata basement: about 9,000 segments in
    0.03 s).

    Parameters
    ----------
    grid : OccupancyGrid

    Returns
    -------
    ndarray of float64, shape (M, 4)
        Segments ``[x0, y0, x1, y1]`` in world metres (the grid's origin and yaw applied).
    """
    free = np.pad(grid.free, 1, constant_values=False)
    # vertical[r, c]: the edge x = c between columns c - 1 and c of row r; horizontal[r, c]: the edge y = r.
    vertical = free[1:-1, :-1] != free[1:-1, 1:]
    horizontal = free[:-1, 1:-1] != free[1:, 1:-1]
    col, first_row, end_row = edge_runs(vertical.T)
    row, first_col, end_col = edge_runs(horizontal)
    starts = np.concatenate([np.column_stack([col, first_row]), np.column_stack([first_col, row])])
    ends = np.concatenate([np.column_stack([col, end_row]), np.column_stack([end_col, row])])
    return np.column_stack([grid.grid_to_world(starts.astype(float)), grid.grid_to_world(ends.astype(float))])


def edge_runs(edges):
    """Maximal runs of True along axis 1 of a bool ``(n, m)`` array: ``(line, first, end)`` int arrays."""
    padded = np.zeros((edges.shape[0], edges.shape[1] + 2), dtype=np.int8)
    padded[:, 1:-1] = edges
    steps = np.diff(padded, axis=1)
    line, first = np.nonzero(steps == 1)
    _, end = np.nonzero(steps == -1)
    # np.nonzero scans row by row, so the k-th start and the k-th end belong to the same run.
    return line, first, end


@dataclass(frozen=True)
class Rectangle:
    """A rectangle in the map frame: its centre, its sides and the heading of its length.

    Attributes
    ----------
    x, y : float
        Centre, m.
    length, width : float
        Sides along and across ``theta``, m.
    theta : float
        Heading of the length side, rad.
    """

    x: float
    y: float
    length: float
    width: float
    theta: float = 0.0

    def __post_init__(self):
        if not all(math.isfinite(v) for v in (self.x, self.y, self.theta)):
            raise ValueError(f"rectangle: centre and heading must be finite, got {self!r}")
        if not (self.length > 0 and self.width > 0 and math.isfinite(self.length) and math.isfinite(self.width)):
            raise ValueError(f"rectangle: length and width must be positive lengths, got {self!r}")

    def to_local(self, points):
        """Points ``(N, 2)`` or ``(2,)`` of the map frame in the rectangle's own frame (centre, length along x)."""
        points = np.asarray(points, dtype=float)
        c, s = math.cos(self.theta), math.sin(self.theta)
        dx, dy = points[..., 0] - self.x, points[..., 1] - self.y
        return np.stack([c * dx + s * dy, -s * dx + c * dy], axis=-1)

    def to_map(self, local):
        """Points ``(N, 2)`` of the rectangle's own frame in the map frame; the inverse of :meth:`to_local`."""
        local = np.asarray(local, dtype=float)
        c, s = math.cos(self.theta), math.sin(self.theta)
        return np.column_stack([self.x + c * local[:, 0] - s * local[:, 1], self.y + s * local[:, 0] + c * local[:, 1]])

    def contains(self, points, margin=0.0):
        """Whether points ``(N, 2)`` or ``(2,)`` lie inside, boundary included; bool ``(N,)`` or ``()``.

        A positive ``margin`` (m) shrinks the rectangle on every side first (a circle of that radius fits inside
        where its centre is contained); a NaN point is outside.
        """
        local = self.to_local(points)
        with np.errstate(invalid="ignore"):
            inside_length = np.abs(local[..., 0]) <= self.length / 2 - margin
            return inside_length & (np.abs(local[..., 1]) <= self.width / 2 - margin)

    def corners(self):
        """The corners ``(4, 2)`` in the map frame, m, counter-clockwise."""
        return self.to_map(box_polygon(self.length, self.width))

    def distance(self, points):
        """Distance from points ``(N, 2)`` or ``(2,)`` to the rectangle, m: 0 inside; ``(N,)`` or ``()``."""
        outside = np.abs(self.to_local(points)) - [self.length / 2, self.width / 2]
        return np.linalg.norm(np.maximum(outside, 0.0), axis=-1)

    def overlaps(self, other):
        """Whether this rectangle and ``other`` share a point, boundary included (the separating axis test)."""
        corners = self.corners(), other.corners()
        for theta in (self.theta, other.theta):
            for axis in ((math.cos(theta), math.sin(theta)), (-math.sin(theta), math.cos(theta))):
                mine, theirs = corners[0] @ axis, corners[1] @ axis
                if mine.max() < theirs.min() or theirs.max() < mine.min():
                    return False
        return True

    def sample(self, count, rng, margin=0.0):
        """``count`` points ``(count, 2)`` uniform over the rectangle shrunk by ``margin`` (m), from ``rng``."""
        half = np.array([self.length / 2 - margin, self.width / 2 - margin])
        if np.any(half < 0):
            raise ValueError(f"rectangle {self!r} is narrower than twice the margin {margin} m")
        return self.to_map(rng.uniform(-half, half, (count, 2)))


@dataclass(frozen=True)
class FrictionPatch:
    """A patch of floor where the tyres grip with another friction coefficient (a wet or dusty spot).

    Attributes
    ----------
    region : Rectangle
        Where, map frame.
    friction : float
        Tyre-floor friction coefficient mu on the patch (the car's own ``friction`` elsewhere).
    """

    region: Rectangle
    friction: float

    def __post_init__(self):
        if not (self.friction > 0 and math.isfinite(self.friction)):
            raise ValueError(f"friction patch: friction must be a positive number, got {self.friction!r}")


@dataclass(frozen=True)
class DarkSurface:
    """Surfaces that send no lidar echo back from afar (black, light-absorbing walls).

    Attributes
    ----------
    max_range : float
        A beam that hits such a surface farther than this returns nothing, m.
    region : Rectangle or None
        The surfaces whose hit point lies inside are dark; None: every wall.
    """

    max_range: float
    region: Rectangle = None

    def __post_init__(self):
        if not (self.max_range > 0 and math.isfinite(self.max_range)):
            raise ValueError(f"dark surface: max_range must be a positive number of metres, got {self.max_range!r}")


@dataclass(frozen=True)
class Obstacle:
    """An unmapped obstacle: a box (``size = (length, width)``) or a circle (``radius``), at a pose.

    Attributes
    ----------
    name : str
    pose : tuple of 3 float
        Centre and heading, m and rad.
    size : tuple of 2 float or None
        Box side lengths, m.
    radius : float or None
        Circle radius, m.
    velocity : tuple of 3 float
        ``(vx, vy, omega)`` in the world frame, m/s and rad/s; obstacles move kinematically.
    """

    name: str
    pose: tuple
    size: tuple = None
    radius: float = None
    velocity: tuple = (0.0, 0.0, 0.0)

    def __post_init__(self):
        if (self.size is None) == (self.radius is None):
            raise ValueError(f"obstacle {self.name!r}: give either size (a box) or radius (a circle)")
        if self.size is not None and (len(self.size) != 2 or min(self.size) <= 0):
            raise ValueError(f"obstacle {self.name!r}: size must be two positive lengths, got {self.size!r}")
        if self.radius is not None and not self.radius > 0:
            raise ValueError(f"obstacle {self.name!r}: radius must be positive, got {self.radius!r}")


class World:
    """A pymunk Space with the map's walls as static segments and kinematic obstacles.

    Parameters
    ----------
    grid : OccupancyGrid
        The map the walls are traced from.
    segments : ndarray, shape (M, 4), optional
        Precomputed wall segments (from :func:`wall_segments`).

    Attributes
    ----------
    friction_patches : dict of str to FrictionPatch
        The floor's patches of another friction by name; where they overlap, the one added last holds.
    dark_surfaces : dict of str to DarkSurface
        The dark surfaces the lidar sees by name.
    """

    def __init__(self, grid, segments=None):
        self.grid = grid
        self.segments = wall_segments(grid) if segments is None else np.asarray(segments, dtype=float)
        self.space = pymunk.Space(threaded=False)
        self.space.threads = 1
        self.space.gravity = (0.0, 0.0)
        static = self.space.static_body
        shapes = []
        for x0, y0, x1, y1 in self.segments:
            shape = pymunk.Segment(static, (x0, y0), (x1, y1), WALL_RADIUS_M)
            shape.collision_type = COLLISION_WALL
            shape.elasticity = 0.3
            shape.friction = 0.6
            shapes.append(shape)
        self.space.add(*shapes)
        self._obstacles = {}
        self.friction_patches = {}
        self.dark_surfaces = {}

    @property
    def wall_depth(self):
        """How far past a wall's face the lidar sees it, metres: half a cell along the beam (the ray convention)."""
        return 0.5 * self.grid.resolution

    @property
    def obstacles(self):
        """The current obstacles by name."""
        return {name: item[0] for name, item in self._obstacles.items()}

    def add_obstacle(self, obstacle):
        """Place an obstacle (replacing one of the same name)."""
        self.remove_obstacle(obstacle.name)
        body = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        body.position = obstacle.pose[:2]
        body.angle = obstacle.pose[2]
        body.velocity = obstacle.velocity[:2]
        body.angular_velocity = obstacle.velocity[2]
        if obstacle.radius is not None:
            shape = pymunk.Circle(body, obstacle.radius)
        else:
            shape = pymunk.Poly.create_box(body, obstacle.size)
        shape.collision_type = COLLISION_OBSTACLE
        shape.elasticity = 0.3
        shape.friction = 0.6
        self.space.add(body, shape)
        self._obstacles[obstacle.name] = (obstacle, body, shape)

    def remove_obstacle(self, name):
        """Remove an obstacle by name; nothing happens if there is none."""
        if name in self._obstacles:
            _, body, shape = self._obstacles.pop(name)
            self.space.remove(body, shape)

    def set_obstacle_velocity(self, name, velocity):
        """Give an obstacle a new world-frame velocity ``(vx, vy)``, m/s (a person turning)."""
        self._obstacles[name][1].velocity = (float(velocity[0]), float(velocity[1]))

    def friction_at(self, points, default):
        """The floor's friction coefficient at points ``(N, 2)`` of the map frame: ``default`` off every patch.

        Returns
        -------
        ndarray of float64, shape (N,)
        """
        points = np.asarray(points, dtype=float)
        friction = np.full(points.shape[0], float(default))
        for patch in self.friction_patches.values():
            friction[patch.region.contains(points)] = patch.friction
        return friction

    def obstacle_name(self, shape):
        """The name of the obstacle a pymunk shape belongs to, or ``"wall"``."""
        for name, (_, _, own) in self._obstacles.items():
            if own is shape:
                return name
        return "wall"

    def obstacle_geometry(self):
        """Obstacles as the lidar sees them: circles ``(K, 3)`` ``[cx, cy, r]`` and box edges ``(P, 4)``."""
        circles, edges = [], []
        for obstacle, body, shape in self._obstacles.values():
            if obstacle.radius is not None:
                circles.append((body.position.x, body.position.y, obstacle.radius))
            else:
                corners = [body.local_to_world(v) for v in shape.get_vertices()]
                for a, b in zip(corners, corners[1:] + corners[:1], strict=True):
                    edges.append((a.x, a.y, b.x, b.y))
        return np.array(circles, dtype=float).reshape(-1, 3), np.array(edges, dtype=float).reshape(-1, 4)

    def obstacle_poses(self):
        """Current obstacle poses by name, ``{name: (x, y, theta)}``."""
        return {name: (b.position.x, b.position.y, b.angle) for name, (_, b, _) in self._obstacles.items()}

    def obstacle_velocities(self):
        """Current obstacle velocities by name, ``{name: (vx, vy)}``, world frame, m/s."""
        return {name: (b.velocity.x, b.velocity.y) for name, (_, b, _) in self._obstacles.items()}


def box_polygon(length, width, centre_ahead=0.0):
    """Corners ``(4, 2)`` of a box in its body frame, its centre ``centre_ahead`` m ahead of the origin."""
    half_l, half_w = length / 2, width / 2
    return [
        (centre_ahead - half_l, -half_w),
        (centre_ahead + half_l, -half_w),
        (centre_ahead + half_l, half_w),
        (centre_ahead - half_l, half_w),
    ]


def footprint_is_free(grid, pose, polygon, samples_per_edge=8):
    """Whether a polygon (body frame ``(K, 2)``) placed at ``pose`` lies entirely in free cells (edges sampled)."""
    corners = np.asarray(polygon, dtype=float)
    c, s = math.cos(pose[2]), math.sin(pose[2])
    points = []
    for a, b in zip(corners, np.roll(corners, -1, axis=0), strict=True):
        for f in np.linspace(0.0, 1.0, samples_per_edge, endpoint=False):
            points.append(a + f * (b - a))
    points = np.array(points)
    world = np.column_stack(
        [pose[0] + c * points[:, 0] - s * points[:, 1], pose[1] + s * points[:, 0] + c * points[:, 1]]
    )
    return bool(np.all(grid.is_free(world)))
