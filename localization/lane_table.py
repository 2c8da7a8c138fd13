"""Free runs per heading lane: the lookup range method's compressed table, for maps too large for one row per cell.

The idea is the compressed directional distance transform of Walsh and Karaman ("CDDT: Fast Approximate 2D Ray
Casting for Accelerated Localization", ICRA 2018). For each heading bin ``k`` of ``n`` (the lab's 500), the map is
cut into lanes one cell wide, parallel to the heading: lane ``j`` holds the grid points whose coordinate across
the heading, ``v = -x sin(phi) + y cos(phi)``, lies in ``[v_min + j, v_min + j + 1)``. Along its centre line a
lane alternates between runs of free cells and runs of blocked ones. The table keeps, for every free run, where it
begins and ends along the heading (``u = x cos(phi) + y sin(phi)``, cells) and where a ray that starts in it and
goes either way stops, found once with :func:`~localization.raycast.cast_exact` from the run's ends, so the table
follows the exact method's convention for where a range ends. A ray from ``(x, y)`` reads its lane's runs, finds
the one holding ``u`` by bisection and returns the distance to that run's stop; where the lane's centre line is
blocked at ``u`` (a start within half a cell of a wall), the next lane towards the start is read instead.
Headings ``phi`` and ``phi + pi`` share their lanes (``n`` even), so there are ``n / 2`` lane sets.

Memory follows the walls rather than the free area: 16 bytes per free run per lane set, one offset per lane and
the map's blocked cells. At 500 headings the Stata basement takes 31 MB (1.5 million runs) against 319 MB for a
row of ranges per free cell, and the 100 m maze of :mod:`localization.bench.synthetic_map` 135 MB against 2.5 GB;
both build in 2 to 4 s instead of 16 to 130 s. The price is a bisection per beam instead of one read from a row
that all of a particle's beams share: 10 to 20 times fewer rays per second than the per-cell table, 3 to 5 times
more than ray marching.

Accuracy: the heading snaps to the nearest bin, as in the per-cell table, and the ray to its lane's centre line,
at most half a cell across the heading (the per-cell table moves the start to the cell centre, up to
``sqrt(0.5)`` cells); along the heading the start is kept exactly.
"""

from __future__ import annotations

import math
import zipfile
from pathlib import Path
from typing import IO, TYPE_CHECKING

import numba
import numpy as np

from localization.raycast import _outside, cast_exact, heading_bins, lookup_column

if TYPE_CHECKING:
    from localization.map import OccupancyGrid

RUN_FIELDS = 4
"""Per free run: where it begins and ends along the heading, and where rays from it stop forward and backward."""
RUN_BYTES = RUN_FIELDS * 4
_END_STEP_CELLS = 1e-3  # how far inside a run's ends the stops are cast from, cells


@numba.njit(cache=True)
def _lane_span(c: float, s: float, v: float, width: int, height: int) -> tuple[float, float]:
    """The interval of ``u`` where the line ``u (c, s) + v (-s, c)`` lies in ``[0, width] x [0, height]``."""
    lo = -math.inf
    hi = math.inf
    if c != 0.0:
        a = v * s / c
        b = (width + v * s) / c
        lo = max(lo, min(a, b))
        hi = min(hi, max(a, b))
    elif not 0.0 <= -v * s <= width:
        return 0.0, -1.0
    if s != 0.0:
        a = -v * c / s
        b = (height - v * c) / s
        lo = max(lo, min(a, b))
        hi = min(hi, max(a, b))
    elif not 0.0 <= v * c <= height:
        return 0.0, -1.0
    return lo, hi


