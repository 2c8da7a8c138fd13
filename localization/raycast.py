"""Ray casting on an occupancy grid: the expected ranges of a lidar at given poses.

Every method answers the same question through :meth:`RangeMethod.ranges`: for sensor poses ``(N, 3)`` in the
world and beam angles ``(B,)`` relative to the sensor, the range in metres of each beam, clipped at
``max_range``; 0 for a beam that starts in a blocked cell or off the map.

The convention (the field's: the lab's ScanSimulator2D and f1tenth_gym): a range is the distance along the beam
to where it enters the first blocked cell, or leaves the map, plus half a cell (``RANGE_PAST_ENTRY_CELLS``). At
normal incidence it reaches the centre of the blocked cell. The field's simulators march on the distance
transform of cell centres and stop at the first sample inside a blocked cell, anywhere from its face to one cell
past it along the beam, so their ranges are this one plus a spread of half a cell either way (measured against
the lab's simulator: a signed median of -0.7 mm on the Stata basement, where stopping at the face gave -26 mm).

- ``exact``: Amanatides-Woo grid traversal visiting every cell a ray crosses; the reference.
- ``ray_marching``: sphere tracing on the map's distance field, finishing cell by cell near walls.
- ``lookup``: ranges precomputed with ``exact`` for ``theta_discretization`` headings and cached on disk keyed by
  the map and the parameters: a row per free cell (:mod:`localization.cell_table`) when it fits in
  ``max_memory_mb``, else the free runs of lanes along each heading (:mod:`localization.lane_table`).
- ``scan_simulator_2d``: the lab's ScanSimulator2D itself (:mod:`localization.scan_simulator_2d`), for comparing
  with the lab; its ranges follow the convention above only on average.

Build one with :func:`range_method`. The per-ray kernels (``cast_exact``, ``cast_marching``, and ``lookup_row``,
``heading_bins``, ``lookup_column``) are numba functions that other compiled code (the sensor model) calls.
"""

from __future__ import annotations

import abc
import math
import os
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any, ClassVar

import numba
import numpy as np
import numpy.typing as npt

from localization import scan_simulator_2d

if TYPE_CHECKING:
    from localization.map import OccupancyGrid

DEFAULT_THETA_DISCRETIZATION = 500
"""Heading bins of the lookup and scan_simulator_2d methods: the lab's ``scan_theta_discretization``."""
DEFAULT_MAX_RANGE_M = 10.0
"""Rays are cast no farther by default: the guaranteed range of the RSS car's Hokuyo UST-10LX, m."""
LOOKUP_CACHE_VARIABLE = "LOCALIZATION_CACHE_DIR"
LOOKUP_FORMAT_VERSION = 3  # 2: ranges reach half a cell past the entry into the first blocked cell; 3: two layouts
DEFAULT_LOOKUP_MAX_MEMORY_MB = 500.0
"""The lookup table's memory cap by default, MB: the Stata basement's rows per free cell (319 MB) fit."""
RANGE_PAST_ENTRY_CELLS = 0.5
"""How far a range reaches past the beam's entry into the first blocked cell (or exit from the map), cells along
the beam: the mean of the lab's ScanSimulator2D and of f1tenth_gym (see the module docstring)."""
# Sphere tracing steps by the distance-field value minus this bound on how far a point in a cell can be from the
# cell centre plus how far a blocked cell reaches from its own centre (two half diagonals, in cells).
_MARCH_SAFETY_CELLS = math.sqrt(2.0)


@numba.njit(cache=True, inline="always")
def _outside(width: int, height: int, ix: int, iy: int) -> bool:
    return ix < 0 or iy < 0 or ix >= width or iy >= height


