"""The covariance the node publishes with a lost estimate: wide enough that no consumer mistakes it for a fix.

While the lost detector says ``lost`` (:attr:`~localization.pose_estimate.PoseEstimate.lost`), the particle cloud
may still be tight around a wrong pose, so its own covariance would tell nav2, a planner or a fusing EKF that the
pose is good. :func:`published_covariance` raises the variances to at least

- :data:`LOST_POSITION_STD_M` squared in x and in y: 10 m, the lidar's reach (a 1 sigma of a whole scan's
  worth of room), 100 m^2;
- :data:`LOST_HEADING_STD_RAD` squared in the heading: pi / sqrt(3) rad, the standard deviation of a heading
  uniform over the circle, pi^2 / 3 = 3.29 rad^2;

and leaves the covariance as it is otherwise.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

LOST_POSITION_STD_M = 10.0
"""Least standard deviation in x and in y published while lost, m."""

LOST_HEADING_STD_RAD = math.pi / math.sqrt(3.0)
"""Least heading standard deviation published while lost, rad: that of a heading uniform over the circle."""

LOST_VARIANCES = np.array([LOST_POSITION_STD_M**2, LOST_POSITION_STD_M**2, LOST_HEADING_STD_RAD**2])
"""The least variances in x, y, theta while lost: m^2, m^2, rad^2."""
LOST_VARIANCES.flags.writeable = False


def published_covariance(covariance: npt.ArrayLike, lost: bool) -> np.ndarray:
    """The covariance to publish with an estimate: the filter's, inflated while lost.

    Parameters
    ----------
    covariance : array_like, shape (3, 3)
        The filter's covariance over x, y, theta: m^2, m^2, rad^2.
    lost : bool
        The lost detector's verdict.

    Returns
    -------
    ndarray, shape (3, 3)
        ``covariance`` itself (as float64) when not lost; else ``covariance`` plus the diagonal that lifts each
        variance to at least :data:`LOST_VARIANCES`. A larger variance and the cross terms are kept, so the
        result stays symmetric positive semi-definite.

    Raises
    ------
    ValueError
        If ``covariance`` is not 3 x 3.
    """
    covariance = np.asarray(covariance, dtype=float)
    if covariance.shape != (3, 3):
        raise ValueError(f"expected a 3 x 3 covariance over x, y, theta, got shape {covariance.shape}")
    if not lost:
        return covariance
    return covariance + np.diag(np.maximum(LOST_VARIANCES - np.diag(covariance), 0.0))
