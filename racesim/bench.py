"""Simulator benchmark: simulated seconds per wall second, and lidar scans per second. ``python -m racesim.bench``.

(a) the RSS car: physics at 200 Hz, VESC odometry at 50 Hz, a 1081-beam lidar at 40 Hz;
(b) f1tenth_gym's configuration: a 1080-beam scan every 10 ms (physics still at 200 Hz);
(c) the lidar alone: 1081-beam scans per second from random free poses (one sweep per scan, on one thread).
The car drives straight from the start pose at 1.5 m/s, which keeps it in the Stata hallway.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import platform
import sys
import time

import numpy as np

from localization.map import MapNotFoundError, load_map
from racesim.lidar import LidarConfig
from racesim.simulator import SimConfig, Simulator
from racesim.world import World

CONFIGURATIONS = {
    "rss: physics 200 Hz, odometry 50 Hz, 1081 beams at 40 Hz": SimConfig(),
    "f1tenth_gym: physics 200 Hz, 1080 beams every 10 ms": SimConfig(
        lidar=LidarConfig(num_beams=1080, rate_hz=100.0, sweep_time=0.01)
    ),
}


def realtime_factor(grid, world, config, start_pose, sim_seconds=10.0):
    """Simulated seconds per wall second of ``config``, driving straight at 1.5 m/s (down the Stata hallway)."""
    sim = Simulator(grid, config, seed=0, start_pose=start_pose, world=world)
    sim.command(1.5, 0.0)
    sim.advance(0.5)  # compile and warm up outside the timing
    started = time.perf_counter()
    sim.advance(sim_seconds)
    return sim_seconds / (time.perf_counter() - started)


def scans_per_second(sim, grid, rng, min_seconds=1.0):
    """Lidar scans per second (the simulator's own scan, noise included) from random free poses.

    Without motion skew a scan is one :meth:`SegmentRaycaster.sweep`, a serial kernel, so numba's thread count
    does not change it.
    """
    centres = grid.free_cell_centres()
    picks = centres[rng.integers(0, len(centres), 256)]
    poses = np.column_stack([picks, rng.uniform(-np.pi, np.pi, len(picks))])
    sim.lidar.scan(0.0, poses[0])
    count, started = 0, time.perf_counter()
    while time.perf_counter() - started < min_seconds:
        sim.lidar.scan(0.0, poses[count % len(poses)])
        count += 1
    return count / (time.perf_counter() - started)


def main(argv=None):
    parser = argparse.ArgumentParser(prog="python -m racesim.bench", description=__doc__)
    parser.add_argument("--map", default="stata_basement", help="map name on the search path, or a YAML path")
    parser.add_argument("--seconds", type=float, default=10.0, help="simulated seconds per configuration")
    parser.add_argument("--start", type=float, nargs=3, default=(0.0, 0.0, 0.0), metavar=("X", "Y", "THETA"))
    args = parser.parse_args(argv)
    try:
        grid = load_map(args.map)
    except MapNotFoundError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"map {grid.name}: {grid.width} x {grid.height} cells")
    print(f"machine: {platform.machine()}, {os.cpu_count()} cores, Python {platform.python_version()}")
    started = time.perf_counter()
    world = World(grid)
    print(f"walls: {len(world.segments)} segments traced in {time.perf_counter() - started:.2f} s")
    for name, config in CONFIGURATIONS.items():
        factor = realtime_factor(grid, world, config, args.start, args.seconds)
        print(f"{name}: {factor:.0f}x real time")
        world = World(grid, world.segments)  # a fresh space for the next configuration, same walls
    sim = Simulator(grid, dataclasses.replace(SimConfig()), start_pose=args.start, world=world)
    print(f"lidar alone, 1081 beams: {scans_per_second(sim, grid, np.random.default_rng(0)):.0f} scans/s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
