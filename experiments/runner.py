"""The closed loop: racesim drives the car, the MCL stack localises it, the record keeps both sides.

:func:`run_episode` steps a :class:`~experiments.drive.ScenarioDrive` (simulator, driver and disturbances) at its
physics rate and feeds what the car's sensors emit to a :class:`~localization.pipeline.Localizer`, the same
pipeline the ROS node runs on the car: each VESC odometry message to :meth:`~Localizer.on_odometry`, each lidar
scan (as the disturbances leave it) to :meth:`~Localizer.on_scan`, and the scenario's initial estimate and its
``reinitialize`` disturbances to :meth:`~Localizer.on_initial_pose`. Each scan's
:class:`~localization.pose_estimate.PoseEstimate` becomes one row of the time series, next to the ground truth at
that instant.

A run is pure: the seed is split with ``SeedSequence(seed).spawn`` into the simulator's seed (lidar and odometry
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
from localization.pipeline import Localizer
from localization.scan_geometry import ScanAngleCache
from racesim.messages import Collision, LaserScan, Odometry

LIDAR_OFFSET_TOLERANCE_M = 1e-9
"""A filter lidar offset farther than this from the simulated car's mount is a deliberate mismatch: warned about."""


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
    warnings : list of dict
        ``{"t", "source", "message"}`` per warning of the pipeline or the run (``t`` in s, None when unknown).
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


def warning_entry(warning):
    """A :class:`~localization.pipeline.PipelineWarning` as an ``events.json`` entry ``{"t", "source", "message"}``."""
    t = None if warning.stamp_ns is None else warning.stamp_ns / 1e9
    return {"t": t, "source": warning.source, "message": warning.message}


class EpisodeListener:
    """What :func:`run_episode` tells a listener (to record a bag, say); subclass and override what you need."""

    def initialized(self, stamp, pose, covariance):
        """The filter was (re)initialised at ``stamp`` around ``pose`` ``(3,)`` with ``covariance`` ``(3, 3)``, or
        globally (``pose`` None)."""

    def odometry(self, message):
        """A VESC odometry message (racesim.messages.Odometry) went to the filter."""

    def scan(self, message, estimate, truth):
        """A scan (after the disturbances) went to the filter; its ``estimate``
        (:class:`~localization.pose_estimate.PoseEstimate`) and the ground truth (racesim.messages.GroundTruth)."""


def nanoseconds(stamp):
    """Seconds to integer nanoseconds (the simulator's stamps are whole nanoseconds already)."""
    return round(float(stamp) * 1e9)


def lidar_offset_warnings(scenario):
    """The run's warning about a filter lidar offset that differs from the simulated car's mount, if any."""
    filter_offset, mount = scenario.filter.sensor.lidar_offset_x, scenario.sim.lidar.offset_x
    if abs(filter_offset - mount) <= LIDAR_OFFSET_TOLERANCE_M:
        return []
    message = (
        f"the filter's lidar_offset_x is {filter_offset} m but the car's lidar is mounted {mount} m ahead of "
        "base_link: the filter's beams start from the wrong place"
    )
    return [{"t": 0.0, "source": "scenario", "message": message}]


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
    sim_seed, filter_seed = seed_streams(seed)
    warnings = lidar_offset_warnings(scenario)
    localizer = None

    def reinitialize(pose, std):
        covariance = np.diag(np.asarray(std, dtype=float) ** 2)
        localizer.on_initial_pose(pose, covariance, nanoseconds(drive.sim.time))
        listener.initialized(drive.sim.time, pose, covariance)

    def warn(time_s, message):
        warnings.append({"t": time_s, "source": "disturbances", "message": message})

    drive = ScenarioDrive(
        scenario, sim_seed, estimate=lambda: localizer.filter.estimate(), reinitialize=reinitialize, warn=warn
    )
    sim = drive.sim
    localizer = Localizer(drive.grid, scenario.filter, np.random.default_rng(filter_seed))
    start = np.array(scenario.start_pose)
    initial = scenario.initial_estimate
    if initial.mode == "global":
        localizer.initialize_global()
        listener.initialized(0.0, None, None)
    else:
        guess = start + np.array(initial.offset)
        guess[2] = wrap_angle(guess[2])
        reinitialize(guess, np.array(initial.std))
    odometry_pose = start.copy()
    angle_cache = ScanAngleCache()
    rows, snapshot_times, snapshots, collisions = [], [], [], []
    snapshot_hz = scenario.recording.particle_snapshot_hz
    next_snapshot = 0.0
    per_second = round(1.0 / sim.dt)
    started = time.perf_counter()
    for step in range(drive.steps):
        for event in drive.step():
            if isinstance(event, Odometry):
                odometry_pose = compose(start, event.pose)
                localizer.on_odometry(nanoseconds(event.stamp), event.vx, event.vy, event.omega)
                listener.odometry(event)
            elif isinstance(event, LaserScan):
                angles = angle_cache.angles(event.angle_min, event.angle_increment, event.ranges.size)
                estimate = localizer.on_scan(nanoseconds(event.stamp), event.ranges, angles)
                if estimate is None:
                    continue
                truth = sim.ground_truth()
                rows.append(timeseries_row(event.stamp, truth.pose, estimate, odometry_pose, truth.velocity[0]))
                listener.scan(event, estimate, truth)
                if snapshot_hz and event.stamp + EPSILON_S >= next_snapshot:
                    snapshot_times.append(event.stamp)
                    particles = localizer.filter.particles
                    snapshots.append(decimate_particles(particles, scenario.recording.particle_snapshot_count))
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
        particles=snapshot_array(snapshots, scenario.recording.particle_snapshot_count),
        disturbances=[
            {"kind": d.kind, "start_s": d.start, "end_s": min(d.end, scenario.duration)} for d in scenario.disturbances
        ],
        collisions=collisions,
        warnings=warnings + [warning_entry(w) for w in localizer.warnings],
        sim_s=sim.time,
        wall_s=wall,
    )


def snapshot_array(snapshots, count):
    """The snapshots, a list of ``(count, 3)`` arrays, as one ``(K, count, 3)`` float32 array (``K`` may be 0)."""
    return np.array(snapshots, dtype=np.float32).reshape(len(snapshots), count, 3)


def decimate_particles(particles, count):
    """``count`` particles evenly spaced through the array ``(N, 3)`` (float32), some repeated when ``N < count``, so
    that the snapshots of a filter whose particle count changes (KLD sampling) keep one shape."""
    return particles[np.linspace(0, len(particles) - 1, count).astype(int)].astype(np.float32)
