"""Monte Carlo Localization for a 1/10-scale racecar: maps, ray casting, motion and sensor models, particle filter.

This package is what runs on the car. It depends on numpy, scipy and numba (plus pyyaml and pillow to read map
files) and never imports the simulator, the experiments, plotting or ROS; ROS lives in ``localization.ros``.
"""
