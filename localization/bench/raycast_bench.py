"""Ray casting benchmark: build time, memory and millions of rays per second of each range method."""

from __future__ import annotations

import time
from collections.abc import Iterable
from typing import TYPE_CHECKING, Any, cast

import numba
import numpy as np

from localization.raycast import RANGE_METHODS, LookupRangeMethod, RangeMethod, range_method

if TYPE_CHECKING:
    from localization.map import OccupancyGrid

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


def bench_raycast(
    grid: OccupancyGrid, rng: np.random.Generator, num_poses: int = 10_000, threads: Iterable[int] = (1, 2)
) -> list[dict[str, Any]]:
    """Measure each range method on ``grid``.

    Returns
    -------
    list of dict
        One row per method: ``method``, ``build_s`` (construction, table build included when not cached),
        ``cached_start_s`` (a second construction), ``memory_mb``, and ``mrays_per_s_<k>t`` per thread count.
    """
    poses = grid.sample_free_poses(num_poses, rng)
    angles = np.linspace(-FIELD_OF_VIEW_RAD / 2, FIELD_OF_VIEW_RAD / 2, BEAMS)
    rows: list[dict[str, Any]] = []
    for name in RANGE_METHODS:
        options = {"cache": False} if name == "lookup" else {}
        started = time.perf_counter()
        method = range_method(grid, name, max_range=MAX_RANGE_M, **options)
        build_s = time.perf_counter() - started
        row: dict[str, Any] = {"method": name, "build_s": build_s, "memory_mb": method.nbytes / 1e6}
        if name == "lookup":
            cast(LookupRangeMethod, method).save_to_cache()
            started = time.perf_counter()
            method = range_method(grid, name, max_range=MAX_RANGE_M)
            row["cached_start_s"] = time.perf_counter() - started
        default_threads = numba.get_num_threads()
        # numba.config sets its NUMBA_* attributes at import time, which mypy cannot see.
        max_threads = numba.config.NUMBA_NUM_THREADS  # type: ignore[attr-defined]
        try:
            for k in threads:
                numba.set_num_threads(min(k, max_threads))
                row[f"mrays_per_s_{k}t"] = _rays_per_second(method, poses, angles) / 1e6
        finally:
            numba.set_num_threads(default_threads)
        rows.append(row)
    return rows
