"""Ray casting on an occupancy grid: the expected ranges of a lidar at given poses.

Every method answers the same question through :meth:`RangeMethod.ranges`: for sensor poses ``(N, 3)`` in the
world and beam angles ``(B,)`` relative to the sensor, the distance in metres along each beam to the first
blocked cell or the map edge, clipped at ``max_range``; 0 for a beam that starts in a blocked cell or off the map.

- ``exact``: Amanatides-Woo grid traversal visiting every cell a ray crosses; the reference.
- ``ray_marching``: sphere tracing on the map's distance field, finishing cell by cell near walls.
- ``lookup``: ranges precomputed with ``exact`` from every free cell centre for ``theta_discretization``
  headings, stored as uint16 for free cells only and cached on disk keyed by the map and the parameters.

Build one with :func:`range_method`. The per-ray kernels (``cast_exact``, ``cast_marching``, and ``lookup_row``,
``heading_bins``, ``lookup_column``) are numba functions that other compiled code (the sensor model) calls.
"""

from __future__ import annotations

import abc
import math
import os
import tempfile
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

import numba
import numpy as np
import numpy.typing as npt

if TYPE_CHECKING:
    from localization.map import OccupancyGrid

DEFAULT_THETA_DISCRETIZATION = 500
LOOKUP_CACHE_VARIABLE = "LOCALIZATION_CACHE_DIR"
LOOKUP_FORMAT_VERSION = 1
UINT16_MAX = 65535
# Sphere tracing steps by the distance-field value minus this bound on how far a point in a cell can be from the
# cell centre plus how far a blocked cell reaches from its own centre (two half diagonals, in cells).
_MARCH_SAFETY_CELLS = math.sqrt(2.0)


@numba.njit(cache=True, inline="always")
def _outside(width: int, height: int, ix: int, iy: int) -> bool:
    return ix < 0 or iy < 0 or ix >= width or iy >= height


@numba.njit(cache=True)
def cast_exact(blocked: np.ndarray, gx: float, gy: float, theta: float, max_cells: float) -> float:
    """Distance in cells from grid point ``(gx, gy)`` along heading ``theta`` to the first blocked or outside cell.

    Parameters
    ----------
    blocked : ndarray of bool, shape (height, width)
    gx, gy : float
        Start point in grid units (cells).
    theta : float
        Heading in the grid frame, radians.
    max_cells : float
        Range cap, cells.

    Returns
    -------
    float
        Distance in cells, in ``[0, max_cells]``; 0 when the start cell is blocked or off the map.
    """
    height, width = blocked.shape
    ix = math.floor(gx)
    iy = math.floor(gy)
    if _outside(width, height, ix, iy) or blocked[iy, ix]:
        return 0.0
    c = math.cos(theta)
    s = math.sin(theta)
    step_x = 1 if c > 0.0 else -1
    step_y = 1 if s > 0.0 else -1
    inf = math.inf
    t_delta_x = abs(1.0 / c) if c != 0.0 else inf
    t_delta_y = abs(1.0 / s) if s != 0.0 else inf
    if c > 0.0:
        t_next_x = (ix + 1.0 - gx) / c
    elif c < 0.0:
        t_next_x = (gx - ix) / -c
    else:
        t_next_x = inf
    if s > 0.0:
        t_next_y = (iy + 1.0 - gy) / s
    elif s < 0.0:
        t_next_y = (gy - iy) / -s
    else:
        t_next_y = inf
    while True:
        if t_next_x < t_next_y:
            t = t_next_x
            ix += step_x
            t_next_x += t_delta_x
        else:
            t = t_next_y
            iy += step_y
            t_next_y += t_delta_y
        if t >= max_cells:
            return max_cells
        if _outside(width, height, ix, iy) or blocked[iy, ix]:
            return t


