"""The filter's state as a diagnostic status, without ROS: a level, a one-line message and key/values.

The node publishes it on ``/diagnostics`` (:mod:`localization.ros.diagnostic_messages`), where rqt_robot_monitor
and Foxglove show it. :func:`filter_status` decides the level from plain figures:

======  ======================================================================================================
level   when
======  ======================================================================================================
ERROR   the latest estimate is ``lost`` (:attr:`~localization.pose_estimate.PoseEstimate.lost`)
WARN    no map yet; or no initial pose yet; or initialised but no scan used yet; or no scan used for more
        than ``no_scan_warning_s`` (:data:`NO_SCAN_WARNING_S`, 1 s); or ``health`` below ``health_warning``
        (:data:`HEALTH_WARNING`, 0.6) while not lost
OK      otherwise: tracking
======  ======================================================================================================

The level is the worst of the conditions that hold, and the message lists each of them, worst first.
"""

from __future__ import annotations

import enum
import math
from typing import NamedTuple

import numpy as np

from localization.pipeline import SCAN_GAP_WARNING_S
from localization.pose_estimate import PoseEstimate

HEALTH_WARNING = 0.6
"""Below this ``health`` (share of beams agreeing with the map) a filter that is not lost is WARN."""

NO_SCAN_WARNING_S = SCAN_GAP_WARNING_S
"""Seconds without a scan used after which the status is WARN: the scan gap the pipeline warns about, 1 s."""

NOT_AVAILABLE = "n/a"
"""The value of a key whose figure does not exist yet (no estimate, no scan)."""


class Level(enum.IntEnum):
    """Diagnostic levels, with the values of ``diagnostic_msgs/DiagnosticStatus`` (OK 0, WARN 1, ERROR 2)."""

    OK = 0
    WARN = 1
    ERROR = 2


class FilterStatus(NamedTuple):
    """One diagnostic status of the filter.

    Attributes
    ----------
    level : Level
    message : str
        A human summary: ``tracking (...)``, or each problem, worst first, joined by ``"; "``.
    values : tuple of (str, str)
        Key/value pairs, always the same keys in the same order (units in the keys; :data:`NOT_AVAILABLE` for a
        figure that does not exist yet).
    """

    level: Level
    message: str
    values: tuple[tuple[str, str], ...]


def position_std(covariance: np.ndarray) -> float:
    """The 1-sigma semi-major axis of the position covariance, m.

    Parameters
    ----------
    covariance : ndarray, shape (3, 3)
        Over x, y, theta (m^2, m^2, rad^2).

    Returns
    -------
    float
        Square root of the largest eigenvalue of the x, y block, m (0 for a degenerate cloud).
    """
    largest = float(np.linalg.eigvalsh(np.asarray(covariance, dtype=float)[:2, :2])[-1])
    return math.sqrt(max(largest, 0.0))


def heading_std(covariance: np.ndarray) -> float:
    """The heading standard deviation of a covariance over x, y, theta (m^2, m^2, rad^2), rad."""
    return math.sqrt(max(float(np.asarray(covariance, dtype=float)[2, 2]), 0.0))


def _flag(value: bool) -> str:
    return "true" if value else "false"


def filter_status(
    *,
    has_map: bool,
    initialized: bool,
    estimate: PoseEstimate | None,
    scans_used: int,
    warnings: int,
    seconds_since_scan: float | None,
    health_warning: float = HEALTH_WARNING,
    no_scan_warning_s: float = NO_SCAN_WARNING_S,
) -> FilterStatus:
    """The diagnostic status of a filter (the rules are in the module's docstring).

    Parameters
    ----------
    has_map : bool
        Whether the filter has a map.
    initialized : bool
        Whether the particles have been placed (an initial pose or global localisation).
    estimate : PoseEstimate or None
        The estimate of the latest scan used; None before the first.
    scans_used : int
        Scans that gave an estimate so far.
    warnings : int
        Warnings about the input so far (every one, also those a throttled log leaves out).
    seconds_since_scan : float or None
        Seconds since the latest scan used; None before the first.
    health_warning : float, optional
        Health, in [0, 1], below which a filter that is not lost is WARN.
    no_scan_warning_s : float, optional
        Seconds without a scan used after which the status is WARN.

    Returns
    -------
    FilterStatus
    """
    problems: list[tuple[Level, str]] = []
    if not has_map:
        problems.append((Level.WARN, "no map yet"))
    elif not initialized:
        problems.append((Level.WARN, "not initialised: waiting for /initialpose"))
    elif estimate is None:
        problems.append((Level.WARN, "initialised; no scan used yet"))
    if initialized and seconds_since_scan is not None and seconds_since_scan > no_scan_warning_s:
        problems.append((Level.WARN, f"no scan used for {seconds_since_scan:.1f} s"))
    if estimate is not None:
        agreeing = f"{estimate.health:.0%} of the beams agree with the map"
        if estimate.lost:
            problems.append((Level.ERROR, f"lost: {agreeing}"))
        elif estimate.health < health_warning:
            problems.append((Level.WARN, f"low health: {agreeing} (warning below {health_warning:.0%})"))

    if problems:
        problems.sort(key=lambda problem: -problem[0])
        level, message = problems[0][0], "; ".join(text for _, text in problems)
    else:
        assert estimate is not None  # no problem means an estimate
        level = Level.OK
        message = f"tracking: health {estimate.health:.0%}, convergence {estimate.convergence_pct:.0f} %"
    return FilterStatus(
        level, message, _key_values(has_map, initialized, estimate, scans_used, warnings, seconds_since_scan)
    )


def _key_values(
    has_map: bool,
    initialized: bool,
    estimate: PoseEstimate | None,
    scans_used: int,
    warnings: int,
    seconds_since_scan: float | None,
) -> tuple[tuple[str, str], ...]:
    figures = dict.fromkeys(
        ("health", "lost", "convergence (%)", "ESS", "particles", "position std (m)", "heading std (deg)"),
        NOT_AVAILABLE,
    )
    if estimate is not None:
        figures.update(
            {
                "health": f"{estimate.health:.3f}",
                "lost": _flag(estimate.lost),
                "convergence (%)": f"{estimate.convergence_pct:.1f}",
                "ESS": f"{estimate.ess:.1f}",
                "particles": str(estimate.num_particles),
                "position std (m)": f"{position_std(estimate.covariance):.3f}",
                "heading std (deg)": f"{math.degrees(heading_std(estimate.covariance)):.2f}",
            }
        )
    since = NOT_AVAILABLE if seconds_since_scan is None else f"{seconds_since_scan:.2f}"
    return (
        ("map", _flag(has_map)),
        ("initialised", _flag(initialized)),
        *figures.items(),
        ("scans used", str(scans_used)),
        ("warnings", str(warnings)),
        ("seconds since last scan", since),
    )
