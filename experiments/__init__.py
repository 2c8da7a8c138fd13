"""Closed-loop MCL experiments: scenarios, drivers, disturbances, metrics, sweeps and report figures."""