@numba.njit(cache=True)
def cast_marching(distance_cells: np.ndarray, gx: float, gy: float, theta: float, max_cells: float) -> float:
    """Sphere tracing on a distance field (in cells); same contract as :func:`cast_exact`.

    Far from walls the ray advances by the distance-field value less a safety margin, which can never cross a
    blocked cell; within two cells of a wall it advances to the next cell boundary, so thin walls and corners are
    not skipped.
    """
    height, width = distance_cells.shape
    c = math.cos(theta)
    s = math.sin(theta)
    inv_c = 1.0 / c if c != 0.0 else math.inf
    inv_s = 1.0 / s if s != 0.0 else math.inf
    t = 0.0
    while t < max_cells:
        x = gx + t * c
        y = gy + t * s
        ix = math.floor(x)
        iy = math.floor(y)
        if _outside(width, height, ix, iy):
            return t
        d = distance_cells[iy, ix]
        if d == 0.0:
            return t
        if d > 2.0:
            t += d - _MARCH_SAFETY_CELLS
        else:
            to_x = ((ix + 1.0 - x) * inv_c) if c > 0.0 else ((ix - x) * inv_c if c < 0.0 else math.inf)
            to_y = ((iy + 1.0 - y) * inv_s) if s > 0.0 else ((iy - y) * inv_s if s < 0.0 else math.inf)
            t += min(to_x, to_y) + 1e-6
    return max_cells


@numba.njit(cache=True, inline="always")
def lookup_row(free_index: np.ndarray, gx: float, gy: float) -> int:
    """Row of the lookup table for the free cell holding grid point ``(gx, gy)``; -1 if blocked or off the map."""
    height, width = free_index.shape
    ix = math.floor(gx)
    iy = math.floor(gy)
    if _outside(width, height, ix, iy):
        return -1
    return free_index[iy, ix]


@numba.njit(cache=True, inline="always")
def heading_bins(theta: float, bins_per_radian: float, n_bins: int) -> float:
    """A grid-frame heading in units of table bins, wrapped to ``[0, n_bins)``."""
    base = theta * bins_per_radian
    return base - math.floor(base / n_bins) * n_bins


@numba.njit(cache=True, inline="always")
def lookup_column(base_bins: float, beam_bins: float, n_bins: int) -> int:
    """Nearest table column for a beam ``beam_bins`` (in ``[-n_bins, n_bins)``) off a heading ``base_bins``."""
    k = math.floor(base_bins + beam_bins + 0.5)
    if k >= n_bins:
        k -= n_bins
    elif k < 0:
        k += n_bins
    return k


@numba.njit(cache=True, parallel=True)
def _ranges_exact(
    blocked: np.ndarray,
    grid_poses: np.ndarray,
    angles: np.ndarray,
    max_cells: float,
    resolution: float,
    out: np.ndarray,
) -> None:
    n_beams = angles.shape[0]
    for i in numba.prange(grid_poses.shape[0] * n_beams):
        p = i // n_beams
        b = i - p * n_beams
        pose = grid_poses[p]
        out[p, b] = cast_exact(blocked, pose[0], pose[1], pose[2] + angles[b], max_cells) * resolution


@numba.njit(cache=True, parallel=True)
def _ranges_marching(
    distance_cells: np.ndarray,
    grid_poses: np.ndarray,
    angles: np.ndarray,
    max_cells: float,
    resolution: float,
    out: np.ndarray,
) -> None:
    n_beams = angles.shape[0]
    for i in numba.prange(grid_poses.shape[0] * n_beams):
        p = i // n_beams
        b = i - p * n_beams
        pose = grid_poses[p]
        out[p, b] = cast_marching(distance_cells, pose[0], pose[1], pose[2] + angles[b], max_cells) * resolution


@numba.njit(cache=True, parallel=True)
def _ranges_lookup(
    table: np.ndarray,
    free_index: np.ndarray,
    grid_poses: np.ndarray,
    beam_bins: np.ndarray,
    bins_per_radian: float,
    quantum: float,
    out: np.ndarray,
) -> None:
    n_bins = table.shape[1]
    for p in numba.prange(grid_poses.shape[0]):
        row = lookup_row(free_index, grid_poses[p, 0], grid_poses[p, 1])
        if row < 0:
            out[p, :] = 0.0
            continue
        base = heading_bins(grid_poses[p, 2], bins_per_radian, n_bins)
        for b in range(beam_bins.shape[0]):
            out[p, b] = table[row, lookup_column(base, beam_bins[b], n_bins)] * quantum


@numba.njit(cache=True, parallel=True)
def _build_lookup_table(
    blocked: np.ndarray,
    free_cells: np.ndarray,
    n_bins: int,
    max_cells: float,
    cells_per_quantum: float,
    table: np.ndarray,
) -> None:
    for row in numba.prange(free_cells.shape[0]):
        gx = free_cells[row, 0] + 0.5
        gy = free_cells[row, 1] + 0.5
        for k in range(n_bins):
            theta = 2.0 * math.pi * k / n_bins
            table[row, k] = np.uint16(round(cast_exact(blocked, gx, gy, theta, max_cells) * cells_per_quantum))


