"""The raw odometry of a SLAM-corrected CARMEN log, rebuilt from its ODOM lines, stamped on a monotonic clock.

In a corrected log (the Radish ``*-corrected`` logs) each laser line carries the SLAM-corrected pose, and the
odometry is re-based onto it after every scan. The Intel lab log around its second scan (line numbers on the left)::

    186  ODOM 0.60258 -0.034798 -0.920053 0 0 0 35.1051 pippo 35.1051
    187  FLASER 180 <180 ranges> 0.68231 -0.100086 -0.938803 0.68231 -0.100086 -0.938803 35.1051 pippo 35.1051
    188  ODOM 0.68231 -0.100086 -0.938803 0 0 0 0 pippo 0
    189  NEFF 14.8386
    190  ODOM 0.681134 -0.098184 -0.987967 0 0 0 35.0084 pippo 35.0084

Line 188 repeats the scan's corrected robot pose: the reset. The odometry before it ends 0.10 m from the corrected
pose (the drift the SLAM removed), while line 190 is 0.002 m from line 188, a step like any other (steps between
ODOM lines: median 0.055 m, first steps after a reset: median 0.015 m). So the odometry after a reset continues from
the corrected pose, and the raw motion is the chain of the relative motions between consecutive ODOM lines, with
the step into the reset line left out:

- the raw odometry pose starts at the first ODOM line's pose (the log's odometry frame, ``odom``);
- each ODOM line moves it by ``relative(previous ODOM pose, this pose)``, composed in the body frame;
- the ODOM line that directly follows a laser line (other lines, such as ``NEFF``, in between) and repeats that
  line's robot pose exactly is the reset: it moves nothing and only becomes the "previous ODOM pose". Its stamp is
  not used: it is 0, or in the last 69 resets of the Intel log (from line 15093) an uninitialised value
  (``1.08499e-42``, ``4.39``).
  Every one of the 910 Intel and 440 ACES scans is followed by such a line.

A scan's stamp is its last ODOM line's stamp in both logs (1,350 of 1,350), so a scan takes the time of that
odometry message; a scan stamped otherwise gets a time of its own, with an odometry message holding the pose there.
The stamps then go through :func:`experiments.carmen.clock.monotonic_clock`. Odometry intervals longer than
``max_interval_s`` are cut into equal pieces on the same constant-twist arc (pieces of an arc compose back to the
arc), so that a filter that integrates each message over at most 0.5 s (``TwistIntegrator``'s gap guard) still gets
all of the motion. Each message's twist is the one whose arc over the interval since the previous message is the
interval's displacement (:func:`localization.geometry.twist_from_displacement`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from experiments.carmen.clock import NANOSECONDS, MonotonicClock, monotonic_clock
from experiments.carmen.log import LaserMessage, Odometry
from localization.geometry import compose, integrate_twist, relative, twist_from_displacement

MAX_ODOMETRY_INTERVAL_S = 0.25
"""Longest interval between two odometry messages written: half the filter's 0.5 s gap guard."""


@dataclass(frozen=True, eq=False)
class RawOdometry:
    """Odometry messages and scan times of a log, on one strictly increasing clock.

    Attributes
    ----------
    stamps_ns : ndarray of int64, shape (K,)
        Odometry message times, nanoseconds, strictly increasing.
    poses : ndarray, shape (K, 3)
        Raw odometry poses in the ``odom`` frame, m and rad.
    twists : ndarray, shape (K, 3)
        Body-frame twist ``[vx, vy, omega]`` (m/s, rad/s) over the interval ending at each message; zero for the first.
    scans : list of LaserMessage
        The front laser's scans, in file order.
    scan_stamps_ns : ndarray of int64, shape (S,)
        Their times, each equal to an odometry message's time, strictly increasing.
    odometry_lines : int
        ODOM lines that moved the odometry (all but the resets).
    resets : int
        ODOM lines recognised as the re-basing onto a scan's corrected pose.
    clock : MonotonicClock
        The clock over the log's stamps (one per odometry line, one per scan with a time of its own).
    clock_lines : ndarray of int64
        The line of each of those stamps, for messages.
    """

    stamps_ns: np.ndarray
    poses: np.ndarray
    twists: np.ndarray
    scans: list[LaserMessage]
    scan_stamps_ns: np.ndarray
    odometry_lines: int
    resets: int
    clock: MonotonicClock
    clock_lines: np.ndarray


