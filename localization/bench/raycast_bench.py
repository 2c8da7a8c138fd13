"""Ray casting benchmark: build time and memory, error against ``exact`` and millions of rays per second of each range
method."""

from __future__ import annotations

import concurrent.futures
import math
import multiprocessing
import resource
import time
from collections.abc import Iterable
from typing import Any

import numba
import numpy as np

from localization.bench.threads import numba_threads
from localization.cell_table import CellTable
from localization.lane_table import LaneTable
from localization.map import OccupancyGrid
from localization.raycast import (
    DEFAULT_LOOKUP_MAX_MEMORY_MB,
    RANGE_METHODS,
    LookupRangeMethod,
    RangeMethod,
    range_method,
)

BEAMS = 100
FIELD_OF_VIEW_RAD = 4.71
MAX_RANGE_M = 10.0


def _rays_per_second(method: RangeMethod, poses: np.ndarray, angles: np.ndarray, min_seconds: float = 0.5) -> float:
    method.ranges(poses[:8], angles)  # compile or load from numba's cache outside the timing
    calls, started = 0, time.perf_counter()
    while True:
        method.ranges(poses, angles)
        calls += 1
        elapsed = time.perf_counter() - started
        if elapsed >= min_seconds:
            return calls * poses.shape[0] * angles.shape[0] / elapsed


@numba.njit(cache=True, parallel=True)
def _gather(table: np.ndarray, rows: np.ndarray, columns: np.ndarray, quantum: float, out: np.ndarray) -> None:
    """The lookup's memory reads alone: ``out[p, b] = table[rows[p], columns[p, b]] * quantum``, with the rows and
    columns the per-cell lookup would read worked out beforehand."""
    for p in numba.prange(rows.shape[0]):
        row = rows[p]
        if row < 0:
            out[p, :] = 0.0
            continue
        for b in range(columns.shape[1]):
            out[p, b] = table[row, columns[p, b]] * quantum


