"""Full-update benchmark of the particle filter: predict + update (with resampling) + estimate.

Each timed update starts from the same particle cloud: spread uniformly over free space (the hardest case for
the memory system, as the reference figures for RangeLibc were measured) or tracking around the true pose. The
same update is also timed "the plain way": a
numba kernel, parallel over particles, that sphere-traces every beam on the distance field and looks the result up
in the sensor model table.
"""

from __future__ import annotations

import math
import resource
import subprocess
import sys
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any, cast

import numba
import numpy as np

from localization.bench.threads import numba_threads
from localization.map import OccupancyGrid
from localization.particle_filter import ParticleFilter
from localization.raycast import DEFAULT_LOOKUP_MAX_MEMORY_MB, RANGE_METHODS, RayMarchingRangeMethod, range_method
from localization.sensor_model import SensorModel

PARTICLE_COUNTS = (200, 1000, 4000, 10_000)
SCAN_BEAMS = 1081
SCAN_FOV_RAD = math.radians(270.0)


@numba.njit(cache=True, parallel=True)
def _plain_log_likelihood(
    distance_cells: np.ndarray,
    grid_poses: np.ndarray,
    angles: np.ndarray,
    z_px: np.ndarray,
    log_table: np.ndarray,
    max_cells: float,
    px_per_cell: float,
    out: np.ndarray,
) -> None:
    height, width = distance_cells.shape
    z_max = log_table.shape[0] - 1
    for p in numba.prange(grid_poses.shape[0]):
        total = 0.0
        for b in range(angles.shape[0]):
            theta = grid_poses[p, 2] + angles[b]
            c, s = math.cos(theta), math.sin(theta)
            t = 0.0
            while t < max_cells:
                ix = math.floor(grid_poses[p, 0] + t * c)
                iy = math.floor(grid_poses[p, 1] + t * s)
                if ix < 0 or iy < 0 or ix >= width or iy >= height:
                    break
                d = distance_cells[iy, ix]
                if d == 0.0:
                    break
                t += max(d, 1.0)
            d_px = min(int(min(t, max_cells) * px_per_cell + 0.5), z_max)
            total += log_table[z_px[b], d_px]
        out[p] = total


class PlainSensorModel(SensorModel):
    """The sensor model computed the plain way: sphere tracing per beam (stepping by the distance field, at
    least one cell), then the table lookup; no precomputed ranges."""

    def __init__(self, grid: OccupancyGrid, **settings: Any) -> None:
        super().__init__(grid, **{**settings, "range_method": "ray_marching"})

    def log_likelihood(
        self,
        particles: np.ndarray,
        observation: np.ndarray,
        angles: np.ndarray | None = None,
        skip_beams: bool = False,
    ) -> np.ndarray:
        if skip_beams and self.config.beam_skip_distance > 0:
            raise ValueError("beam_skip_distance: the plain model scores every beam; expected 0")
        angles = self.beam_angles if angles is None else np.asarray(angles, dtype=float)
        grid_poses = np.ascontiguousarray(self.grid.poses_to_grid(self.lidar_poses(particles)))
        out = np.empty(grid_poses.shape[0])
        method = cast(RayMarchingRangeMethod, self.range_method)  # the range method __init__ asks for
        _plain_log_likelihood(
            method.distance_cells,
            grid_poses,
            angles,
            self.measured_pixels(observation),
            self._log_table,
            method.max_cells,
            self.grid.resolution / self.map_pixel_m,
            out,
        )
        return out * self.squash_exponent


