"""Draw the project's default map: a basement-like loop of hallways.

Waypoints on the loop centreline, world metres, in driving order
(counter-clockwise, starting at the default start pose (0, 0, 0) heading +x);
they are ``LOOP_WAYPOINTS_M`` and the loop closes back to ``start``::

    start               (  0.0,  0.0)
    south-east corner   ( 27.0,  0.0)
    pillar hall         ( 27.0, 16.5)
    north-east corner   ( 27.0, 30.0)
    north jog, south    (  6.0, 30.0)
    north jog, north    (  6.0, 36.0)
    north-west corner   (-25.0, 36.0)
    west jog, north     (-25.0, 16.0)
    west jog, south     (-21.0, 16.0)
    south-west corner   (-21.0,  0.0)

The building is about 60 m x 40 m, drawn at 0.05 m/pixel with a margin of
about 1 m: a loop of 2.2 m wide hallways with a jog in its north and its west
side (so that no flip or rotation maps it onto itself), a 45-degree diagonal
corridor across the inside, a hall with four square pillars on the east side,
four small rooms behind 0.9 m doorways and four 1 m deep alcoves. Inner
corners are chamfered so the car (0.58 m x 0.31 m, turning radius ~0.9 m) can
drive the loop. As in a SLAM map, free space is white (254), a 3 px black
wall line (0) borders it and everything behind the walls is unknown grey (205).

Rerun with ``python -m localization.maps.draw_basement_loop``: it checks that
the waypoint path keeps 0.6 m from walls and unknown cells, rewrites
``basement_loop.png`` and ``basement_loop.yaml`` (ROS map_server format) next
to this file and prints a short summary. The output is deterministic.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import numpy.typing as npt
from PIL import Image

RESOLUTION_M = 0.05
ORIGIN_M = (-28.5, -3.5)  # world (x, y) of the image's bottom-left pixel corner
SIZE_PX = (1250, 860)  # image (width, height)
HALLWAY_WIDTH_M = 2.2
CHAMFER_M = 1.0  # leg length of the triangle cut at inner corners
WALL_PX = 3
DOOR_WIDTH_M = 0.9
PILLAR_SIZE_M = 0.4
PILLAR_PASSAGE_M = 0.8
WAYPOINT_CLEARANCE_M = 0.6

FREE, WALL, UNKNOWN = 254, 0, 205

NAMED_WAYPOINTS_M = [
    ("start", (0.0, 0.0)),
    ("south-east corner", (27.0, 0.0)),
    ("pillar hall", (27.0, 16.5)),
    ("north-east corner", (27.0, 30.0)),
    ("north jog, south", (6.0, 30.0)),
    ("north jog, north", (6.0, 36.0)),
    ("north-west corner", (-25.0, 36.0)),
    ("west jog, north", (-25.0, 16.0)),
    ("west jog, south", (-21.0, 16.0)),
    ("south-west corner", (-21.0, 0.0)),
]
LOOP_WAYPOINTS_M = [xy for _, xy in NAMED_WAYPOINTS_M]

DIAGONAL_M = ((-12.0, 0.0), (18.0, 30.0))  # joins the south and north hallways
PILLAR_HALL_M = (25.9, 11.0, 32.5, 22.5)  # (x0, y0, x1, y1), widens the east hallway
PILLARS_M = [(29.0, 13.0), (31.0, 15.5), (29.0, 18.0), (31.0, 20.5)]
# name, room (x0, y0, x1, y1), doorway centre on the 0.2 m wall to the hallway
ROOMS_M = [
    ("storage room", (4.0, 1.3, 9.0, 5.3), (6.45, 1.2)),
    ("boiler room", (22.5, 3.0, 25.7, 7.0), (25.8, 5.0)),
    ("laundry room", (-23.7, 22.0, -19.7, 26.0), (-23.8, 24.0)),
    ("bike room", (-10.0, 30.5, -5.0, 34.7), (-7.5, 34.8)),
]
# name, recess (x0, y0, x1, y1) overlapping its hallway by 0.1 m
ALCOVES_M = [
    ("south hallway", (-17.0, -2.1, -15.8, -1.0)),
    ("east hallway", (24.9, 24.0, 26.0, 25.2)),
    ("north hallway", (-15.0, 37.0, -13.8, 38.1)),
    ("west hallway", (-27.1, 27.0, -26.0, 28.2)),
]


def _unit(vector: np.ndarray) -> np.ndarray:
    """Return ``vector`` scaled to length 1."""
    return vector / np.hypot(*vector)


class Canvas:
    """Boolean free-space grid drawn in world metres.

    Row 0 is the bottom (minimum y) edge, so the grid is flipped only once,
    in :meth:`to_image`. A cell is carved when its centre lies in a shape.

    Parameters
    ----------
    origin : tuple of float
        World (x, y) of the bottom-left corner of the bottom-left cell, metres.
    size_px : tuple of int
        Grid (width, height) in cells.
    resolution : float
        Cell size, metres.
    """

    def __init__(self, origin: tuple[float, float], size_px: tuple[int, int], resolution: float) -> None:
        width, height = size_px
        self.origin = origin
        self.resolution = resolution
        self.x = origin[0] + (np.arange(width) + 0.5) * resolution
        self.y = origin[1] + (np.arange(height) + 0.5) * resolution
        self.free = np.zeros((height, width), dtype=bool)
        self.pillars = np.zeros((height, width), dtype=bool)

    def rectangle_mask(self, x0: float, y0: float, x1: float, y1: float) -> np.ndarray:
        """Return the mask of cells whose centres lie in an axis-aligned rectangle.

        Parameters
        ----------
        x0, y0, x1, y1 : float
            Lower-left and upper-right corners, metres.

        Returns
        -------
        numpy.ndarray of bool
            Mask with the grid's shape.
        """
        in_x = (self.x >= x0) & (self.x <= x1)
        in_y = (self.y >= y0) & (self.y <= y1)
        return in_y[:, None] & in_x[None, :]

    def carve_rectangle(self, x0: float, y0: float, x1: float, y1: float) -> None:
        """Mark an axis-aligned rectangle (corners in metres) as free."""
        self.free |= self.rectangle_mask(x0, y0, x1, y1)

    def carve_polygon(self, points: npt.ArrayLike) -> None:
        """Mark a convex polygon as free.

        Parameters
        ----------
        points : sequence of (float, float)
            Vertices in metres, in either winding order.
        """
        points = np.asarray(points, dtype=float)
        x, y = self.x[None, :], self.y[:, None]
        left = right = True
        for p, q in zip(points, np.roll(points, -1, axis=0), strict=True):
            cross = (q[0] - p[0]) * (y - p[1]) - (q[1] - p[1]) * (x - p[0])
            left = left & (cross >= 0)
            right = right & (cross <= 0)
        self.free |= left | right

    def carve_segment(self, a: npt.ArrayLike, b: npt.ArrayLike, width: float, extend: float = 0.0) -> None:
        """Mark a straight corridor centred on the segment a-b as free.

        Parameters
        ----------
        a, b : tuple of float
            Centreline end points (x, y), metres.
        width : float
            Corridor width, metres.
        extend : float, optional
            Length added beyond both ends, metres; half the width fills the
            outer corner where two corridors meet.
        """
        a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
        direction = _unit(b - a)
        side = np.array([-direction[1], direction[0]]) * width / 2
        a, b = a - extend * direction, b + extend * direction
        self.carve_polygon([a + side, a - side, b - side, b + side])

    def chamfer_corner(self, a: npt.ArrayLike, v: npt.ArrayLike, b: npt.ArrayLike, width: float, size: float) -> None:
        """Cut off the inner corner where the corridors a-v and v-b meet.

        Parameters
        ----------
        a, v, b : tuple of float
            Centreline points (x, y), metres; the corridors meet at ``v``.
        width : float
            Width of both corridors, metres.
        size : float
            Leg length of the cut triangle along each inner wall, metres.
            Nothing is cut where a, v and b are collinear.
        """
        a, v, b = (np.asarray(p, dtype=float) for p in (a, v, b))
        d1, d2 = _unit(v - a), _unit(b - v)
        turn = np.sign(d1[0] * d2[1] - d1[1] * d2[0])  # +1 left, -1 right
        if turn == 0:
            return
        n1, n2 = np.array([-d1[1], d1[0]]), np.array([-d2[1], d2[0]])
        # the point half a width from both centrelines, inside the turn
        corner = v + turn * width / 2 * (n1 + n2) / (1 + n1 @ n2)
        self.carve_polygon([corner, corner - size * d1, corner + size * d2])

    def add_pillar(self, x: float, y: float, size: float, passage: float) -> None:
        """Place a solid square pillar in free space.

        Parameters
        ----------
        x, y : float
            Pillar centre, metres.
        size : float
            Side length, metres.
        passage : float
            Free passage required on every side, metres.

        Raises
        ------
        ValueError
            If anything but free space lies within ``passage`` of the pillar.
        """
        reach = size / 2 + passage
        if not self.free[self.rectangle_mask(x - reach, y - reach, x + reach, y + reach)].all():
            raise ValueError(f"pillar at ({x}, {y}) leaves less than {passage} m of passage")
        pillar = self.rectangle_mask(x - size / 2, y - size / 2, x + size / 2, y + size / 2)
        self.free &= ~pillar
        self.pillars |= pillar

    def to_image(self, wall_px: int) -> np.ndarray:
        """Render the grid as a map_server image.

        Parameters
        ----------
        wall_px : int
            Wall thickness: non-free cells within this many cells of free
            space become wall, the rest stay unknown.

        Returns
        -------
        numpy.ndarray of uint8
            Image whose top row is the maximum-y edge.
        """
        height, width = self.free.shape
        padded = np.pad(self.free, wall_px)
        near_free = np.zeros_like(self.free)
        for dr in range(2 * wall_px + 1):
            for dc in range(2 * wall_px + 1):
                if (dr - wall_px) ** 2 + (dc - wall_px) ** 2 <= wall_px**2:
                    near_free |= padded[dr : dr + height, dc : dc + width]
        image = np.full(self.free.shape, UNKNOWN, dtype=np.uint8)
        image[near_free | self.pillars] = WALL
        image[self.free] = FREE
        return np.flipud(image)


def draw_basement() -> tuple[Canvas, list[str]]:
    """Draw the basement map.

    Returns
    -------
    canvas : Canvas
        The drawn map.
    features : list of str
        One line per drawn feature, for the summary.
    """
    canvas = Canvas(ORIGIN_M, SIZE_PX, RESOLUTION_M)
    width = HALLWAY_WIDTH_M
    loop = LOOP_WAYPOINTS_M
    for a, v, b in zip(loop[-1:] + loop[:-1], loop, loop[1:] + loop[:1], strict=True):
        canvas.carve_segment(v, b, width, extend=width / 2)
        canvas.chamfer_corner(a, v, b, width, CHAMFER_M)
    features = [f"loop of {width} m hallways through {len(loop)} waypoints, jogs on the north and west sides"]

    south, north = DIAGONAL_M
    canvas.carve_segment(south, north, width)
    # the diagonal meets the loop at 45 degrees: chamfer the two acute corners
    canvas.chamfer_corner((south[0] + 1.0, south[1]), south, north, width, CHAMFER_M)
    canvas.chamfer_corner((north[0] - 1.0, north[1]), north, south, width, CHAMFER_M)
    features.append(f"diagonal corridor {south} -> {north}")

    canvas.carve_rectangle(*PILLAR_HALL_M)
    x0, y0, x1, y1 = PILLAR_HALL_M
    features.append(f"pillar hall x {x0}..{x1}, y {y0}..{y1}")

    for name, (x0, y0, x1, y1), (dx, dy) in ROOMS_M:
        canvas.carve_rectangle(x0, y0, x1, y1)
        half = DOOR_WIDTH_M / 2
        canvas.carve_rectangle(dx - half, dy - half, dx + half, dy + half)
        features.append(f"{name} {x1 - x0:.1f} x {y1 - y0:.1f} m, {DOOR_WIDTH_M} m doorway at ({dx}, {dy})")

    for name, (x0, y0, x1, y1) in ALCOVES_M:
        canvas.carve_rectangle(x0, y0, x1, y1)
        features.append(f"alcove off the {name} at x {x0}..{x1}, y {y0}..{y1}")

    for x, y in PILLARS_M:
        canvas.add_pillar(x, y, PILLAR_SIZE_M, PILLAR_PASSAGE_M)
        features.append(f"{PILLAR_SIZE_M} m pillar at ({x}, {y})")
    return canvas, features


def path_clearance(canvas: Canvas, waypoints: list[tuple[float, float]]) -> float:
    """Return the clearance of the closed waypoint path.

    Parameters
    ----------
    canvas : Canvas
        The drawn map.
    waypoints : list of (float, float)
        Closed path, metres; the last point joins back to the first.

    Returns
    -------
    float
        Smallest distance, metres, from the path to a non-free cell (its
        centre less half a cell), over every segment and so every waypoint.
    """
    x, y = canvas.x[None, :], canvas.y[:, None]
    blocked = ~canvas.free
    nearest = np.inf
    for (px, py), (qx, qy) in zip(waypoints, waypoints[1:] + waypoints[:1], strict=True):
        dx, dy = qx - px, qy - py
        t = np.clip(((x - px) * dx + (y - py) * dy) / (dx * dx + dy * dy), 0.0, 1.0)
        distance = np.hypot(x - px - t * dx, y - py - t * dy)
        nearest = min(nearest, distance[blocked].min())
    return nearest - canvas.resolution / 2


def main() -> None:
    """Draw the map, check the waypoint path, write the PNG and YAML, print a summary."""
    canvas, features = draw_basement()
    clearance = path_clearance(canvas, LOOP_WAYPOINTS_M)
    if clearance < WAYPOINT_CLEARANCE_M:
        raise ValueError(f"waypoint path comes within {clearance:.2f} m of a wall or unknown cell")

    directory = Path(__file__).resolve().parent
    image = canvas.to_image(WALL_PX)
    Image.fromarray(image).save(directory / "basement_loop.png", optimize=True)
    (directory / "basement_loop.yaml").write_text(
        "image: basement_loop.png\n"
        f"resolution: {RESOLUTION_M}\n"
        f"origin: [{ORIGIN_M[0]}, {ORIGIN_M[1]}, 0.0]\n"
        "negate: 0\n"
        "occupied_thresh: 0.65\n"
        "free_thresh: 0.196\n"
        "mode: trinary\n"
    )

    height, width = image.shape
    free_cells = int(canvas.free.sum())
    print(f"wrote {directory / 'basement_loop.png'} and basement_loop.yaml")
    print(f"image {width} x {height} px at {RESOLUTION_M} m/px, origin {ORIGIN_M}")
    print(f"free cells: {free_cells} ({free_cells * RESOLUTION_M**2:.0f} m^2)")
    print(f"waypoint path clearance: {clearance:.2f} m (required {WAYPOINT_CLEARANCE_M} m)")
    print("features:")
    for feature in features:
        print(f"  - {feature}")


if __name__ == "__main__":
    main()