def lookup_reads(method: LookupRangeMethod, poses: np.ndarray, angles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Where the per-cell lookup reads its table: the row of each pose ``(N,)`` (-1 off the free cells) and the
    column of each beam ``(N, B)``, computed as the lookup kernel computes them (:func:`~localization.raycast.
    lookup_row`, :func:`~localization.raycast.heading_bins`, :func:`~localization.raycast.lookup_column`)."""
    table = method.table
    if not isinstance(table, CellTable):
        raise ValueError(f"the lookup table's layout is {table.kind!r}, not the per-cell one")
    grid_poses = method.grid.poses_to_grid(poses)
    n_bins = table.rows.shape[1]
    ix, iy = np.floor(grid_poses[:, 0]).astype(np.int64), np.floor(grid_poses[:, 1]).astype(np.int64)
    inside = (ix >= 0) & (iy >= 0) & (ix < method.grid.width) & (iy < method.grid.height)
    rows = np.full(poses.shape[0], -1, dtype=np.int64)
    rows[inside] = table.free_index[iy[inside], ix[inside]]
    base = grid_poses[:, 2] * method.bins_per_radian
    base = base - np.floor(base / n_bins) * n_bins
    columns = np.floor(base[:, None] + method.beam_bins(angles)[None, :] + 0.5).astype(np.int64)
    return rows, np.ascontiguousarray(np.mod(columns, n_bins).astype(np.int32))


def gather_rays_per_second(
    method: LookupRangeMethod, poses: np.ndarray, angles: np.ndarray, min_seconds: float = 0.5
) -> float | None:
    """Rays per second of the per-cell lookup table's access pattern alone (the memory's limit for it), or None for
    a table of another layout.

    The timed kernel only reads the table where the lookup would (:func:`lookup_reads`, worked out beforehand),
    so the ratio of the lookup's rays per second to this is the share of the memory's limit the lookup reaches.
    """
    if not isinstance(method.table, CellTable):
        return None
    table = method.table
    rows, columns = lookup_reads(method, poses, angles)
    out = np.empty((poses.shape[0], angles.shape[0]))
    _gather(table.rows, rows[:8], columns[:8], table.quantum, out[:8])  # compile outside the timing
    calls, started = 0, time.perf_counter()
    while True:
        _gather(table.rows, rows, columns, table.quantum, out)
        calls += 1
        elapsed = time.perf_counter() - started
        if elapsed >= min_seconds:
            return calls * poses.shape[0] * angles.shape[0] / elapsed


def bench_raycast(
    grid: OccupancyGrid,
    rng: np.random.Generator,
    num_poses: int = 10_000,
    threads: Iterable[int] = (1, 2),
    lookup_max_memory: float = DEFAULT_LOOKUP_MAX_MEMORY_MB,
) -> list[dict[str, Any]]:
    """Measure each range method on ``grid``.

    Parameters
    ----------
    grid : OccupancyGrid
    rng : numpy.random.Generator
        Draws the poses.
    num_poses : int
        Random free poses per call, each with :data:`BEAMS` beams.
    threads : iterable of int
        numba thread counts to time.
    lookup_max_memory : float
        The lookup method's memory cap, MB; it picks the table's layout.

    Returns
    -------
    list of dict
        One row per method: ``method``, ``layout`` (the lookup table's), ``build_s`` (construction in a fresh
        process, the lookup table built from scratch), ``build_peak_mb`` (how much that process's peak RSS rose
        meanwhile), ``cached_start_s`` (a construction from the lookup cache), ``memory_mb``,
        ``p99_error_cells`` and ``max_error_cells`` (against ``exact``, in cells) and ``mrays_per_s_<k>t`` per
        thread count; the lookup's row also has ``gather_mrays_per_s_<k>t``, its access pattern's memory limit
        (:func:`gather_rays_per_second`; NaN for the lane layout).
    """
    poses = grid.sample_free_poses(num_poses, rng)
    angles = np.linspace(-FIELD_OF_VIEW_RAD / 2, FIELD_OF_VIEW_RAD / 2, BEAMS)
    rows: list[dict[str, Any]] = []
    reference = range_method(grid, "exact", max_range=MAX_RANGE_M).ranges(poses, angles)
    for name in RANGE_METHODS:
        options: dict[str, Any] = {"max_memory_mb": lookup_max_memory} if name == "lookup" else {}
        # A fresh process builds it (and writes the lookup cache), so that its peak memory is its own.
        spawn = multiprocessing.get_context("spawn")
        with concurrent.futures.ProcessPoolExecutor(max_workers=1, mp_context=spawn) as pool:
            build_s, build_peak_mb = pool.submit(_build, grid, name, options).result()
        started = time.perf_counter()
        method = range_method(grid, name, max_range=MAX_RANGE_M, **options)
        row: dict[str, Any] = {
            "method": name,
            "build_s": build_s,
            "build_peak_mb": build_peak_mb,
            "memory_mb": method.nbytes / 1e6,
        }
        if isinstance(method, LookupRangeMethod):
            row["layout"] = method.table.kind
            row["cached_start_s"] = time.perf_counter() - started
        error_cells = np.abs(method.ranges(poses, angles) - reference) / grid.resolution
        row["p99_error_cells"] = float(np.percentile(error_cells, 99))
        row["max_error_cells"] = float(error_cells.max())
        for k in threads:
            with numba_threads(k):
                row[f"mrays_per_s_{k}t"] = _rays_per_second(method, poses, angles) / 1e6
                if isinstance(method, LookupRangeMethod):
                    gather = gather_rays_per_second(method, poses, angles)
                    row[f"gather_mrays_per_s_{k}t"] = math.nan if gather is None else gather / 1e6
        rows.append(row)
    return rows


def _build(grid: OccupancyGrid, name: str, options: dict[str, Any]) -> tuple[float, float]:
    """Build range method ``name`` (a lookup table from scratch, then cached): seconds, and how much the process's
    peak resident memory rose meanwhile, MB of 1e6 bytes."""
    room = np.pad(np.zeros((8, 8), dtype=bool), 1, constant_values=True)
    tiny = OccupancyGrid(room, np.ones_like(room), 0.1, [0.0, 0.0, 0.0])
    if name == "lookup":  # load numba's compiled kernels first, on a tiny map and without caching its table
        CellTable.build(tiny, 8, 1.0)
        LaneTable.build(tiny, 8, 1.0)
    else:
        range_method(tiny, name, max_range=1.0)
    before = _peak_rss_bytes()
    started = time.perf_counter()
    fresh = {"cache": False} if name == "lookup" else {}
    method = range_method(grid, name, max_range=MAX_RANGE_M, **fresh, **options)
    seconds = time.perf_counter() - started
    if isinstance(method, LookupRangeMethod):
        method.save_to_cache()
    return seconds, (_peak_rss_bytes() - before) / 1e6


def _peak_rss_bytes() -> int:
    """This process's peak resident memory: Linux's VmHWM, which starts afresh in a new process, unlike
    ``ru_maxrss``, which a spawned process inherits from its parent; ``ru_maxrss`` where there is no /proc."""
    try:
        with open("/proc/self/status") as status:
            line = next(line for line in status if line.startswith("VmHWM:"))
        return int(line.split()[1]) * 1024
    except (OSError, StopIteration):
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
