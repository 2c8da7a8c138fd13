"""The columns of a run's time series: one row per lidar scan, the same for simulated runs and bag replays."""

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
)
"""One row per lidar scan: time (s); true, estimated and dead-reckoned poses (m, rad, map frame); position error
(m) and heading error (deg) of the estimate; the percentage of particles within the convergence radius of their
mean; the effective sample size; the filter's covariance (m^2, rad^2); the car's true forward speed (m/s)."""
