"""The simulated side of a scenario: the simulator, the driver and the disturbances, stepped together.

:class:`ScenarioDrive` knows nothing of the filter. Its owner, the closed-loop runner or the ROS bridge, reads the
sensor messages from :meth:`ScenarioDrive.step` and gives back the pose estimate the driver may steer on
(``estimate``) and what a ``reinitialize`` disturbance should do (``reinitialize``).
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np

from experiments.drivers import build_driver
from localization.map import OccupancyGrid
from racesim.messages import LaserScan
from racesim.simulator import Simulator
from racesim.world import World, wall_segments

EPSILON_S = 1e-9
"""Slack on event times, so that a disturbance at 1.0 s starts on the step whose clock reads 0.9999999999."""


@functools.lru_cache(maxsize=4)
def load_world_map(map_path):
    """The grid and the traced wall segments of a map file, cached per process (a sweep's runs share them)."""
    grid = OccupancyGrid.from_yaml(map_path)
    return grid, wall_segments(grid)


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

    Attributes
    ----------
    sim : racesim.simulator.Simulator
    grid : OccupancyGrid
    active : list
        The disturbances under way.
    """

    def __init__(self, scenario, sim_seed, estimate=None, reinitialize=None):
        self.scenario = scenario
        self.grid, segments = load_world_map(str(scenario.map_path))
        world = World(self.grid, segments)
        self.sim = Simulator(self.grid, scenario.sim, seed=sim_seed, start_pose=scenario.start_pose, world=world)
        self.driver = build_driver(scenario.driver.settings, scenario.sim.car)
        steer_on_estimate = scenario.driver.steer_on == "estimate"
        if steer_on_estimate and estimate is None:
            raise ValueError("the driver steers on the estimate: pass estimate=")
        self._estimate = estimate if steer_on_estimate else None
        self._reinitialize = reinitialize
        self._pending = list(scenario.disturbances)
        self.active = []
        self._control_every = max(1, round(1.0 / (scenario.driver.control_hz * self.sim.dt)))
        self._steps = 0
        self.last_scan = None

    @property
    def steps(self):
        """Physics steps in the scenario's duration."""
        return round(self.scenario.duration / self.sim.dt)

    def truth(self):
        """The true base_link pose now, ``(3,)``."""
        return self.sim.ground_truth().pose

    def reinitialize(self, pose, std):
        """Called by a ``reinitialize`` disturbance; passed on to the owner's callback."""
        if self._reinitialize is not None:
            self._reinitialize(np.asarray(pose, dtype=float), np.asarray(std, dtype=float))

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
