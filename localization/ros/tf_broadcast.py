"""Sending transforms to ``/tf`` with whatever this ROS installation offers.

In order of preference:

1. ``tf2_ros.TransformBroadcaster`` (a full ROS install, as on the car);
2. a ``tf2_msgs/TFMessage`` publisher on ``/tf`` with the QoS of tf2_ros's broadcaster (reliable, volatile,
   depth 100), for installs that have the message package but not tf2_ros;
3. nothing, when neither is importable (the ROS wheels on PyPI ship neither): :attr:`TransformSender.backend`
   is ``"unavailable"`` and the node says so once at start-up.
"""

from __future__ import annotations

import importlib

TF_TOPIC = "/tf"
TF_QOS_DEPTH = 100


def _import(module, attribute):
    try:
        return getattr(importlib.import_module(module), attribute)
    except ImportError:
        return None


class TransformSender:
    """Broadcasts ``geometry_msgs/TransformStamped`` messages for a node.

    Parameters
    ----------
    node : rclpy.node.Node

    Attributes
    ----------
    backend : {"tf2_ros", "tf2_msgs", "unavailable"}
        How transforms leave the node.
    """

    def __init__(self, node):
        broadcaster = _import("tf2_ros", "TransformBroadcaster")
        message = _import("tf2_msgs.msg", "TFMessage")
        self._broadcaster = self._publisher = self._message = None
        if broadcaster is not None:
            self.backend = "tf2_ros"
            self._broadcaster = broadcaster(node)
        elif message is not None:
            self.backend = "tf2_msgs"
            self._message = message
            self._publisher = node.create_publisher(message, TF_TOPIC, TF_QOS_DEPTH)
        else:
            self.backend = "unavailable"

    def send(self, transform):
        """Broadcast one transform; does nothing when :attr:`backend` is ``"unavailable"``."""
        if self._broadcaster is not None:
            self._broadcaster.sendTransform(transform)
        elif self._publisher is not None:
            self._publisher.publish(self._message(transforms=[transform]))
