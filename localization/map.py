"""Occupancy grid maps in the ROS map_server format.

An :class:`OccupancyGrid` holds boolean ``occupied`` and ``known`` arrays of shape ``(height, width)``, indexed
``[row, col]`` with row 0 the map's origin row (the image's bottom row: the loader flips the image once). Cell
``(col, row)`` covers ``[col, col + 1) x [row, row + 1)`` in grid units; the grid frame is placed in the world by
``origin = (x, y, yaw)``, the world pose of the corner of cell ``(0, 0)``.

:meth:`OccupancyGrid.from_yaml` loads a map_server YAML file; :func:`load_map` takes a path or a map name, found
on the map search path (:mod:`localization.map_search`), and raises :class:`MapFileError` or
:class:`~localization.map_search.MapNotFoundError`, both importable from here. An image of more than
:data:`MAX_MAP_PIXELS` pixels is refused before it is decoded, unless ``max_pixels`` or the environment variable
``RACELAB_MAX_MAP_PIXELS`` allows more.

The YAML is read with YAML 1.2's floats, as ROS reads them (:func:`localization.yaml_file.load_yaml`).
"""

from __future__ import annotations

import hashlib
import math
import os
import warnings
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import yaml
from PIL import Image, UnidentifiedImageError
from scipy import ndimage

from localization.geometry import rotation_matrix
from localization.map_search import DEFAULT_MAP, find_map
from localization.map_search import MapNotFoundError as MapNotFoundError  # what load_map raises, importable here
from localization.yaml_file import load_yaml

MAP_MODES = ("trinary", "scale", "raw")
MAX_ORIGIN_M = 1e8
"""Largest map origin coordinate, m (or rad for the yaw): UTM northings reach 1e7 m; beyond, a number is broken."""

REQUIRED_YAML_KEYS = ("image", "resolution", "origin", "occupied_thresh", "free_thresh")
ROS_OCCUPIED, ROS_FREE, ROS_UNKNOWN = 100, 0, -1

MAX_MAP_PIXELS = 25_000_000
"""The most pixels a map image may have unless ``max_pixels`` or :data:`MAX_MAP_PIXELS_VARIABLE` allows more: 5000 x
5000 cells, 250 m x 250 m at 5 cm. Loading takes about 45 bytes a pixel (the Stata basement's 1730 x 1300, 2.2
million pixels: 100 MB), so about 1.1 GB at the limit, before any ray casting table."""

MAX_MAP_PIXELS_VARIABLE = "RACELAB_MAX_MAP_PIXELS"
"""The environment variable that replaces :data:`MAX_MAP_PIXELS` (a whole number of pixels)."""


class MapFileError(ValueError):
    """A map YAML or image that cannot be used; the message names the file, the field and what was expected."""

    def __init__(self, path: str | Path, field: str, expected: str) -> None:
        self.path, self.field, self.expected = Path(path), field, expected
        super().__init__(f"{path}: {field}: {expected}")

    def __reduce__(self) -> tuple[type[MapFileError], tuple[Path, str, str]]:
        # Rebuild from the three fields, so the error survives pickling (process pools and dask workers).
        return type(self), (self.path, self.field, self.expected)