def _scan_at(grid: OccupancyGrid, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    angles = np.linspace(-SCAN_FOV_RAD / 2, SCAN_FOV_RAD / 2, SCAN_BEAMS)
    return range_method(grid, "exact").ranges(pose, angles)[0], angles


def _median_seconds(
    call: Callable[[], object], min_seconds: float, setup: Callable[[], object] = lambda: None
) -> float:
    """Median seconds of ``call`` over at least ``min_seconds`` and 5 calls, each after an untimed ``setup``, once
    a first call (numba's compilation or cache load) is done."""
    setup()
    call()
    timings: list[float] = []
    while sum(timings) < min_seconds or len(timings) < 5:
        setup()
        started = time.perf_counter()
        call()
        timings.append(time.perf_counter() - started)
    return float(np.median(timings))


def _time_updates(
    pf: ParticleFilter,
    cloud: np.ndarray,
    ranges: np.ndarray,
    angles: np.ndarray,
    odometry: np.ndarray,
    min_seconds: float,
) -> float:
    """Median seconds of predict + update + estimate, restoring the same particle cloud before each one."""

    def update() -> None:
        pf.predict(odometry)
        pf.update(ranges, angles)
        pf.estimate()

    return _median_seconds(update, min_seconds, setup=lambda: pf.set_particles(cloud))


def bench_filter(
    grid: OccupancyGrid,
    seed: int = 0,
    counts: Iterable[int] = PARTICLE_COUNTS,
    min_seconds: float = 1.0,
    lookup_max_memory: float = DEFAULT_LOOKUP_MAX_MEMORY_MB,
) -> list[dict[str, Any]]:
    """Median time of one full update for each range method, particle count and cloud, and the plain way.

    Two clouds: ``spread``, uniform over free space (global localisation, every particle in its own table row),
    and ``tracking``, 0.1 m / 0.1 rad around the pose of the scan (the car's steady state). The lookup method's
    table takes the layout that ``lookup_max_memory`` (MB) allows.

    Returns
    -------
    list of dict
        ``method``, ``particles``, ``spread_ms``, ``spread_per_s``, ``tracking_ms``, ``tracking_per_s``,
        ``peak_rss_mb`` (the process's peak so far).
    """
    centres = grid.free_cell_centres()
    pose = np.array([*centres[len(centres) // 2], 0.0])
    ranges, angles = _scan_at(grid, pose)
    odometry = np.array([0.05, 0.0, 0.01])
    rows: list[dict[str, Any]] = []
    for name in (*RANGE_METHODS, "plain"):
        for n in counts:
            rng = np.random.default_rng(seed)
            # n particles, always: KLD sampling would take a spread cloud to max_particles, and recovery would
            # inject guesses into a cloud that no scan fits. Beam skipping off, so that every method is timed on
            # its own fused scoring (skipping scores cast ranges, the same path for all).
            fixed: dict[str, Any] = {"kld_sampling": False, "recovery": "off", "beam_skip_distance": 0.0}
            if name == "plain":
                pf = ParticleFilter(grid, n, rng=rng, sensor_model=PlainSensorModel(grid), **fixed)
            else:
                pf = ParticleFilter(grid, n, rng=rng, range_method=name, lookup_max_memory=lookup_max_memory, **fixed)
            pf.initialize_global()
            clouds = {"spread": pf.particles}
            pf.initialize(pose)
            clouds["tracking"] = pf.particles
            seconds = min_seconds if n <= 4000 or name == "lookup" else 0.3
            row: dict[str, Any] = {"method": name, "particles": n}
            for cloud_name, cloud in clouds.items():
                median = _time_updates(pf, cloud, ranges, angles, odometry, seconds)
                row[f"{cloud_name}_ms"] = median * 1e3
                row[f"{cloud_name}_per_s"] = 1.0 / median
            row["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
            rows.append(row)
    return rows


LAB_PARTICLES = 200
"""The RSS lab's particle count, at which :func:`fixed_cost` compares the full update with its ray casting."""


def fixed_cost(
    grid: OccupancyGrid,
    seed: int = 0,
    threads: Iterable[int] = (1, 2),
    min_seconds: float = 1.0,
    lookup_max_memory: float = DEFAULT_LOOKUP_MAX_MEMORY_MB,
) -> list[dict[str, Any]]:
    """The full update's cost beside the cost of casting its rays alone, at the lab's size, per thread count.

    The filter is the default one with the lookup range method, :data:`LAB_PARTICLES` particles tracking (0.1 m /
    0.1 rad around the pose of the scan), every beam scored and the count fixed, as in :func:`bench_filter`. Its
    rays alone are the same range method's ``ranges`` of the cloud's lidar poses for the scored beams, timed in the
    same run, right after the updates.

    Returns
    -------
    list of dict
        Per thread count: ``threads``, ``update_ms`` (predict + update + estimate, median), ``rays``,
        ``raycast_ms`` (casting those rays, median) and ``ratio`` (the first over the second).
    """
    centres = grid.free_cell_centres()
    pose = np.array([*centres[len(centres) // 2], 0.0])
    ranges, angles = _scan_at(grid, pose)
    odometry = np.array([0.05, 0.0, 0.01])
    fixed: dict[str, Any] = {"kld_sampling": False, "recovery": "off", "beam_skip_distance": 0.0}
    pf = ParticleFilter(
        grid, LAB_PARTICLES, rng=np.random.default_rng(seed), lookup_max_memory=lookup_max_memory, **fixed
    )
    pf.initialize(pose)
    cloud = pf.particles
    model = cast(SensorModel, pf.sensor_model)
    _, beam_angles = pf.beams_for(angles)
    lidar_poses = model.lidar_poses(cloud)
    rows: list[dict[str, Any]] = []
    for k in threads:
        with numba_threads(k):
            update_s = _time_updates(pf, cloud, ranges, angles, odometry, min_seconds)
            raycast_s = _median_seconds(lambda: model.range_method.ranges(lidar_poses, beam_angles), min_seconds)
        rows.append(
            {
                "threads": k,
                "update_ms": update_s * 1e3,
                "rays": lidar_poses.shape[0] * beam_angles.size,
                "raycast_ms": raycast_s * 1e3,
                "ratio": update_s / raycast_s,
            }
        )
    return rows


STARTUP_SCRIPT = """
import sys, time
started = time.perf_counter()
import numpy as np
from localization.bench.synthetic_map import maze_map
from localization.map import load_map
from localization.particle_filter import ParticleFilter
grid = maze_map(int(sys.argv[2])) if int(sys.argv[2]) else load_map(sys.argv[1])
pf = ParticleFilter(
    grid, 4000, rng=np.random.default_rng(0), lookup_max_memory=float(sys.argv[3]), kld_sampling=False
)
pf.initialize_global()
pf.predict([0.05, 0.0, 0.0])
angles = np.linspace(-2.35, 2.35, 1081)
pf.update(np.full(1081, 5.0), angles)
print(time.perf_counter() - started)
"""


def startup_seconds(
    map_name: str | Path, synthetic_size: int = 0, lookup_max_memory: float = DEFAULT_LOOKUP_MAX_MEMORY_MB
) -> float:
    """Seconds from a fresh interpreter to the first finished update (map load, table cache, numba cache).

    The map is ``map_name``, or the :func:`~localization.bench.synthetic_map.maze_map` of ``synthetic_size``
    cells a side when that is not 0.
    """
    arguments = [str(map_name), str(synthetic_size), str(lookup_max_memory)]
    out = subprocess.run([sys.executable, "-c", STARTUP_SCRIPT, *arguments], capture_output=True, text=True, check=True)
    return float(out.stdout.strip().splitlines()[-1])
