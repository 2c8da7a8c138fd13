"""Sensor model benchmark: one ``log_likelihood`` call of the beam model and of the likelihood field.

Both models score the same 100-beam scan, ray-cast (``exact``) from a random free pose, at the same random free
poses; the beam model with its default range method (``lookup``, its table loaded from the disk cache after the
first build), the likelihood field with its per-cell table of log-probabilities. Each call is timed on 1 thread
and on numba's default thread count.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Iterable
from typing import Any

import numba
import numpy as np

from localization.bench.threads import numba_threads
from localization.map import OccupancyGrid
from localization.raycast import DEFAULT_LOOKUP_MAX_MEMORY_MB, range_method
from localization.sensor_model import SENSOR_MODEL_NAMES, SensorConfig
from localization.sensor_models import AnySensorModel, sensor_model_from_config

PARTICLE_COUNTS = (200, 2000)
BEAMS = 100


def _seconds_per_call(
    model: AnySensorModel, particles: np.ndarray, observation: np.ndarray, angles: np.ndarray, min_seconds: float
) -> float:
    """The mean wall time of ``model.log_likelihood`` over at least ``min_seconds`` of calls, s."""
    model.log_likelihood(particles[:8], observation, angles)  # compile or load from numba's cache outside the timing
    calls, started = 0, time.perf_counter()
    while True:
        model.log_likelihood(particles, observation, angles)
        calls += 1
        elapsed = time.perf_counter() - started
        if elapsed >= min_seconds:
            return elapsed / calls


def bench_sensor(
    grid: OccupancyGrid,
    rng: np.random.Generator,
    particle_counts: Iterable[int] = PARTICLE_COUNTS,
    threads: Iterable[int] | None = None,
    lookup_max_memory: float = DEFAULT_LOOKUP_MAX_MEMORY_MB,
    min_seconds: float = 0.5,
) -> list[dict[str, Any]]:
    """Time ``log_likelihood`` of each sensor model on ``grid``.

    Parameters
    ----------
    grid : OccupancyGrid
    rng : numpy.random.Generator
        Draws the poses and the pose the scan is cast from.
    particle_counts : iterable of int
        Particles per call, each scoring :data:`BEAMS` beams.
    threads : iterable of int, optional
        numba thread counts to time; 1 and numba's default when omitted.
    lookup_max_memory : float
        The beam model's lookup table cap, MB.
    min_seconds : float
        Each timing repeats the call for at least this long, s.

    Returns
    -------
    list of dict
        One row per model and particle count: ``model``, ``particles``, ``beams``, ``build_s`` (the model's
        construction: the beam model's lookup table from the disk cache once built, the likelihood field's distance
        transform and table), ``ms_<k>t`` per thread count ``k`` (ms per call) and ``ns_per_beam_<k>t``.
    """
    default_threads = numba.get_num_threads()
    threads = (1, default_threads) if threads is None else tuple(threads)
    config = SensorConfig(num_beams_per_particle=BEAMS, lookup_max_memory=lookup_max_memory)
    counts = tuple(particle_counts)
    poses = {n: grid.sample_free_poses(n, rng) for n in counts}
    angles = np.linspace(-config.scan_field_of_view / 2, config.scan_field_of_view / 2, BEAMS)
    observation = range_method(grid, "exact", max_range=config.max_range).ranges(grid.sample_free_poses(1, rng), angles)
    rows: list[dict[str, Any]] = []
    for name in SENSOR_MODEL_NAMES:
        started = time.perf_counter()
        model = sensor_model_from_config(grid, dataclasses.replace(config, sensor_model=name))
        build_s = time.perf_counter() - started
        for n in counts:
            row: dict[str, Any] = {"model": name, "particles": n, "beams": BEAMS, "build_s": build_s}
            for k in threads:
                with numba_threads(k):
                    seconds = _seconds_per_call(model, poses[n], observation[0], angles, min_seconds)
                row[f"ms_{k}t"] = seconds * 1e3
                row[f"ns_per_beam_{k}t"] = seconds * 1e9 / (n * BEAMS)
            rows.append(row)
    return rows
