"""The ROS node's latency benchmark, ``python -m localization.ros.bench``, and the synthetic car it drives.

:mod:`~localization.ros.bench.latency` measures the node; :mod:`~localization.ros.bench.synthetic_car` is the car
it plays (numpy only), which the ROS tests drive too.
"""