@numba.njit(cache=True)
def _free_runs(blocked: np.ndarray, c: float, s: float, v: float, out: np.ndarray) -> int:
    """Free runs ``[a, b]`` (``u``, cells) of a lane's centre line, in order; written to ``out`` if it has rows.

    Returns the number of runs. The line is walked cell by cell (Amanatides-Woo) from where it enters the map to
    where it leaves it.
    """
    height, width = blocked.shape
    u_in, u_out = _lane_span(c, s, v, width, height)
    if not u_out > u_in:
        return 0
    x0 = u_in * c - v * s
    y0 = u_in * s + v * c
    ix = min(max(math.floor(x0 + 1e-9 * c), 0), width - 1)
    iy = min(max(math.floor(y0 + 1e-9 * s), 0), height - 1)
    step_x = 1 if c > 0.0 else -1
    step_y = 1 if s > 0.0 else -1
    t_delta_x = abs(1.0 / c) if c != 0.0 else math.inf
    t_delta_y = abs(1.0 / s) if s != 0.0 else math.inf
    if c > 0.0:
        t_next_x = (ix + 1.0 - x0) / c
    elif c < 0.0:
        t_next_x = (x0 - ix) / -c
    else:
        t_next_x = math.inf
    if s > 0.0:
        t_next_y = (iy + 1.0 - y0) / s
    elif s < 0.0:
        t_next_y = (y0 - iy) / -s
    else:
        t_next_y = math.inf
    length = u_out - u_in
    count = 0
    free = not blocked[iy, ix]
    start = 0.0
    while True:
        if t_next_x < t_next_y:
            t = t_next_x
            ix += step_x
            t_next_x += t_delta_x
        else:
            t = t_next_y
            iy += step_y
            t_next_y += t_delta_y
        if t >= length or _outside(width, height, ix, iy):
            break
        now_free = not blocked[iy, ix]
        if now_free and not free:
            start = t
        elif free and not now_free:
            if out.shape[0] > 0:
                out[count, 0] = u_in + start
                out[count, 1] = u_in + t
            count += 1
        free = now_free
    if free:
        if out.shape[0] > 0:
            out[count, 0] = u_in + start
            out[count, 1] = u_out
        count += 1
    return count


@numba.njit(cache=True, parallel=True)
def _count_runs(
    blocked: np.ndarray, cos_phi: np.ndarray, sin_phi: np.ndarray, v_min: np.ndarray, counts: np.ndarray
) -> None:
    """Free runs of every lane ``(n_sets, max_lanes)`` into ``counts``."""
    none = np.empty((0, 2))
    for k in numba.prange(cos_phi.shape[0]):
        for j in range(counts.shape[1]):
            counts[k, j] = _free_runs(blocked, cos_phi[k], sin_phi[k], v_min[k] + j + 0.5, none)


@numba.njit(cache=True, parallel=True)
def _fill_runs(
    blocked: np.ndarray,
    cos_phi: np.ndarray,
    sin_phi: np.ndarray,
    v_min: np.ndarray,
    offsets: np.ndarray,
    runs: np.ndarray,
) -> None:
    """Every lane's runs and their stops into ``runs`` at ``offsets``, cast with :func:`cast_exact`."""
    height, width = blocked.shape
    for k in numba.prange(cos_phi.shape[0]):
        c = cos_phi[k]
        s = sin_phi[k]
        forward = math.atan2(s, c)
        backward = forward + math.pi
        ends = np.empty((width + height + 2, 2))
        for j in range(offsets.shape[1] - 1):
            v = v_min[k] + j + 0.5
            first = offsets[k, j]
            for i in range(_free_runs(blocked, c, s, v, ends)):
                a = ends[i, 0]
                b = ends[i, 1]
                inset = min(_END_STEP_CELLS, 0.25 * (b - a))
                u = b - inset
                stop_forward = u + cast_exact(blocked, u * c - v * s, u * s + v * c, forward, math.inf)
                u = a + inset
                stop_backward = u - cast_exact(blocked, u * c - v * s, u * s + v * c, backward, math.inf)
                runs[first + i, 0] = a
                runs[first + i, 1] = b
                runs[first + i, 2] = stop_forward
                runs[first + i, 3] = stop_backward


@numba.njit(cache=True, inline="always")
def _run_at(offsets: np.ndarray, runs: np.ndarray, k: int, j: int, u: float) -> int:
    """Index of the free run of lane ``j`` of set ``k`` that holds ``u``, or -1 if ``u`` is blocked there."""
    lo = offsets[k, j]
    end = offsets[k, j + 1]
    hi = end
    while lo < hi:
        mid = (lo + hi) >> 1
        if runs[mid, 1] <= u:
            lo = mid + 1
        else:
            hi = mid
    return -1 if lo == end or runs[lo, 0] > u else lo


