"""The columns of a run's time series: one row per lidar scan, the same for simulated runs and bag replays."""

import math

from localization.geometry import wrap_angle

TIMESERIES_COLUMNS = (
    "t",
    "true_x",
    "true_y",
    "true_theta",
    "est_x",
    "est_y",
    "est_theta",
    "odom_x",
    "odom_y",
    "odom_theta",
    "error_xy_m",
    "error_theta_deg",
    "convergence_pct",
    "ess",
    "cov_xx",
    "cov_xy",
    "cov_yy",
    "cov_tt",
    "true_speed_mps",
    "health",
    "lost_detected",
    "num_particles",
)
"""One row per lidar scan: time (s); true, estimated and dead-reckoned poses (m, rad, map frame); position error
(m) and heading error (deg) of the estimate; the percentage of particles within the convergence radius of their
mean; the effective sample size; the filter's covariance (m^2, rad^2); the car's true forward speed (m/s); the
filter's health score in [0, 1], its lost detector's verdict (1 lost, 0 not) and its particle count."""


def timeseries_row(stamp, truth, estimate, odometry_pose, true_speed):
    """One row of :data:`TIMESERIES_COLUMNS` after a scan.

    Parameters
    ----------
    stamp : float
        The scan's stamp, s.
    truth, odometry_pose : array_like, shape (3,)
        Map-frame poses; a truth of NaN (no reference) gives NaN errors.
    estimate : localization.pose_estimate.PoseEstimate
        The filter's answer to the scan.
    true_speed : float
        m/s (NaN when unknown).
    """
    mean, covariance = estimate.mean, estimate.covariance
    error_xy = math.hypot(mean[0] - truth[0], mean[1] - truth[1])
    error_theta = math.degrees(abs(wrap_angle(float(mean[2] - truth[2])))) if math.isfinite(truth[2]) else math.nan
    return (
        stamp,
        *truth,
        *mean,
        *odometry_pose,
        error_xy,
        error_theta,
        estimate.convergence_pct,
        estimate.ess,
        covariance[0, 0],
        covariance[0, 1],
        covariance[1, 1],
        covariance[2, 2],
        true_speed,
        estimate.health,
        float(estimate.lost),
        estimate.num_particles,
    )