class OccupancyGrid:
    """A 2D occupancy grid placed in the world.

    Parameters
    ----------
    occupied : ndarray of bool, shape (height, width)
        Cells known to hold an obstacle, row 0 at the origin.
    known : ndarray of bool, shape (height, width)
        Cells whose state is known (free or occupied). ``occupied`` implies ``known``.
    resolution : float
        Cell edge length, metres.
    origin : sequence of 3 floats
        World pose ``(x, y, yaw)`` of the corner of cell ``(0, 0)``, metres and radians.
    unknown_is_occupied : bool
        Whether unknown cells block rays and the car (the default, as the Stata map borders its hallways with
        unknown cells rather than walls).
    name : str
        A label for messages and caches (the YAML path for loaded maps).
    """

    def __init__(
        self,
        occupied: np.ndarray,
        known: np.ndarray,
        resolution: float,
        origin: npt.ArrayLike,
        unknown_is_occupied: bool = True,
        name: str = "<grid>",
    ) -> None:
        occupied = np.array(occupied, dtype=bool)
        known = np.array(known, dtype=bool) | occupied
        if occupied.ndim != 2 or occupied.shape != known.shape:
            raise ValueError(
                f"{name}: occupied and known must be 2D arrays of one shape, got {occupied.shape}, {known.shape}"
            )
        if not (math.isfinite(resolution) and resolution > 0):
            raise ValueError(f"{name}: resolution must be a positive number of metres, got {resolution!r}")
        origin = np.asarray(origin, dtype=float)
        if origin.shape != (3,) or not np.all(np.isfinite(origin)) or np.any(np.abs(origin) > MAX_ORIGIN_M):
            raise ValueError(
                f"{name}: origin must be three finite numbers (x, y, yaw) within +-{MAX_ORIGIN_M:g}, got {origin!r}"
            )
        occupied.setflags(write=False)
        known.setflags(write=False)
        origin.setflags(write=False)
        self.occupied = occupied
        self.known = known
        self.resolution = float(resolution)
        self.origin = origin
        self.unknown_is_occupied = bool(unknown_is_occupied)
        self.name = str(name)
        self._rotation = rotation_matrix(origin[2])
        self.cos_yaw, self.sin_yaw = float(self._rotation[0, 0]), float(self._rotation[1, 0])

    @property
    def height(self) -> int:
        """Number of rows (cells along the grid's y axis)."""
        return self.occupied.shape[0]

    @property
    def width(self) -> int:
        """Number of columns (cells along the grid's x axis)."""
        return self.occupied.shape[1]

    @cached_property
    def blocked(self) -> np.ndarray:
        """Cells that stop rays and the car, ``(height, width)`` bool: occupied, and unknown if so configured."""
        blocked = self.occupied | ~self.known if self.unknown_is_occupied else self.occupied.copy()
        blocked.setflags(write=False)
        return blocked

    @property
    def free(self) -> np.ndarray:
        """Cells a pose may occupy, ``(height, width)`` bool: the complement of :attr:`blocked`."""
        return ~self.blocked

    @cached_property
    def distance_field(self) -> np.ndarray:
        """Distance from each cell centre to the nearest blocked cell's centre, metres.

        ``(height, width)`` float32, 0 in blocked cells. Computed once with scipy's exact Euclidean distance
        transform. The ring of cells just outside the map counts as blocked, so a cell on the map's edge has a
        distance of one cell; sphere tracing stops at the edge.
        """
        padded = np.pad(~self.blocked, 1, constant_values=False)
        field = ndimage.distance_transform_edt(padded)[1:-1, 1:-1] * self.resolution
        field = field.astype(np.float32)
        field.setflags(write=False)
        return field

    @cached_property
    def digest(self) -> str:
        """A content hash of the blocked cells and the placement, for on-disk caches keyed by the map.

        The resolution and origin are rounded to 1e-6 (m, rad) first, so that a map that travelled through a ROS
        message (float32 resolution, yaw through a quaternion) keys the same caches as its YAML file.
        """
        h = hashlib.sha256()
        h.update(np.packbits(self.blocked).tobytes())
        h.update(np.array([self.height, self.width], dtype=np.int64).tobytes())
        h.update(np.round(np.array([self.resolution, *self.origin], dtype=np.float64), 6).tobytes())
        return h.hexdigest()[:16]

    def world_to_grid(self, xy: npt.ArrayLike) -> np.ndarray:
        """World points to continuous grid coordinates, in cells.

        Parameters
        ----------
        xy : ndarray, shape (2,) or (N, 2)
            World points, metres.

        Returns
        -------
        ndarray, shape (2,) or (N, 2)
            ``[gx, gy]`` in cells: cell ``(col, row)`` spans ``[col, col + 1) x [row, row + 1)``. A non-finite
            point gives non-finite coordinates.
        """
        xy = np.asarray(xy, dtype=float)
        with np.errstate(invalid="ignore", over="ignore"):
            return (xy - self.origin[:2]) @ self._rotation / self.resolution

    def grid_to_world(self, grid_xy: npt.ArrayLike) -> np.ndarray:
        """Continuous grid coordinates (cells) to world points (metres); the inverse of :meth:`world_to_grid`."""
        grid_xy = np.asarray(grid_xy, dtype=float)
        return grid_xy * self.resolution @ self._rotation.T + self.origin[:2]

    def world_to_cell(self, xy: npt.ArrayLike) -> np.ndarray:
        """World points to integer cells ``[col, row]``, shape (2,) or (N, 2); may lie outside the map."""
        return np.floor(self.world_to_grid(xy)).astype(np.int64)

    def cell_to_world(self, cells: npt.ArrayLike) -> np.ndarray:
        """Integer cells ``[col, row]`` to the world points of their centres, shape (2,) or (N, 2), metres."""
        return self.grid_to_world(np.asarray(cells, dtype=float) + 0.5)

    def poses_to_grid(self, poses: npt.ArrayLike) -> np.ndarray:
        """World poses ``(N, 3)`` to grid poses ``(N, 3)``: position in cells, heading relative to the grid."""
        poses = np.atleast_2d(np.asarray(poses, dtype=float))
        # Written out component-wise: on a hot path, a (N, 2) @ (2, 2) matmul costs several times more.
        cos_yaw, sin_yaw = self.cos_yaw, self.sin_yaw
        dx = poses[:, 0] - self.origin[0]
        dy = poses[:, 1] - self.origin[1]
        grid = np.empty_like(poses)
        grid[:, 0] = (dx * cos_yaw + dy * sin_yaw) / self.resolution
        grid[:, 1] = (dy * cos_yaw - dx * sin_yaw) / self.resolution
        grid[:, 2] = poses[:, 2] - self.origin[2]
        return grid

    def contains_cell(self, cells: npt.ArrayLike) -> np.ndarray:
        """Whether integer cells ``[col, row]`` lie inside the map; bool, shape () or (N,)."""
        cells = np.asarray(cells)
        return (
            (cells[..., 0] >= 0) & (cells[..., 0] < self.width) & (cells[..., 1] >= 0) & (cells[..., 1] < self.height)
        )

    def is_free(self, xy: npt.ArrayLike) -> np.ndarray:
        """Whether world points lie in free cells (False outside the map or not finite); bool, shape () or (N,)."""
        grid_xy = self.world_to_grid(xy)
        gx, gy = grid_xy[..., 0], grid_xy[..., 1]
        # Tested before the cast to cells: a point far off the map has no int64 cell (NaN compares False).
        inside = (gx >= 0) & (gx < self.width) & (gy >= 0) & (gy < self.height)
        cells = np.floor(np.where(inside[..., None], grid_xy, 0.0)).astype(np.int64)
        return inside & self.free[cells[..., 1], cells[..., 0]]

    @cached_property
    def _free_cells(self) -> tuple[np.ndarray, np.ndarray]:
        rows, cols = np.nonzero(self.free)
        return cols, rows

    def sample_free_poses(self, count: int, rng: np.random.Generator) -> np.ndarray:
        """Poses spread uniformly over free space: a free cell, a point in it and a heading, all uniform.

        Parameters
        ----------
        count : int
        rng : numpy.random.Generator

        Returns
        -------
        ndarray, shape (count, 3)
            World poses, m and rad.

        Raises
        ------
        ValueError
            If the map has no free cell.
        """
        cols, rows = self._free_cells
        if cols.size == 0:
            raise ValueError(f"{self.name}: the map has no free cell to put a pose in")
        pick = rng.integers(0, cols.size, count)
        cells = np.column_stack([cols[pick], rows[pick]]) + rng.uniform(0.0, 1.0, (count, 2))
        return np.column_stack([self.grid_to_world(cells), rng.uniform(-np.pi, np.pi, count)])

    def free_cell_centres(self) -> np.ndarray:
        """World coordinates of the centres of all free cells, ``(M, 2)`` metres, row-major order."""
        rows, cols = np.nonzero(self.free)
        return self.cell_to_world(np.column_stack([cols, rows]))

    def occupancy_values(self) -> np.ndarray:
        """The grid as ROS ``nav_msgs/OccupancyGrid`` data: int8 ``(height, width)``, 100 / 0 / -1."""
        values = np.full(self.occupied.shape, ROS_UNKNOWN, dtype=np.int8)
        values[self.known] = ROS_FREE
        values[self.occupied] = ROS_OCCUPIED
        return values

    @classmethod
    def from_occupancy_values(
        cls,
        values: np.ndarray,
        resolution: float,
        origin: npt.ArrayLike,
        occupied_thresh: float = 0.65,
        free_thresh: float = 0.196,
        unknown_is_occupied: bool = True,
        name: str = "<msg>",
    ) -> OccupancyGrid:
        """Build a grid from ROS occupancy data (int8 -1 or 0..100 per cell, row 0 at the origin).

        Parameters
        ----------
        values : ndarray, shape (height, width)
            Occupancy percentages, -1 for unknown.
        resolution : float
            Metres per cell.
        origin : sequence of 3 floats
            ``(x, y, yaw)`` of cell ``(0, 0)``'s corner.
        occupied_thresh, free_thresh : float
            A cell is occupied above ``100 * occupied_thresh``, free below ``100 * free_thresh``, unknown between.
        """
        values = np.asarray(values, dtype=np.int16)
        valid = (values >= 0) & (values <= 100)
        occupied = valid & (values > 100 * occupied_thresh)
        free = valid & (values < 100 * free_thresh)
        return cls(occupied, occupied | free, resolution, origin, unknown_is_occupied, name)

    @classmethod
    def from_yaml(
        cls, path: str | Path, unknown_is_occupied: bool = True, max_pixels: int | None = None
    ) -> OccupancyGrid:
        """Load a ROS map_server map: a YAML file and the PGM or PNG image it names.

        Honours ``image`` (relative to the YAML), ``resolution``, ``origin`` (yaw included), ``negate``,
        ``occupied_thresh``, ``free_thresh`` and ``mode`` (``trinary`` by default, ``scale`` or ``raw``) as
        map_server does: a pixel's value is the mean of its channels (alpha included, except in ``scale`` mode,
        where a transparent pixel is unknown); a pixel between the thresholds is neither free nor occupied, so
        unknown; in ``raw`` mode pixel values are occupancy percentages and ``negate`` does not apply.

        Parameters
        ----------
        path : str or Path
            The YAML file.
        unknown_is_occupied : bool
            See :class:`OccupancyGrid`.
        max_pixels : int, optional
            The largest image to read, pixels; default ``$RACELAB_MAX_MAP_PIXELS``, else :data:`MAX_MAP_PIXELS`.

        Raises
        ------
        MapFileError
            For a missing or unreadable file, a missing key, a value out of range or an image over ``max_pixels``;
            the message names the file and the field.
        """
        path = Path(path)
        limit = _pixel_limit(path, max_pixels)
        meta = _read_yaml_mapping(path)
        missing = [key for key in REQUIRED_YAML_KEYS if key not in meta]
        if missing:
            raise MapFileError(path, ", ".join(missing), f"missing key(s); a map YAML needs {list(REQUIRED_YAML_KEYS)}")
        resolution = _number(path, meta, "resolution")
        if not resolution > 0:
            raise MapFileError(path, "resolution", f"expected a positive number of metres per cell, got {resolution}")
        origin = meta["origin"]
        if not (
            isinstance(origin, list)
            and len(origin) == 3
            and all(_is_number(v) and abs(v) <= MAX_ORIGIN_M for v in origin)
        ):
            raise MapFileError(
                path, "origin", f"expected three numbers [x, y, yaw] within +-{MAX_ORIGIN_M:g}, got {origin!r}"
            )
        occupied_thresh = _threshold(path, meta, "occupied_thresh")
        free_thresh = _threshold(path, meta, "free_thresh")
        if not free_thresh < occupied_thresh:
            raise MapFileError(
                path,
                "free_thresh",
                f"expected free_thresh < occupied_thresh, got {free_thresh} >= {occupied_thresh}",
            )
        negate = meta.get("negate", 0)
        if negate not in (0, 1) or isinstance(negate, float):
            raise MapFileError(path, "negate", f"expected 0 or 1, got {negate!r}")
        mode = meta.get("mode", "trinary")
        if mode not in MAP_MODES:
            raise MapFileError(path, "mode", f"expected one of {list(MAP_MODES)}, got {mode!r}")
        if not isinstance(meta["image"], str) or not meta["image"]:
            raise MapFileError(path, "image", f"expected an image file name, got {meta['image']!r}")

        all_channels, colour, opaque = _read_gray_image(path, path.parent / meta["image"], limit)
        gray = colour if mode == "scale" else all_channels
        # map_server reads the image top row first; row 0 of the grid is the origin (bottom) row.
        occupied, known = _classify_pixels(gray[::-1], opaque[::-1], mode, bool(negate), occupied_thresh, free_thresh)
        return cls(occupied, known, resolution, [float(v) for v in origin], unknown_is_occupied, name=str(path))

    def __repr__(self) -> str:
        return (
            f"OccupancyGrid({self.name!r}, {self.width}x{self.height} cells, {self.resolution} m/cell, "
            f"origin={self.origin.tolist()})"
        )