class RangeMethod(abc.ABC):
    """Base of the range methods: holds the grid and the range cap, converts world poses to grid poses.

    Parameters
    ----------
    grid : OccupancyGrid
    max_range : float
        Range cap, metres.
    """

    name: ClassVar[str] = ""

    def __init__(self, grid: OccupancyGrid, max_range: float = 10.0) -> None:
        if not (math.isfinite(max_range) and max_range > 0):
            raise ValueError(f"max_range must be a positive number of metres, got {max_range!r}")
        self.grid = grid
        self.max_range = float(max_range)
        self.max_cells = self.max_range / grid.resolution

    def ranges(self, poses: npt.ArrayLike, angles: npt.ArrayLike) -> np.ndarray:
        """Expected ranges of beams from sensor poses.

        Parameters
        ----------
        poses : ndarray, shape (N, 3) or (3,)
            Sensor poses in the world, metres and radians.
        angles : ndarray, shape (B,)
            Beam angles relative to the sensor heading, radians.

        Returns
        -------
        ndarray, shape (N, B)
            Ranges in metres, in ``[0, max_range]``.
        """
        grid_poses = np.ascontiguousarray(self.grid.poses_to_grid(poses))
        angles = np.ascontiguousarray(np.asarray(angles, dtype=np.float64).ravel())
        out = np.empty((grid_poses.shape[0], angles.shape[0]), dtype=np.float64)
        if out.size:
            self._cast(grid_poses, angles, out)
        return out

    @abc.abstractmethod
    def _cast(self, grid_poses: np.ndarray, angles: np.ndarray, out: np.ndarray) -> None:
        """Fill ``out`` ``(N, B)`` with ranges in metres for grid poses ``(N, 3)`` and beam angles ``(B,)``."""

    @property
    def nbytes(self) -> int:
        """Memory held by the method's own arrays, bytes."""
        return 0

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.grid.name!r}, max_range={self.max_range})"


class ExactRangeMethod(RangeMethod):
    """Amanatides-Woo traversal of every cell a ray crosses; the reference method."""

    name = "exact"

    def __init__(self, grid: OccupancyGrid, max_range: float = 10.0) -> None:
        super().__init__(grid, max_range)
        self.blocked = np.ascontiguousarray(grid.blocked)

    def _cast(self, grid_poses: np.ndarray, angles: np.ndarray, out: np.ndarray) -> None:
        _ranges_exact(self.blocked, grid_poses, angles, self.max_cells, self.grid.resolution, out)

    @property
    def nbytes(self) -> int:
        return self.blocked.nbytes


class RayMarchingRangeMethod(RangeMethod):
    """Sphere tracing on the map's Euclidean distance field."""

    name = "ray_marching"

    def __init__(self, grid: OccupancyGrid, max_range: float = 10.0) -> None:
        super().__init__(grid, max_range)
        self.distance_cells = np.ascontiguousarray(grid.distance_field / np.float32(grid.resolution))

    def _cast(self, grid_poses: np.ndarray, angles: np.ndarray, out: np.ndarray) -> None:
        _ranges_marching(self.distance_cells, grid_poses, angles, self.max_cells, self.grid.resolution, out)

    @property
    def nbytes(self) -> int:
        return self.distance_cells.nbytes


