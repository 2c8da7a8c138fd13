"""The ROS 2 adapter of the localization package: the ``particle_filter`` node.

The only part of ``localization`` that imports rclpy and ROS message packages. Run it with
``python -m localization.ros --ros-args --params-file localization/ros/params/sim.yaml`` or through the ament
package in ``ros2/racelab_localization``; build it in-process with :class:`ParticleFilterNode`.
"""

from localization.ros.node import ParticleFilterNode, main

__all__ = ["ParticleFilterNode", "main"]