@numba.njit(cache=True)
def cast_exact(blocked: np.ndarray, gx: float, gy: float, theta: float, max_cells: float) -> float:
    """Range in cells from grid point ``(gx, gy)`` along heading ``theta``: half a cell past the first blocked cell.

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
        The distance in cells along the ray to where it enters the first blocked cell or leaves the map, plus
        ``RANGE_PAST_ENTRY_CELLS``, capped at ``max_cells``; 0 when the start cell is blocked or off the map.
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
            return min(t + RANGE_PAST_ENTRY_CELLS, max_cells)


@numba.njit(cache=True)
def cast_marching(distance_cells: np.ndarray, gx: float, gy: float, theta: float, max_cells: float) -> float:
    """Sphere tracing on a distance field (in cells); same contract as :func:`cast_exact`.

    Far from walls the ray advances by the distance-field value less a safety margin, which can never cross a
    blocked cell; within two cells of a wall it advances to the next cell boundary, so thin walls and corners are
    not skipped. The range is measured from where the ray enters the blocked (or outside) cell it finds.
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
        if _outside(width, height, ix, iy) or distance_cells[iy, ix] == 0.0:
            if t == 0.0:  # the start cell
                return 0.0
            # Entered where the ray crosses the later of the cell's two near faces (slab method). Rounding can put
            # a sample of a nearly axis-aligned ray one row or column too far: a face crossed after the sample is
            # not one it entered by.
            enter_x = ((ix - gx) * inv_c if c > 0.0 else (ix + 1.0 - gx) * inv_c) if c != 0.0 else -math.inf
            enter_y = ((iy - gy) * inv_s if s > 0.0 else (iy + 1.0 - gy) * inv_s) if s != 0.0 else -math.inf
            entered = max(enter_x if enter_x <= t else -math.inf, enter_y if enter_y <= t else -math.inf)
            return min((entered if entered > -math.inf else t) + RANGE_PAST_ENTRY_CELLS, max_cells)
        d = distance_cells[iy, ix]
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


class RangeMethod(abc.ABC):
    """Base of the range methods: holds the grid and the range cap, converts world poses to grid poses.

    Parameters
    ----------
    grid : OccupancyGrid
    max_range : float
        Range cap, metres.
    """

    name: ClassVar[str] = ""

    def __init__(self, grid: OccupancyGrid, max_range: float = DEFAULT_MAX_RANGE_M) -> None:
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

    def __init__(self, grid: OccupancyGrid, max_range: float = DEFAULT_MAX_RANGE_M) -> None:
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

    def __init__(self, grid: OccupancyGrid, max_range: float = DEFAULT_MAX_RANGE_M) -> None:
        super().__init__(grid, max_range)
        self.distance_cells = np.ascontiguousarray(grid.distance_field / np.float32(grid.resolution))

    def _cast(self, grid_poses: np.ndarray, angles: np.ndarray, out: np.ndarray) -> None:
        _ranges_marching(self.distance_cells, grid_poses, angles, self.max_cells, self.grid.resolution, out)

    @property
    def nbytes(self) -> int:
        return self.distance_cells.nbytes


class ScanSimulator2DRangeMethod(RangeMethod):
    """The lab's ScanSimulator2D: ray marching on the distance transform of cell centres, world headings in bins.

    See :mod:`localization.scan_simulator_2d` for the algorithm. Unknown cells count as the grid says
    (``unknown_is_occupied``); the lab's sensor model reads them as free.

    Parameters
    ----------
    grid : OccupancyGrid
    max_range : float
        Range cap, metres (the lab's simulator has none).
    theta_discretization : int
        Number of heading bins over a full turn (the lab's ``scan_theta_discretization``).
    epsilon : float
        The march stops where the distance transform is at most this, metres.
    """

    name = "scan_simulator_2d"

    def __init__(
        self,
        grid: OccupancyGrid,
        max_range: float = DEFAULT_MAX_RANGE_M,
        theta_discretization: int = DEFAULT_THETA_DISCRETIZATION,
        epsilon: float = scan_simulator_2d.DEFAULT_EPSILON_M,
    ) -> None:
        super().__init__(grid, max_range)
        if not (math.isfinite(epsilon) and epsilon >= 0):
            raise ValueError(f"epsilon must be a non-negative number of metres, got {epsilon!r}")
        self.cosines, self.sines = scan_simulator_2d.heading_table(theta_discretization)
        self.theta_discretization = int(theta_discretization)
        self.epsilon = float(epsilon)
        self.distance_cells = scan_simulator_2d.distance_transform(grid.blocked)

    def _cast(self, grid_poses: np.ndarray, angles: np.ndarray, out: np.ndarray) -> None:
        scan_simulator_2d.ranges_into(
            self.distance_cells,
            grid_poses,
            angles,
            float(self.grid.origin[2]),
            self.cosines,
            self.sines,
            self.epsilon / self.grid.resolution,
            self.max_cells,
            self.grid.resolution,
            out,
        )

    @property
    def nbytes(self) -> int:
        return self.distance_cells.nbytes + self.cosines.nbytes + self.sines.nbytes


