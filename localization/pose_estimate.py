"""What the filter answers after each scan: the pose estimate and the figures that describe the particle cloud."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, eq=False)
class PoseEstimate:
    """The filter's belief after one scan, computed once.

    Attributes
    ----------
    stamp_ns : int
        Stamp of the scan it answers, integer nanoseconds.
    mean : ndarray, shape (3,)
        ``[x, y, theta]`` in the map frame, metres and radians: the weighted mean position and circular mean
        heading of the particles (read-only).
    covariance : ndarray, shape (3, 3)
        Weighted covariance of the particles about ``mean`` in x, y, theta (heading residuals wrapped),
        m^2, m^2 and rad^2 (read-only).
    convergence_pct : float
        Percentage of the particle weight within the convergence radius (0.1 m) of ``mean``: the seed report's
        convergence.
    ess : float
        Effective sample size of the weights, ``1 / sum(w^2)``, in ``[1, num_particles]``.
    num_particles : int
    health : float
        How well the scan agrees with the map seen from ``mean``, in ``[0, 1]``: the share of scored beams within
        ``health_tolerance`` of the range expected from the estimate, among those within it or beyond it (through
        a mapped wall) (:class:`~localization.health.ScanHealth`). Near 1 while tracking, low when the pose is
        lost. A scan without returns keeps the previous scan's value; 0 before the first scan with returns
        (nothing confirms the pose).
    lost : bool
        The lost detector's verdict (:class:`~localization.health.LostDetector`: ``health`` with hysteresis).
    """

    stamp_ns: int
    mean: np.ndarray
    covariance: np.ndarray
    convergence_pct: float
    ess: float
    num_particles: int
    health: float
    lost: bool

    def __post_init__(self) -> None:
        for name in ("mean", "covariance"):
            array = np.array(getattr(self, name), dtype=float)
            array.flags.writeable = False
            object.__setattr__(self, name, array)

    @property
    def stamp(self) -> float:
        """``stamp_ns`` in seconds."""
        return self.stamp_ns / 1e9

    def is_finite(self) -> bool:
        """Whether every figure is finite (a filter never publishes one that is not)."""
        figures = [*self.mean.tolist(), *self.covariance.ravel().tolist(), self.convergence_pct, self.ess, self.health]
        return all(map(math.isfinite, figures))
