"""The ROS 2 simulator bridge: a scenario's simulated car on the topics the real car's drivers publish.

Run it with ``python -m experiments.ros_bridge --ros-args -p scenario:=scenarios/default.toml`` beside the
particle_filter node (``python -m localization.ros`` with ``use_sim_time``), or build it in-process with
:class:`SimulatorBridge`. The only part of ``experiments`` that imports rclpy.
"""

from experiments.ros_bridge.node import SimulatorBridge, main

__all__ = ["SimulatorBridge", "main"]