@numba.njit(cache=True, inline="always")
def lane_range(lanes: tuple, gx: float, gy: float, k: int) -> float:
    """Distance in cells from grid point ``(gx, gy)`` along heading bin ``k``, from :attr:`LaneTable.arrays`.

    Not capped at the max range. Where the lane's centre line is blocked at the start (a start within half a cell
    of a wall), the next lane towards the start is read instead; 0 if that one is blocked there too.
    """
    cos_phi, sin_phi, v_min, n_lanes, offsets, runs = lanes
    n_sets = cos_phi.shape[0]
    forward = k < n_sets
    if not forward:
        k -= n_sets
    c = cos_phi[k]
    s = sin_phi[k]
    u = gx * c + gy * s
    v = gy * c - gx * s - v_min[k]
    j = min(max(math.floor(v), 0), n_lanes[k] - 1)
    i = _run_at(offsets, runs, k, j, u)
    if i < 0:
        j = min(max(j + 1 if v - j >= 0.5 else j - 1, 0), n_lanes[k] - 1)
        i = _run_at(offsets, runs, k, j, u)
        if i < 0:
            return 0.0
    distance = runs[i, 2] - u if forward else u - runs[i, 3]
    return max(distance, 0.0)


@numba.njit(cache=True, inline="always")
def start_is_free(blocked: np.ndarray, gx: float, gy: float) -> bool:
    """Whether grid point ``(gx, gy)`` lies in a free cell of the map."""
    height, width = blocked.shape
    ix = math.floor(gx)
    iy = math.floor(gy)
    return not _outside(width, height, ix, iy) and not blocked[iy, ix]


@numba.njit(cache=True, parallel=True)
def _ranges(
    lanes: tuple,
    blocked: np.ndarray,
    grid_poses: np.ndarray,
    beam_bins: np.ndarray,
    bins_per_radian: float,
    n_bins: int,
    max_cells: float,
    resolution: float,
    out: np.ndarray,
) -> None:
    for p in numba.prange(grid_poses.shape[0]):
        gx = grid_poses[p, 0]
        gy = grid_poses[p, 1]
        if not start_is_free(blocked, gx, gy):
            out[p, :] = 0.0
            continue
        base = heading_bins(grid_poses[p, 2], bins_per_radian, n_bins)
        for b in range(beam_bins.shape[0]):
            k = lookup_column(base, beam_bins[b], n_bins)
            out[p, b] = min(lane_range(lanes, gx, gy, k), max_cells) * resolution


