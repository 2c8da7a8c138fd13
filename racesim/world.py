"""The physical world: static walls traced from the occupancy map, and unmapped obstacles, in a pymunk Space.

Walls are the boundaries of the map's blocked cells (occupied, and unknown by default), traced with
``pymunk.autogeometry.march_hard`` and simplified with ``simplify_curves``, so the car collides with what the map
shows. The same segments feed the lidar, so it sees what the car hits. Obstacles are boxes and circles that exist
in the world (they collide and are seen) but not in the map the filter uses; they can appear, move and vanish.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pymunk
import pymunk.autogeometry as autogeometry

WALL_TILE_CELLS = 32
WALL_RADIUS_M = 0.01
COLLISION_CAR, COLLISION_WALL, COLLISION_OBSTACLE = 1, 2, 3


def wall_segments(grid, tolerance_cells=1.0, tile_cells=WALL_TILE_CELLS):
    """Trace the boundaries of a grid's blocked cells as world line segments.

    The map is marched tile by tile, skipping tiles that are all free or all blocked (most of a building map), so
    that the Stata basement traces in about a second. The map's edge counts as blocked.

    Parameters
    ----------
    grid : OccupancyGrid
    tolerance_cells : float
        Simplification tolerance of ``simplify_curves``, cells. One cell straightens the staircases that a
        raster makes of diagonal walls (a third of the segments of half a cell on the Stata map, so a faster
        lidar) and keeps every wall within a cell of the map's.
    tile_cells : int
        Tile side, cells.

    Returns
    -------
    ndarray, shape (M, 4)
        Segments ``[x0, y0, x1, y1]`` in world metres.
    """
    padded = np.pad(grid.blocked, 1, constant_values=True).astype(np.float64)
    rows = padded.tolist()  # list indexing is the cheapest lookup for march_hard's per-sample callback

    def sample(point):
        return rows[int(point[1] + 0.5)][int(point[0] + 0.5)]

    height, width = padded.shape
    polylines = []
    for y0 in range(0, height - 1, tile_cells):
        for x0 in range(0, width - 1, tile_cells):
            y1, x1 = min(y0 + tile_cells, height - 1), min(x0 + tile_cells, width - 1)
            tile = padded[y0 : y1 + 1, x0 : x1 + 1]
            if tile.min() == tile.max():
                continue
            bounds = pymunk.BB(x0, y0, x1, y1)
            polylines.extend(autogeometry.march_hard(bounds, x1 - x0 + 1, y1 - y0 + 1, 0.5, sample))
    segments = []
    for polyline in polylines:
        points = np.array([(p.x, p.y) for p in autogeometry.simplify_curves(polyline, tolerance_cells)])
        segments.append(np.hstack([points[:-1], points[1:]]))
    if not segments:
        return np.zeros((0, 4))
    # Sample s of the padded grid is the centre of cell s - 1, at grid coordinate s - 0.5.
    cells = np.vstack(segments) - 0.5
    starts = grid.grid_to_world(cells[:, :2])
    ends = grid.grid_to_world(cells[:, 2:])
    return np.hstack([starts, ends])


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