class LookupRangeMethod(RangeMethod):
    """Ranges precomputed with the exact method for ``theta_discretization`` headings, read from memory.

    The table takes the first of two layouts that fits in ``max_memory_mb``:

    - ``cells`` (:class:`~localization.cell_table.CellTable`): a row of uint16 ranges per free cell, so that a
      particle's beams read one contiguous row; the fastest, at ``2 theta_discretization`` bytes per free cell.
    - ``lanes`` (:class:`~localization.lane_table.LaneTable`): the free runs of lanes one cell wide along each
      heading (a CDDT), one bisection per beam; its memory follows the length of the walls, not the free area.

    It is built once and cached on disk under ``$LOCALIZATION_CACHE_DIR`` (default ``~/.cache/racelab``), keyed by
    the map's content, the parameters and the layout; later starts memory-map a cached per-cell table and read a
    cached lane table.

    Parameters
    ----------
    grid : OccupancyGrid
    max_range : float
        Range cap, metres.
    theta_discretization : int
        Number of heading bins over a full turn (the lab's ``scan_theta_discretization``).
    cache : bool
        Whether to read and write the on-disk cache.
    max_memory_mb : float
        Most memory the table may take, MB of 1e6 bytes (the sensor model's ``lookup_max_memory``).

    Attributes
    ----------
    table : CellTable or LaneTable
        The table, of layout ``table.kind``.
    build_seconds : float
        Time the table took to build, 0 when it came from the cache.

    Raises
    ------
    ValueError
        For a bad argument, or when not even the lane table fits in ``max_memory_mb`` (naming both sizes).
    """

    name = "lookup"

    def __init__(
        self,
        grid: OccupancyGrid,
        max_range: float = DEFAULT_MAX_RANGE_M,
        theta_discretization: int = DEFAULT_THETA_DISCRETIZATION,
        cache: bool = True,
        max_memory_mb: float = DEFAULT_LOOKUP_MAX_MEMORY_MB,
    ) -> None:
        super().__init__(grid, max_range)
        if int(theta_discretization) != theta_discretization or theta_discretization < 1:
            raise ValueError(f"theta_discretization must be a positive integer, got {theta_discretization!r}")
        if not (math.isfinite(max_memory_mb) and max_memory_mb > 0):
            raise ValueError(f"max_memory_mb must be a positive number of MB, got {max_memory_mb!r}")
        self.theta_discretization = n = int(theta_discretization)
        self.bins_per_radian = n / (2.0 * math.pi)
        self.max_memory_mb = float(max_memory_mb)
        self._cells_bytes = cell_table.CellTable.bytes_needed(grid, n)
        fits = self._cells_bytes <= self.max_memory_mb * 1e6
        key = f"lookup_v{LOOKUP_FORMAT_VERSION}_{grid.digest}_{n}"
        self.cache_path = lookup_cache_dir() / (f"{key}_{self.max_range:g}m_cells.npy" if fits else f"{key}_lanes.npz")
        self.table: cell_table.CellTable | lane_table.LaneTable
        cached = self._load_cached(fits) if cache else None
        self.loaded_from_cache = cached is not None
        started = time.perf_counter()
        self.table = cached if cached is not None else self._build(fits)
        self.build_seconds = 0.0 if self.loaded_from_cache else time.perf_counter() - started
        if cache and not self.loaded_from_cache:
            self.save_to_cache()

    def save_to_cache(self) -> None:
        """Write the table to :attr:`cache_path` atomically, so that the next start reads it."""
        _save_atomically(self.cache_path, self.table.save)

    def _build(self, cells_fit: bool) -> cell_table.CellTable | lane_table.LaneTable:
        if cells_fit:
            return cell_table.CellTable.build(self.grid, self.theta_discretization, self.max_range)
        counts = lane_table.LaneTable.count_runs(self.grid, self.theta_discretization)
        self._check_lanes_fit(lane_table.LaneTable.bytes_needed(self.grid, counts))
        return lane_table.LaneTable.build(self.grid, self.theta_discretization, self.max_range, counts)

    def _load_cached(self, cells_fit: bool) -> cell_table.CellTable | lane_table.LaneTable | None:
        if not self.cache_path.is_file():
            return None
        n = self.theta_discretization
        if cells_fit:
            return cell_table.CellTable.load(self.cache_path, self.grid, n, self.max_range)
        lanes = lane_table.LaneTable.load(self.cache_path, self.grid, n, self.max_range)
        if lanes is not None:
            self._check_lanes_fit(lanes.nbytes)
        return lanes

    def _check_lanes_fit(self, lane_bytes: int) -> None:
        if lane_bytes > self.max_memory_mb * 1e6:
            raise ValueError(
                f"{self.grid.name}: the lookup table at {self.theta_discretization} headings needs "
                f"{self._cells_bytes / 1e6:.1f} MB as rows per free cell and {lane_bytes / 1e6:.1f} MB as lanes, "
                f"more than the {self.max_memory_mb:g} MB allowed; raise lookup_max_memory (the lookup method's "
                "max_memory_mb) or use range_method ray_marching"
            )

    def _cast(self, grid_poses: np.ndarray, angles: np.ndarray, out: np.ndarray) -> None:
        self.table.cast(grid_poses, self.beam_bins(angles), self.bins_per_radian, out)

    def beam_bins(self, angles: npt.ArrayLike) -> np.ndarray:
        """Beam angles ``(B,)`` in units of table bins, wrapped to ``[-n, n)`` for :func:`lookup_column`."""
        turns = np.asarray(angles, dtype=np.float64) * self.bins_per_radian
        n = self.theta_discretization
        return np.mod(turns + n, 2 * n) - n

    @property
    def nbytes(self) -> int:
        return self.table.nbytes


