"""A busy neighbour process for the benchmarks: what a second sweep worker or another node on the car does to them.

``numba``: a second particle filter on the same map, 4000 particles x 100 beams updated in a loop on numba's
default threads (every core), as a second sweep worker or a second localization node would. ``spin``: one plain
Python loop that keeps a core busy. The neighbour is a spawned process; the benchmark starts once it is in its
loop, and it ends with the benchmark (or with its parent, if that is killed).
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
from collections.abc import Iterator
from typing import Any

NEIGHBOURS = ("numba", "spin")
NEIGHBOUR_PARTICLES = 4000
START_TIMEOUT_S = 300.0
"""How long the neighbour may take to reach its loop (a first lookup table build takes about 20 s on Stata)."""


def _parent_gone(parent_pid: int) -> bool:
    return os.getppid() != parent_pid


def _spin(parent_pid: int, started: Any) -> None:
    started.set()
    count = 0
    while True:
        count += 1
        if count % 10_000_000 == 0 and _parent_gone(parent_pid):
            return


def _filter_updates(parent_pid: int, map_name: str, started: Any) -> None:
    import numpy as np

    from localization.map import load_map
    from localization.particle_filter import ParticleFilter
    from localization.raycast import range_method

    grid = load_map(map_name)
    rng = np.random.default_rng(0)
    pf = ParticleFilter(grid, NEIGHBOUR_PARTICLES, rng=rng, kld_sampling=False, recovery="off")
    angles = np.linspace(-2.355, 2.355, 1081)
    pose = grid.sample_free_poses(1, rng)
    ranges = range_method(grid, "exact").ranges(pose, angles)[0]
    cloud = grid.sample_free_poses(NEIGHBOUR_PARTICLES, rng)
    started.set()
    while not _parent_gone(parent_pid):
        pf.set_particles(cloud)
        pf.predict(np.array([0.05, 0.0, 0.01]))
        pf.update(ranges, angles)


def _run(kind: str, parent_pid: int, map_name: str, started: Any) -> None:
    if kind == "spin":
        _spin(parent_pid, started)
    else:
        _filter_updates(parent_pid, map_name, started)


@contextlib.contextmanager
def busy_neighbour(kind: str | None, map_name: str) -> Iterator[None]:
    """Run a neighbour process of ``kind`` (one of :data:`NEIGHBOURS`, or None for none) while the block runs.

    Parameters
    ----------
    kind : str or None
    map_name : str
        The map the ``numba`` neighbour's filter runs on (a name on the map search path or a YAML path).

    Raises
    ------
    ValueError
        For a ``kind`` that is not one of :data:`NEIGHBOURS`.
    """
    if kind is None:
        yield
        return
    if kind not in NEIGHBOURS:
        raise ValueError(f"busy neighbour: expected one of {list(NEIGHBOURS)}, got {kind!r}")
    spawn = multiprocessing.get_context("spawn")
    started = spawn.Event()
    process = spawn.Process(target=_run, args=(kind, os.getpid(), map_name, started), daemon=True, name=f"busy-{kind}")
    process.start()
    if not started.wait(START_TIMEOUT_S):
        process.terminate()
        raise RuntimeError(f"the busy {kind} neighbour did not start within {START_TIMEOUT_S:g} s")
    try:
        yield
    finally:
        process.terminate()
        process.join(timeout=10)
