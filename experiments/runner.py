"""The closed loop: racesim drives the car, the MCL stack localises it, the record keeps both sides.

:func:`run_episode` steps a :class:`~experiments.drive.ScenarioDrive` (simulator, driver and disturbances) at its
physics rate. Each VESC odometry message goes through a :class:`~localization.odometry.TwistIntegrator` into
:meth:`ParticleFilter.predict`; each lidar scan (as the disturbances leave it) goes into
:meth:`ParticleFilter.update`, and one row of the time series is logged with the ground truth at that instant.

A run is pure: the seed is split with ``SeedSequence(seed).spawn`` into the simulator's stream (lidar and odometry
noise) and the filter's, so the same scenario and seed give the same record, bit for bit.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from experiments.drive import EPSILON_S, ScenarioDrive, seed_streams
from experiments.metrics import episode_metrics
from experiments.timeseries import TIMESERIES_COLUMNS, timeseries_row
from localization.geometry import compose, wrap_angle
from localization.odometry import TwistIntegrator
from localization.particle_filter import ParticleFilter
from racesim.messages import Collision, LaserScan, Odometry


@dataclass
class EpisodeRecord:
    """Everything a run produced.

    Attributes
    ----------
    scenario : experiments.scenario.Scenario
    seed : int
    timeseries : dict of str to ndarray, shape (T,)
        The columns of :data:`TIMESERIES_COLUMNS`.
    particle_times : ndarray, shape (K,)
        s.
    particles : ndarray, shape (K, M, 3)
        Particle snapshots (float32, map frame), at most ``recording.particle_snapshot_count`` each.
    disturbances : list of dict
        ``{"kind", "start_s", "end_s"}`` per disturbance.
    collisions : list of dict
        ``{"t", "x", "y", "other", "speed_mps"}`` per contact.
    warnings : list of str
        What the odometry stream warned about.
    sim_s, wall_s : float
        Simulated time and the wall time of the closed loop alone, s.
    """

    scenario: object
    seed: int
    timeseries: dict
    particle_times: np.ndarray
    particles: np.ndarray
    disturbances: list
    collisions: list
    warnings: list
    sim_s: float
    wall_s: float

    def metrics(self):
        """The run's ``metrics.json`` dictionary (:func:`experiments.metrics.episode_metrics`)."""
        return episode_metrics(self.timeseries, self.disturbances, self.collisions, self.sim_s, self.wall_s)


class EpisodeListener:
    """What :func:`run_episode` tells a listener (to record a bag, say); subclass and override what you need."""

    def initialized(self, stamp, pose, std):
        """The filter was (re)initialised at ``stamp`` around ``pose`` ``(3,)`` with ``std`` ``(3,)``, or globally
        (``pose`` None)."""

    def odometry(self, message):
        """A VESC odometry message (racesim.messages.Odometry) went to the filter."""

    def scan(self, message, estimate, covariance, truth):
        """A scan (after the disturbances) went to the filter; the filter's ``estimate`` ``(3,)`` and
        ``covariance`` ``(3, 3)`` after it, and the ground truth (racesim.messages.GroundTruth)."""


def run_episode(scenario, seed=None, progress=None, listener=None):
    """Run a scenario in closed loop.

    Parameters
    ----------
    scenario : experiments.scenario.Scenario
    seed : int, optional
        The run's seed; the scenario's own ``seed`` when omitted.
    progress : callable, optional
        Called with the simulated time (s) about once per simulated second.
    listener : EpisodeListener, optional
        Told of every odometry message and scan the filter is given.

    Returns
    -------
    EpisodeRecord
    """
    seed = scenario.seed if seed is None else int(seed)
    listener = listener or EpisodeListener()
    sim_seed, filter_rng = seed_streams(seed)
    pf = None

    def reinitialize(pose, std):
        pf.initialize(pose, std=std)
        listener.initialized(drive.sim.time, pose, std)

    drive = ScenarioDrive(scenario, sim_seed, estimate=lambda: pf.estimate(), reinitialize=reinitialize)
    sim = drive.sim
    pf = ParticleFilter(drive.grid, rng=filter_rng, config=scenario.filter)
    start = np.array(scenario.start_pose)
    initial = scenario.initial_estimate
    if initial.mode == "global":
        pf.initialize_global()
        listener.initialized(0.0, None, None)
    else:
        guess = start + np.array(initial.offset)
        guess[2] = wrap_angle(guess[2])
        reinitialize(guess, np.array(initial.std))
    twists = TwistIntegrator()
    odometry_pose = start.copy()
    rows, snapshot_times, snapshots, collisions, warnings = [], [], [], [], []
    snapshot_hz = scenario.recording.particle_snapshot_hz
    next_snapshot = 0.0
    angles = None
    per_second = round(1.0 / sim.dt)
    started = time.perf_counter()
    for step in range(drive.steps):
        for event in drive.step():
            if isinstance(event, Odometry):
                odometry_pose = compose(start, event.pose)
                result = twists.step(event.stamp, event.vx, event.vy, event.omega)
                if result.warning is not None:
                    warnings.append(f"t={event.stamp:.3f}: {result.warning}")
                if result.odometry is not None:
                    pf.predict(result.odometry)
                listener.odometry(event)
            elif isinstance(event, LaserScan):
                if angles is None:
                    angles = event.angles
                estimate = pf.update(event.ranges, angles)
                row = _row(event.stamp, sim, pf, estimate, odometry_pose)
                rows.append(row.values)
                listener.scan(event, estimate, row.covariance, row.truth)
                if snapshot_hz and event.stamp + EPSILON_S >= next_snapshot:
                    snapshot_times.append(event.stamp)
                    snapshots.append(decimate_particles(pf.particles, scenario.recording.particle_snapshot_count))
                    next_snapshot += 1.0 / snapshot_hz
            elif isinstance(event, Collision):
                collisions.append(
                    {
                        "t": event.stamp,
                        "x": event.position[0],
                        "y": event.position[1],
                        "other": event.other,
                        "speed_mps": event.speed,
                    }
                )
        if progress is not None and step % per_second == 0:
            progress(sim.time)
    wall = time.perf_counter() - started
    drive.close()
    table = np.array(rows, dtype=float).reshape(-1, len(TIMESERIES_COLUMNS))
    return EpisodeRecord(
        scenario=scenario,
        seed=seed,
        timeseries={name: table[:, i] for i, name in enumerate(TIMESERIES_COLUMNS)},
        particle_times=np.array(snapshot_times, dtype=float),
        particles=np.array(snapshots, dtype=np.float32).reshape(len(snapshots), -1, 3),
        disturbances=[
            {"kind": d.kind, "start_s": d.start, "end_s": min(d.end, scenario.duration)} for d in scenario.disturbances
        ],
        collisions=collisions,
        warnings=warnings,
        sim_s=sim.time,
        wall_s=wall,
    )


@dataclass(frozen=True)
class _Row:
    values: tuple
    covariance: np.ndarray
    truth: object


def _row(stamp, sim, pf, estimate, odometry_pose):
    """One time-series row after the scan at ``stamp``, with the covariance and ground truth it was made of."""
    truth = sim.ground_truth()
    covariance = pf.covariance()
    values = timeseries_row(stamp, truth.pose, estimate, odometry_pose, pf, covariance, truth.velocity[0])
    return _Row(values, covariance, truth)


def decimate_particles(particles, count):
    """At most ``count`` particles, evenly spaced through the array (float32)."""
    if len(particles) > count:
        particles = particles[np.linspace(0, len(particles) - 1, count).astype(int)]
    return particles.astype(np.float32)