def lookup_cache_dir() -> Path:
    """Folder of cached lookup tables: ``$LOCALIZATION_CACHE_DIR``, else ``$XDG_CACHE_HOME/racelab``."""
    if os.environ.get(LOOKUP_CACHE_VARIABLE):
        return Path(os.environ[LOOKUP_CACHE_VARIABLE])
    return Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "racelab"


def _save_atomically(path: Path, write: Callable[[IO[bytes]], None]) -> None:
    """Call ``write`` on a temporary file beside ``path`` and rename it to ``path``, so readers never see a part."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.stem, suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            write(f)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


# The lookup's two layouts build on the kernels above; importing the modules (not their names) here lets either
# side be imported first.
from localization import cell_table, lane_table  # noqa: E402

RANGE_METHODS_BY_NAME: dict[str, type[RangeMethod]] = {
    cls.name: cls for cls in (ExactRangeMethod, RayMarchingRangeMethod, LookupRangeMethod, ScanSimulator2DRangeMethod)
}
RANGE_METHODS = tuple(RANGE_METHODS_BY_NAME)
"""The range methods' names, the reference first: ``("exact", "ray_marching", "lookup", "scan_simulator_2d")``."""


def range_method(grid: OccupancyGrid, name: str, max_range: float = DEFAULT_MAX_RANGE_M, **options: Any) -> RangeMethod:
    """Build a range method by name.

    Parameters
    ----------
    grid : OccupancyGrid
    name : {"exact", "ray_marching", "lookup", "scan_simulator_2d"}
    max_range : float
        Range cap, metres.
    **options
        Method options (``lookup``: ``theta_discretization``, ``cache``, ``max_memory_mb``; ``scan_simulator_2d``:
        ``theta_discretization``, ``epsilon``).

    Returns
    -------
    RangeMethod
    """
    if name not in RANGE_METHODS_BY_NAME:
        raise ValueError(f"unknown range method {name!r}; expected one of {list(RANGE_METHODS)}")
    return RANGE_METHODS_BY_NAME[name](grid, max_range=max_range, **options)