def _read_yaml_mapping(path: Path) -> dict[str, Any]:
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise MapFileError(path, "file", "not found") from None
    except OSError as exc:
        raise MapFileError(path, "file", f"cannot be read ({exc.strerror})") from None
    except UnicodeDecodeError:
        raise MapFileError(path, "file", "expected a YAML text file (is this the image instead of its YAML?)") from None
    try:
        meta = load_yaml(text)
    except yaml.YAMLError as exc:
        raise MapFileError(path, "file", f"expected YAML ({exc})") from None
    if not isinstance(meta, dict):
        raise MapFileError(path, "file", f"expected a YAML mapping of map_server keys, got {type(meta).__name__}")
    return meta


def _is_number(value: object) -> bool:
    if not isinstance(value, (int, float)) or isinstance(value, bool):
        return False
    try:
        return math.isfinite(value)
    except OverflowError:  # an int beyond the range of a float
        return False


def _number(path: Path, meta: dict[str, Any], key: str) -> float:
    value = meta[key]
    if not _is_number(value):
        raise MapFileError(path, key, f"expected a number, got {value!r}")
    return float(value)


def _threshold(path: Path, meta: dict[str, Any], key: str) -> float:
    value = _number(path, meta, key)
    if not 0.0 <= value <= 1.0:
        raise MapFileError(path, key, f"expected a number in [0, 1], got {value}")
    return value


