"""The simulated side of a scenario: the simulator, the driver and the disturbances, stepped together.

:class:`ScenarioDrive` knows nothing of the filter. Its owner, the closed-loop runner or the ROS bridge, reads the
sensor messages from :meth:`ScenarioDrive.step` and gives back the pose estimate the driver may steer on
(``estimate``) and what a ``reinitialize`` disturbance should do (``reinitialize``).
"""

from __future__ import annotations

import dataclasses
import functools
import warnings

import numpy as np

from experiments.drivers import build_driver
from localization.map import OccupancyGrid
from racesim.messages import LaserScan
from racesim.simulator import Simulator
from racesim.world import World, wall_segments
from racesim.world_edits import apply_edits

EPSILON_S = 1e-9
"""Slack on event times, so that a disturbance at 1.0 s starts on the step whose clock reads 0.9999999999."""


def load_world_map(map_path, edits=()):
    """The grid of a map file with ``edits`` applied and its traced wall segments, cached per process (a sweep's
    runs share them).

    Parameters
    ----------
    map_path : str or Path
        The map's YAML file.
    edits : sequence
        :mod:`racesim.world_edits` edits, applied in order (none: the map as it is).

    Returns
    -------
    tuple of (OccupancyGrid, ndarray of shape (M, 4))
    """
    return _load_world_map(str(map_path), tuple(edits))


@functools.lru_cache(maxsize=4)
def _load_world_map(map_path, edits):
    grid = apply_edits(_load_world_map(map_path, ())[0], edits) if edits else OccupancyGrid.from_yaml(map_path)
    return grid, wall_segments(grid)


def physics_steps(duration, physics_hz):
    """The physics steps a run of ``duration`` s takes at ``physics_hz``; the ``k``-th (from 0) begins at ``k /
    physics_hz`` s, and a disturbance begins on the first step that begins at or after its start."""
    return round(duration * physics_hz)


def disturbance_generator(sim_seed):
    """The disturbances' generator (a crowd's people): ``SeedSequence(sim_seed).spawn(3)[2]``, a stream independent
    of the simulator's own two (lidar and odometry noise, the first two children of the same seed)."""
    return np.random.default_rng(np.random.SeedSequence(sim_seed).spawn(3)[2])


def seed_streams(seed):
    """``(simulator seed, filter seed)``, two independent ints from one run seed, by ``SeedSequence.spawn``.

    The filter's generator is ``numpy.random.default_rng(filter_seed)``, as the ROS node's ``seed`` parameter
    builds it, so that the node given ``seed = filter_seed`` draws what the run's filter drew.
    """
    return tuple(int(stream.generate_state(1)[0]) for stream in np.random.SeedSequence(seed).spawn(2))


class ScenarioDrive:
    """A scenario's simulator, driver and disturbances.

    Parameters
    ----------
    scenario : experiments.scenario.Scenario
    sim_seed : int
        Seed of the simulator's noise streams (the first of :func:`seed_streams`).
    estimate : callable, optional
        ``estimate() -> (3,)`` pose; needed when the driver steers on the estimate.
    reinitialize : callable, optional
        ``reinitialize(pose, std)``, what a ``reinitialize`` disturbance does (the runner reinitialises its filter,
        the bridge publishes /initialpose).
    warn : callable, optional
        ``warn(time, message)``: a disturbance could not do all it was asked (time in s); the runner keeps it in
        ``events.json``, the bridge logs it. Without it, a :class:`RuntimeWarning`.

    Attributes
    ----------
    sim : racesim.simulator.Simulator
    grid : OccupancyGrid
        The filter's map (the scenario's ``map``).
    world_grid : OccupancyGrid
        The world's: the ``[world]`` map with its edits, whose walls the car hits and the lidar sees (``grid``
        itself when the world is the filter's map).
    rng : numpy.random.Generator
        The disturbances' random draws (:func:`disturbance_generator`).
    active : list
        The disturbances under way.
    """

    def __init__(self, scenario, sim_seed, estimate=None, reinitialize=None, warn=None):
        self.scenario = scenario
        self.grid = load_world_map(scenario.map_path)[0]
        self.world_grid, segments = load_world_map(scenario.world.map_path, scenario.world.edits)
        world = World(self.world_grid, segments)
        self.sim = Simulator(self.world_grid, scenario.sim, seed=sim_seed, start_pose=scenario.start_pose, world=world)
        self.rng = disturbance_generator(sim_seed)
        self.driver = build_driver(scenario.driver.settings, scenario.sim.car)
        steer_on_estimate = scenario.driver.steer_on == "estimate"
        if steer_on_estimate and estimate is None:
            raise ValueError("the driver steers on the estimate: pass estimate=")
        self._estimate = estimate if steer_on_estimate else None
        self._reinitialize = reinitialize
        self._warn = warn
        self._pending = list(scenario.disturbances)
        self.active = []
        self._control_every = scenario.sim.physics_steps_per_control(scenario.driver.control_hz)
        self._steps = 0
        self.last_scan = None

    @property
    def steps(self):
        """Physics steps in the scenario's duration."""
        return physics_steps(self.scenario.duration, self.scenario.sim.physics_hz)

    def truth(self):
        """The true base_link pose now, ``(3,)``."""
        return self.sim.ground_truth().pose

    def reinitialize(self, pose, std):
        """Called by a ``reinitialize`` disturbance; passed on to the owner's callback."""
        if self._reinitialize is not None:
            self._reinitialize(np.asarray(pose, dtype=float), np.asarray(std, dtype=float))

    def warn(self, message):
        """Called by a disturbance that could not do all it was asked; passed on to the owner's callback."""
        if self._warn is None:
            warnings.warn(f"t={self.sim.time:.3f} s: {message}", RuntimeWarning, stacklevel=2)
        else:
            self._warn(self.sim.time, message)

    def step(self):
        """One physics step: disturbances begin and end, the driver is asked (at its rate), the world moves.

        Returns
        -------
        list
            The step's Odometry, LaserScan and Collision events in time order; a scan's ranges are what the lidar
            delivers under the active disturbances.
        """
        sim = self.sim
        now = sim.time
        while self._pending and self._pending[0].start <= now + EPSILON_S:
            item = self._pending.pop(0)
            item.begin(self)
            self.active.append(item)
        for item in [a for a in self.active if a.end <= now + EPSILON_S]:
            item.finish(self)
            self.active.remove(item)
        for item in self.active:
            item.update(self, now)
        if self._steps % self._control_every == 0:
            pose = self.truth() if self._estimate is None else self._estimate()
            speed, steering = self.driver.command(now, pose, self.last_scan)
            for item in self.active:
                speed, steering = item.command(now, speed, steering)
            sim.command(speed, steering)
        self._steps += 1
        events = sim.step()
        for i, event in enumerate(events):
            if isinstance(event, LaserScan):
                if self.active:
                    ranges = event.ranges
                    angles = event.angles
                    for item in self.active:
                        ranges = item.scan(ranges, angles)
                    event = events[i] = dataclasses.replace(event, ranges=ranges)
                self.last_scan = event
        return events

    def close(self):
        """End the disturbances still under way and take the car out of the world."""
        for item in self.active:
            item.finish(self)
        self.active = []
        self.sim.close()