class LookupRangeMethod(RangeMethod):
    """Ranges precomputed from every free cell centre for ``theta_discretization`` headings.

    The table has one row of ``theta_discretization`` uint16 ranges per free cell (quantum
    ``max_range / 65535``), so a particle's beams read one contiguous row. It is built once with the exact method
    and cached on disk under ``$LOCALIZATION_CACHE_DIR`` (default ``~/.cache/racelab``), keyed by the map's
    content and the parameters; later starts memory-map the cached file.

    Parameters
    ----------
    grid : OccupancyGrid
    max_range : float
        Range cap, metres.
    theta_discretization : int
        Number of heading bins over a full turn (the lab's ``scan_theta_discretization``).
    cache : bool
        Whether to read and write the on-disk cache.
    """

    name = "lookup"

    def __init__(
        self,
        grid: OccupancyGrid,
        max_range: float = 10.0,
        theta_discretization: int = DEFAULT_THETA_DISCRETIZATION,
        cache: bool = True,
    ) -> None:
        super().__init__(grid, max_range)
        if int(theta_discretization) != theta_discretization or theta_discretization < 1:
            raise ValueError(f"theta_discretization must be a positive integer, got {theta_discretization!r}")
        self.theta_discretization = int(theta_discretization)
        self.bins_per_radian = self.theta_discretization / (2.0 * math.pi)
        self.quantum = self.max_range / UINT16_MAX
        free = grid.free
        rows, cols = np.nonzero(free)
        self.free_index = np.full(free.shape, -1, dtype=np.int32)
        self.free_index[rows, cols] = np.arange(rows.size, dtype=np.int32)
        self._free_cells = np.column_stack([cols, rows]).astype(np.int64)
        self.cache_path = lookup_cache_dir() / (
            f"lookup_v{LOOKUP_FORMAT_VERSION}_{grid.digest}_{self.theta_discretization}_{self.max_range:g}m.npy"
        )
        self.build_seconds = 0.0
        self.loaded_from_cache = False
        cached = self._load_cached() if cache else None
        self.table: np.ndarray
        if cached is None:
            started = time.perf_counter()
            self.table = self._build()
            self.build_seconds = time.perf_counter() - started
            if cache:
                self.save_to_cache()
        else:
            self.table = cached

    def save_to_cache(self) -> None:
        """Write the table to :attr:`cache_path` atomically, so that the next start memory-maps it."""
        _save_atomically(self.cache_path, np.asarray(self.table))

    def _build(self) -> np.ndarray:
        table = np.empty((self._free_cells.shape[0], self.theta_discretization), dtype=np.uint16)
        cells_per_quantum = self.grid.resolution / self.quantum
        _build_lookup_table(
            np.ascontiguousarray(self.grid.blocked),
            self._free_cells,
            self.theta_discretization,
            self.max_cells,
            cells_per_quantum,
            table,
        )
        return table

    def _load_cached(self) -> np.ndarray | None:
        if not self.cache_path.is_file():
            return None
        try:
            table = np.load(self.cache_path, mmap_mode="r")
        except (OSError, ValueError):
            return None
        if table.dtype != np.uint16 or table.shape != (self._free_cells.shape[0], self.theta_discretization):
            return None
        self.loaded_from_cache = True
        return table

    def _cast(self, grid_poses: np.ndarray, angles: np.ndarray, out: np.ndarray) -> None:
        beam_bins = self.beam_bins(angles)
        _ranges_lookup(self.table, self.free_index, grid_poses, beam_bins, self.bins_per_radian, self.quantum, out)

    def beam_bins(self, angles: npt.ArrayLike) -> np.ndarray:
        """Beam angles ``(B,)`` in units of table bins, wrapped to ``[-n, n)`` for :func:`lookup_column`."""
        turns = np.asarray(angles, dtype=np.float64) * self.bins_per_radian
        n = self.theta_discretization
        return np.mod(turns + n, 2 * n) - n

    @property
    def nbytes(self) -> int:
        return self.table.nbytes + self.free_index.nbytes


def lookup_cache_dir() -> Path:
    """Folder of cached lookup tables: ``$LOCALIZATION_CACHE_DIR``, else ``$XDG_CACHE_HOME/racelab``."""
    if os.environ.get(LOOKUP_CACHE_VARIABLE):
        return Path(os.environ[LOOKUP_CACHE_VARIABLE])
    return Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "racelab"


def _save_atomically(path: Path, array: np.ndarray) -> None:
    """Write ``array`` as ``.npy`` to a temporary file beside ``path`` and rename it, so readers never see a part."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.stem, suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            np.save(f, array)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


RANGE_METHODS_BY_NAME: dict[str, type[RangeMethod]] = {
    cls.name: cls for cls in (ExactRangeMethod, RayMarchingRangeMethod, LookupRangeMethod)
}
RANGE_METHODS = tuple(RANGE_METHODS_BY_NAME)
"""The range methods' names, the reference first: ``("exact", "ray_marching", "lookup")``."""


def range_method(grid: OccupancyGrid, name: str, max_range: float = 10.0, **options: Any) -> RangeMethod:
    """Build a range method by name.

    Parameters
    ----------
    grid : OccupancyGrid
    name : {"exact", "ray_marching", "lookup"}
    max_range : float
        Range cap, metres.
    **options
        Method options (``lookup``: ``theta_discretization``, ``cache``).

    Returns
    -------
    RangeMethod
    """
    if name not in RANGE_METHODS_BY_NAME:
        raise ValueError(f"unknown range method {name!r}; expected one of {list(RANGE_METHODS)}")
    return RANGE_METHODS_BY_NAME[name](grid, max_range=max_range, **options)