def _pixel_limit(path: Path, max_pixels: int | None) -> int:
    """``max_pixels``, else ``$RACELAB_MAX_MAP_PIXELS``, else :data:`MAX_MAP_PIXELS`; MapFileError if not a count."""
    if max_pixels is not None:
        where, value = "max_pixels", repr(max_pixels)
        limit = max_pixels if isinstance(max_pixels, int) and not isinstance(max_pixels, bool) else 0
    else:
        text = os.environ.get(MAX_MAP_PIXELS_VARIABLE, "").strip()
        if not text:
            return MAX_MAP_PIXELS
        where, value = MAX_MAP_PIXELS_VARIABLE, repr(text)
        try:
            limit = int(text)
        except ValueError:
            limit = 0
    if limit < 1:
        raise MapFileError(path, "image", f"expected {where} to be a positive whole number of pixels, got {value}")
    return limit


def _too_large(image_path: Path, size: str, limit: int) -> str:
    return (
        f"{image_path.name}: expected an image of at most {limit} pixels (loading takes about 45 bytes a pixel), got "
        f"{size}; to load it, raise the limit with max_pixels= or the environment variable {MAX_MAP_PIXELS_VARIABLE}"
    )


def _open_image(yaml_path: Path, image_path: Path, limit: int) -> Image.Image:
    """Open ``image_path`` without decoding it; MapFileError for one of more than ``limit`` pixels."""
    try:
        with warnings.catch_warnings():
            # The limit below decides; PIL's DecompressionBombWarning (an error under -W error) would only repeat it.
            warnings.simplefilter("ignore", Image.DecompressionBombWarning)
            image = Image.open(image_path)
    except Image.DecompressionBombError as exc:
        # Beyond 2 * PIL.Image.MAX_IMAGE_PIXELS PIL refuses to open an image at all.
        size = f"{exc} (PIL.Image.MAX_IMAGE_PIXELS must be raised too)"
        raise MapFileError(yaml_path, "image", _too_large(image_path, size, limit)) from None
    width, height = image.size
    if width * height > limit:
        image.close()
        raise MapFileError(yaml_path, "image", _too_large(image_path, f"{width} x {height} pixels", limit))
    return image