def rebuild_odometry(records, max_interval_s=MAX_ODOMETRY_INTERVAL_S):
    """Rebuild the raw odometry and the scan times of a log (the rules in the module docstring).

    Parameters
    ----------
    records : iterable of records
        The log's records in file order: its ODOM lines and laser lines (any laser's line may be followed by a
        reset; the front laser's are the scans). Other records are ignored.
    max_interval_s : float
        Longest interval between two odometry messages, seconds.

    Returns
    -------
    RawOdometry

    Raises
    ------
    ValueError
        If there are no ODOM lines.
    """
    samples = []  # (stamp, line, raw pose): one odometry sample per ODOM line and per scan with its own time
    scan_samples = []  # the sample index of each scan
    scans = []
    raw = previous = origin = None
    laser_pose = None  # robot pose of the last laser line, until the next ODOM line
    attachable = False  # whether the last sample is an ODOM line with no scan after it yet
    resets = moved = 0
    for record in records:
        if isinstance(record, Odometry):
            if raw is None:
                raw = origin = record.pose
            if laser_pose is not None and np.array_equal(record.pose, laser_pose):
                previous, laser_pose = record.pose, None
                resets += 1
                continue
            laser_pose = None
            raw = compose(raw, relative(record.pose if previous is None else previous, record.pose))
            previous = record.pose
            samples.append((record.stamp, record.line, raw))
            attachable = True
            moved += 1
        elif isinstance(record, LaserMessage):
            laser_pose = record.robot_pose
            if not record.front:
                continue
            scans.append(record)
            if attachable and record.stamp == samples[-1][0]:
                attachable = False
            else:
                samples.append((record.stamp, record.line, raw))
            scan_samples.append(len(samples) - 1)
    if raw is None:
        raise ValueError("no ODOM lines: the log has no odometry to rebuild")
    # Scans before the first ODOM line hold the odometry's first pose.
    samples = [(stamp, line, origin if pose is None else pose) for stamp, line, pose in samples]
    clock = monotonic_clock([stamp for stamp, _, _ in samples])
    poses = np.array([pose for _, _, pose in samples])
    stamps_ns, poses, index = _subdivide(clock.times_ns, poses, max_interval_s)
    twists = np.zeros_like(poses)
    if len(poses) > 1:
        step = relative(poses[:-1], poses[1:])
        twists[1:] = twist_from_displacement(*step.T, np.diff(stamps_ns) / NANOSECONDS)
    return RawOdometry(
        stamps_ns=stamps_ns,
        poses=poses,
        twists=twists,
        scans=scans,
        scan_stamps_ns=stamps_ns[index[np.array(scan_samples, dtype=np.int64)]],
        odometry_lines=moved,
        resets=resets,
        clock=clock,
        clock_lines=np.array([line for _, line, _ in samples], dtype=np.int64),
    )


def _subdivide(times_ns, poses, max_interval_s):
    """Cut intervals longer than ``max_interval_s`` into equal pieces on the arc of their constant twist.

    Returns the new times ``(K,)`` and poses ``(K, 3)``, and where each input sample went, ``(N,)``.
    """
    limit_ns = max_interval_s * NANOSECONDS
    pieces = np.ones(len(times_ns), dtype=np.int64)
    pieces[1:] = np.maximum(1, np.ceil(np.diff(times_ns) / limit_ns)).astype(np.int64)
    index = np.cumsum(pieces) - 1
    new_times = np.empty(index[-1] + 1, dtype=np.int64)
    new_poses = np.empty((index[-1] + 1, 3))
    new_times[index], new_poses[index] = times_ns, poses
    for k in np.flatnonzero(pieces > 1):
        dt_ns = int(times_ns[k] - times_ns[k - 1])
        dt = dt_ns / NANOSECONDS
        twist = twist_from_displacement(*relative(poses[k - 1], poses[k]), dt)
        for j in range(1, int(pieces[k])):
            elapsed_ns = math.floor(j * dt_ns / pieces[k])
            new_times[index[k - 1] + j] = times_ns[k - 1] + elapsed_ns
            new_poses[index[k - 1] + j] = compose(poses[k - 1], integrate_twist(*twist, elapsed_ns / NANOSECONDS))
    return new_times, new_poses, index