class LaneTable:
    """The free runs of every heading lane of a map, and the ranges read from them.

    Build one with :meth:`build` (or :meth:`load` a saved one); :meth:`bytes_needed` tells its size first.

    Parameters
    ----------
    grid : OccupancyGrid
    n_bins : int
        Heading bins over a full turn; lane sets are shared by opposite headings when it is even.
    max_range : float
        Range cap of :meth:`cast`, metres (the runs themselves do not depend on it).
    offsets : ndarray of int64, shape (n_sets, max_lanes + 1)
        Lane ``j`` of set ``k`` holds runs ``offsets[k, j]`` to ``offsets[k, j + 1]``.
    runs : ndarray of float32, shape (R, 4)
        Per run, along its heading, in cells: begin, end, forward stop, backward stop.

    Attributes
    ----------
    arrays : tuple
        ``(cos_phi, sin_phi, v_min, n_lanes, offsets, runs)``, the argument of :func:`lane_range`.
    """

    kind = "lanes"

    def __init__(
        self, grid: OccupancyGrid, n_bins: int, max_range: float, offsets: np.ndarray, runs: np.ndarray
    ) -> None:
        self.grid = grid
        self.n_bins = n_bins
        self.max_cells = max_range / grid.resolution
        self.blocked = np.ascontiguousarray(grid.blocked)
        self.cos_phi, self.sin_phi, self.v_min, self.n_lanes = _lane_sets(grid, n_bins)
        if not _fit(offsets, runs, self.n_lanes):
            raise ValueError(f"these lane runs do not fit {grid.name} at {n_bins} headings")
        self.offsets = offsets
        self.runs = runs
        self.arrays = (self.cos_phi, self.sin_phi, self.v_min, self.n_lanes, offsets, runs)

    @staticmethod
    def count_runs(grid: OccupancyGrid, n_bins: int) -> np.ndarray:
        """Free runs per lane, ``(n_sets, max_lanes)`` int64: a cheap first pass that sizes the table."""
        cos_phi, sin_phi, v_min, n_lanes = _lane_sets(grid, n_bins)
        counts = np.zeros((n_lanes.size, int(n_lanes.max())), dtype=np.int64)
        _count_runs(np.ascontiguousarray(grid.blocked), cos_phi, sin_phi, v_min, counts)
        return counts

    @staticmethod
    def bytes_needed(grid: OccupancyGrid, counts: np.ndarray) -> int:
        """Memory of the table whose lanes hold ``counts`` runs, with the map's blocked cells, bytes."""
        return int(counts.sum()) * RUN_BYTES + (counts.size + counts.shape[0]) * 8 + grid.blocked.size

    @classmethod
    def build(cls, grid: OccupancyGrid, n_bins: int, max_range: float, counts: np.ndarray | None = None) -> LaneTable:
        """Walk every lane of every heading and cast the stops of its free runs; ``counts`` from :meth:`count_runs`."""
        counts = cls.count_runs(grid, n_bins) if counts is None else counts
        offsets = np.zeros((counts.shape[0], counts.shape[1] + 1), dtype=np.int64)
        ends = np.cumsum(counts.ravel()).reshape(counts.shape)
        offsets[:, 1:] = ends
        offsets[1:, 0] = ends[:-1, -1]
        runs = np.empty((int(ends[-1, -1]), RUN_FIELDS), dtype=np.float32)
        cos_phi, sin_phi, v_min, _ = _lane_sets(grid, n_bins)
        _fill_runs(np.ascontiguousarray(grid.blocked), cos_phi, sin_phi, v_min, offsets, runs)
        return cls(grid, n_bins, max_range, offsets, runs)

    @classmethod
    def load(cls, path: Path, grid: OccupancyGrid, n_bins: int, max_range: float) -> LaneTable | None:
        """The table saved at ``path`` by :meth:`save`, or None if it is missing, damaged or of another map."""
        try:
            with open(path, "rb") as file, np.load(file) as saved:
                offsets, runs = saved["offsets"], saved["runs"]
            return cls(grid, n_bins, max_range, offsets, runs)
        except (OSError, ValueError, KeyError, IndexError, EOFError, zipfile.BadZipFile):
            return None

    def save(self, file: IO[bytes]) -> None:
        """Write ``offsets`` and ``runs`` as an uncompressed ``.npz`` to an open binary file."""
        np.savez(file, offsets=self.offsets, runs=self.runs)

    def cast(self, grid_poses: np.ndarray, beam_bins: np.ndarray, bins_per_radian: float, out: np.ndarray) -> None:
        """Fill ``out`` ``(N, B)`` with ranges in metres for grid poses ``(N, 3)`` and beams in bins ``(B,)``."""
        _ranges(
            self.arrays,
            self.blocked,
            grid_poses,
            beam_bins,
            bins_per_radian,
            self.n_bins,
            self.max_cells,
            self.grid.resolution,
            out,
        )

    @property
    def nbytes(self) -> int:
        """Memory of the runs, the lane offsets and the blocked cells, bytes."""
        return self.runs.nbytes + self.offsets.nbytes + self.blocked.nbytes


def _lane_sets(grid: OccupancyGrid, n_bins: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per lane set: the heading's cosine and sine, the smallest ``v`` on the map and the number of lanes."""
    n_sets = n_bins // 2 if n_bins % 2 == 0 else n_bins
    phi = 2.0 * np.pi * np.arange(n_sets) / n_bins
    cos_phi, sin_phi = np.cos(phi), np.sin(phi)
    corners = np.array([[0.0, 0.0], [grid.width, 0.0], [0.0, grid.height], [grid.width, grid.height]])
    v = corners[:, 1:2] * cos_phi - corners[:, 0:1] * sin_phi
    v_min = v.min(axis=0)
    n_lanes = np.maximum(np.ceil(v.max(axis=0) - v_min), 1).astype(np.int64)
    return cos_phi, sin_phi, v_min, n_lanes


def _fit(offsets: np.ndarray, runs: np.ndarray, n_lanes: np.ndarray) -> bool:
    """Whether ``offsets`` and ``runs`` are a lane table for lane sets of ``n_lanes`` lanes: types, shapes, and
    offsets that run up through every run (the kernels read them unchecked)."""
    if offsets.dtype != np.int64 or offsets.shape != (n_lanes.size, int(n_lanes.max()) + 1):
        return False
    if runs.dtype != np.float32 or runs.ndim != 2 or runs.shape[1] != RUN_FIELDS:
        return False
    chained = np.array_equal(offsets[1:, 0], offsets[:-1, -1])
    return bool(chained and offsets[0, 0] == 0 and offsets[-1, -1] == runs.shape[0] and np.all(np.diff(offsets) >= 0))