def _decode(yaml_path: Path, image_path: Path, limit: int) -> tuple[np.ndarray, str]:
    """The pixels ``(rows, cols)`` or ``(rows, cols, channels)`` float64 of an 8-bit image, top row first, and its
    mode (a palette image as RGBA)."""
    with _open_image(yaml_path, image_path, limit) as image:
        image.load()
        mode = image.mode
        if mode == "P":
            image = image.convert("RGBA")
            mode = "RGBA"
        if mode not in ("1", "L", "LA", "RGB", "RGBA"):
            raise MapFileError(
                yaml_path, "image", f"{image_path.name}: expected an 8-bit gray, RGB or RGBA image, got mode {mode}"
            )
        return np.asarray(image.convert("L") if mode == "1" else image, dtype=np.float64), mode


def _read_gray_image(yaml_path: Path, image_path: Path, limit: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Read an 8-bit image of at most ``limit`` pixels, top row first, as map_server sees it.

    Returns the mean of all channels (trinary and raw modes average alpha in, as map_server does), the mean of the
    colour channels (scale mode), both ``(rows, cols)`` float in [0, 255], and the opaque-pixel mask.
    """
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", UserWarning)  # PIL warns of corrupt data and reads on: refuse it instead
            pixels, mode = _decode(yaml_path, image_path, limit)
    except MapFileError:
        raise
    except FileNotFoundError:
        raise MapFileError(yaml_path, "image", f"{image_path} not found") from None
    except (UnidentifiedImageError, OSError, ValueError, EOFError, UserWarning) as exc:
        raise MapFileError(yaml_path, "image", f"{image_path} is not a readable PGM/PNG image ({exc})") from None
    if pixels.ndim == 2:
        return pixels, pixels, np.ones(pixels.shape, dtype=bool)
    has_alpha = mode in ("LA", "RGBA")
    colour = pixels[..., :-1] if has_alpha else pixels
    opaque = pixels[..., -1] == 255 if has_alpha else np.ones(pixels.shape[:2], dtype=bool)
    return pixels.mean(axis=-1), colour.mean(axis=-1), opaque


def _classify_pixels(
    gray: np.ndarray, opaque: np.ndarray, mode: str, negate: bool, occupied_thresh: float, free_thresh: float
) -> tuple[np.ndarray, np.ndarray]:
    """Apply map_server's pixel rules; returns boolean ``occupied`` and ``known`` arrays."""
    if mode == "raw":
        percent = np.rint(gray)
        valid = percent <= 100
        occupied = valid & (percent > 100 * occupied_thresh)
        free = valid & (percent < 100 * free_thresh)
        return occupied, occupied | free
    shade = gray / 255.0
    occupancy = shade if negate else 1.0 - shade
    occupied = occupancy > occupied_thresh
    free = occupancy < free_thresh
    if mode == "scale":
        occupied &= opaque
        free &= opaque
    return occupied, occupied | free


def load_map(
    name_or_path: str | Path = DEFAULT_MAP, unknown_is_occupied: bool = True, max_pixels: int | None = None
) -> OccupancyGrid:
    """Load a map by name or path; the project's own map by default.

    Parameters
    ----------
    name_or_path : str or Path
        A map_server YAML path, or a map name on the search path (see
        :func:`~localization.map_search.find_map`).
    unknown_is_occupied : bool
        See :class:`OccupancyGrid`.
    max_pixels : int, optional
        See :meth:`OccupancyGrid.from_yaml`.

    Returns
    -------
    OccupancyGrid

    Raises
    ------
    MapNotFoundError
        No such file, or no map of that name on the search path.
    MapFileError
        The YAML or its image cannot be used.
    """
    path = find_map(name_or_path)
    return OccupancyGrid.from_yaml(path, unknown_is_occupied=unknown_is_occupied, max_pixels=max_pixels)
