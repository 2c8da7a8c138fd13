"""Drawing the simulator: a top-down view of the map around the car, its lidar scan and a particle cloud.

:class:`Renderer` draws a :class:`Scene` (the car's pose and footprint, the last scan and where it was taken, and
optionally particles) on a matplotlib Agg canvas and returns an ``(H, W, 3)`` uint8 RGB image, cropped to a square
window centred on the car. Agg needs no display, so ``rgb_array`` rendering works on a headless machine.
:class:`HumanWindow` shows such images in an interactive matplotlib window; with a non-interactive backend (no
display) it shows nothing and says so once in the log.

matplotlib is imported inside the functions only: importing racesim never imports it (the architecture rule).
The map is drawn from :func:`map_raster`, which samples the occupancy grid on a world-aligned pixel raster, so maps
with a rotated origin (the Stata basement's yaw of 3.14) are drawn the right way round.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

FREE_RGB = (255, 255, 255)
OCCUPIED_RGB = (40, 40, 40)
UNKNOWN_RGB = (190, 190, 190)
CAR_COLOUR = "#1f5fbf"
RAY_COLOUR = "#f4a261"
HIT_COLOUR = "#d62828"
PARTICLE_COLOUR = "#2a9d8f"
NON_INTERACTIVE_BACKENDS = ("agg", "cairo", "pdf", "pgf", "ps", "svg", "template")

_log = logging.getLogger(__name__)


def map_raster(grid, x_range, y_range, pixel_m):
    """The map sampled at the centres of a world-aligned pixel raster.

    Parameters
    ----------
    grid : OccupancyGrid
    x_range, y_range : tuple of 2 float
        World extent ``(min, max)`` of the raster, m.
    pixel_m : float
        Pixel edge, m.

    Returns
    -------
    ndarray of uint8, shape (H, W, 3)
        Free cells white, occupied cells dark, unknown cells and everything off the map grey; row 0 is the
        raster's top (largest y), ready for ``imshow(..., extent=(x0, x1, y0, y1))``.
    """
    (x0, x1), (y0, y1) = x_range, y_range
    width = max(1, math.ceil((x1 - x0) / pixel_m))
    height = max(1, math.ceil((y1 - y0) / pixel_m))
    xs = x0 + (np.arange(width) + 0.5) * (x1 - x0) / width
    ys = y1 - (np.arange(height) + 0.5) * (y1 - y0) / height
    points = np.column_stack([np.tile(xs, height), np.repeat(ys, width)])
    cells = grid.world_to_cell(points)
    inside = grid.contains_cell(cells)
    col = np.where(inside, cells[:, 0], 0)
    row = np.where(inside, cells[:, 1], 0)
    image = np.empty((points.shape[0], 3), dtype=np.uint8)
    image[:] = UNKNOWN_RGB
    image[inside & grid.known[row, col]] = FREE_RGB
    image[inside & grid.occupied[row, col]] = OCCUPIED_RGB
    return image.reshape(height, width, 3)


def transform_points(pose, points):
    """Body-frame points ``(K, 2)`` placed at a world pose ``[x, y, theta]``; world points ``(K, 2)``."""
    points = np.asarray(points, dtype=float)
    c, s = math.cos(pose[2]), math.sin(pose[2])
    return np.column_stack(
        [pose[0] + c * points[:, 0] - s * points[:, 1], pose[1] + s * points[:, 0] + c * points[:, 1]]
    )


@dataclass(frozen=True, eq=False)
class Scene:
    """What one frame shows.

    Attributes
    ----------
    pose : ndarray, shape (3,)
        base_link pose of the car, map frame, m and rad.
    footprint : ndarray, shape (K, 2)
        The car's outline in base_link, m.
    scan : LaserScan or None
        The last scan.
    laser_pose : ndarray, shape (3,) or None
        World pose of the laser frame when ``scan`` was taken.
    particles : ndarray, shape (N, 3) or None
        Particle poses to draw, map frame.
    """

    pose: np.ndarray
    footprint: np.ndarray
    scan: object = None
    laser_pose: np.ndarray = None
    particles: np.ndarray = None


class Renderer:
    """Draws scenes of one map as RGB images on a reusable matplotlib Agg canvas.

    Parameters
    ----------
    grid : OccupancyGrid
    window_m : float or None
        Side of the square window centred on the car, m; None draws the whole map.
    size_px : int
        Width of the image in pixels (the height follows the window's aspect).
    ray_stride : int
        Draw every ``ray_stride``-th beam as a ray (every beam's return is drawn as a point).
    """

    def __init__(self, grid, window_m=12.0, size_px=480, ray_stride=4):
        if window_m is not None and not (math.isfinite(window_m) and window_m > 0):
            raise ValueError(f"window_m must be a positive number of metres or None, got {window_m!r}")
        if not (isinstance(size_px, int) and size_px >= 16):
            raise ValueError(f"size_px must be an integer of at least 16 pixels, got {size_px!r}")
        if not (isinstance(ray_stride, int) and ray_stride >= 1):
            raise ValueError(f"ray_stride must be a positive integer, got {ray_stride!r}")
        self.grid = grid
        self.window_m = window_m
        self.size_px = size_px
        self.ray_stride = ray_stride
        self._figure = None
        self._canvas = None

    def _bounds(self, pose):
        """World ``(x_range, y_range)`` of the frame: the window around ``pose``, or the whole map."""
        if self.window_m is None:
            g = self.grid
            corners = g.grid_to_world([[0, 0], [g.width, 0], [0, g.height], [g.width, g.height]])
            return (corners[:, 0].min(), corners[:, 0].max()), (corners[:, 1].min(), corners[:, 1].max())
        half = self.window_m / 2
        return (pose[0] - half, pose[0] + half), (pose[1] - half, pose[1] + half)

    def _axes(self, aspect):
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        dpi = 100
        size = (self.size_px / dpi, max(16, round(self.size_px * aspect)) / dpi)
        if self._figure is None or tuple(self._figure.get_size_inches()) != size:
            self._figure = Figure(figsize=size, dpi=dpi)
            self._canvas = FigureCanvasAgg(self._figure)
        self._figure.clear()
        axes = self._figure.add_axes((0.0, 0.0, 1.0, 1.0))
        axes.set_axis_off()
        return axes

    def rgb(self, scene):
        """Draw ``scene``; returns an ``(H, W, 3)`` uint8 RGB image."""
        from matplotlib.collections import LineCollection
        from matplotlib.patches import Polygon

        pose = np.asarray(scene.pose, dtype=float)
        x_range, y_range = self._bounds(pose)
        aspect = (y_range[1] - y_range[0]) / (x_range[1] - x_range[0])
        axes = self._axes(aspect)
        pixel_m = max(self.grid.resolution / 2, (x_range[1] - x_range[0]) / self.size_px)
        extent = (x_range[0], x_range[1], y_range[0], y_range[1])
        axes.imshow(map_raster(self.grid, x_range, y_range, pixel_m), extent=extent, interpolation="nearest")

        if scene.scan is not None and scene.laser_pose is not None:
            ranges = np.asarray(scene.scan.ranges, dtype=float)
            hit = np.isfinite(ranges) & (ranges > 0)
            heading = scene.laser_pose[2] + scene.scan.angles[hit]
            ends = np.column_stack(
                [
                    scene.laser_pose[0] + ranges[hit] * np.cos(heading),
                    scene.laser_pose[1] + ranges[hit] * np.sin(heading),
                ]
            )
            drawn = (np.flatnonzero(hit) % self.ray_stride) == 0
            origin = np.broadcast_to(scene.laser_pose[:2], (int(drawn.sum()), 2))
            rays = np.stack([origin, ends[drawn]], axis=1)
            axes.add_collection(LineCollection(rays, colors=RAY_COLOUR, linewidths=0.5, alpha=0.6, zorder=2))
            axes.scatter(ends[:, 0], ends[:, 1], s=2.0, c=HIT_COLOUR, linewidths=0, zorder=4)

        if scene.particles is not None and len(scene.particles):
            particles = np.asarray(scene.particles, dtype=float)
            arrow_m = 0.25
            axes.scatter(particles[:, 0], particles[:, 1], s=3.0, c=PARTICLE_COLOUR, linewidths=0, zorder=3)
            heads = particles[:, :2] + arrow_m * np.column_stack([np.cos(particles[:, 2]), np.sin(particles[:, 2])])
            axes.add_collection(
                LineCollection(np.stack([particles[:, :2], heads], axis=1), colors=PARTICLE_COLOUR, linewidths=0.6)
            )

        outline = transform_points(pose, scene.footprint)
        axes.add_patch(Polygon(outline, closed=True, facecolor=CAR_COLOUR, edgecolor="black", lw=0.8, zorder=5))
        nose = transform_points(pose, [[0.0, 0.0], [float(np.max(np.asarray(scene.footprint)[:, 0])), 0.0]])
        axes.plot(nose[:, 0], nose[:, 1], color="white", lw=1.2, zorder=6)

        axes.set_xlim(x_range)
        axes.set_ylim(y_range)
        axes.set_aspect("equal")
        self._canvas.draw()
        return np.asarray(self._canvas.buffer_rgba())[..., :3].copy()

    def close(self):
        """Forget the canvas (it holds no window or other resource)."""
        self._figure = self._canvas = None


def interactive_backend():
    """Whether matplotlib's backend can show a window (False on a headless machine, where it falls back to Agg)."""
    import matplotlib

    return matplotlib.get_backend().lower() not in NON_INTERACTIVE_BACKENDS


class HumanWindow:
    """An interactive matplotlib window showing RGB frames at up to ``fps`` frames per second.

    On a non-interactive backend :meth:`show` does nothing (logged once), so ``render_mode="human"`` never crashes a
    headless run.
    """

    def __init__(self, fps=40.0, title="racesim"):
        self.fps = float(fps)
        self.title = title
        self._figure = None
        self._image = None
        self._disabled = False

    def available(self):
        """Whether frames can be shown: False with a non-interactive backend (logged on the first call)."""
        if not self._disabled and self._figure is None and not interactive_backend():
            import matplotlib

            _log.warning(
                "render_mode='human': matplotlib backend %r cannot show a window; not showing frames",
                matplotlib.get_backend(),
            )
            self._disabled = True
        return not self._disabled

    def show(self, frame):
        """Show one ``(H, W, 3)`` uint8 frame, creating the window on the first call."""
        if not self.available():
            return
        import matplotlib.pyplot as plt

        if self._figure is None or not plt.fignum_exists(self._figure.number):
            height, width = frame.shape[:2]
            self._figure = plt.figure(self.title, figsize=(width / 100, height / 100), dpi=100)
            axes = self._figure.add_axes((0.0, 0.0, 1.0, 1.0))
            axes.set_axis_off()
            self._image = axes.imshow(frame)
            plt.show(block=False)
        else:
            self._image.set_data(frame)
        self._figure.canvas.draw_idle()
        plt.pause(1.0 / self.fps)

    def close(self):
        """Close the window if one is open; calling it again is harmless."""
        if self._figure is not None:
            import matplotlib.pyplot as plt

            plt.close(self._figure)
        self._figure = self._image = None
