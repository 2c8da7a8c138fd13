"""Sending transforms to ``/tf`` (or latching them on ``/tf_static``) with whatever this ROS installation offers.

In order of preference:

1. ``tf2_ros.TransformBroadcaster`` or ``StaticTransformBroadcaster`` (a full ROS install, as on the car);
2. a ``tf2_msgs/TFMessage`` publisher on ``/tf`` with the QoS of tf2_ros's broadcaster (reliable, volatile,
   depth 100), or on ``/tf_static`` with its static one's (reliable, transient local, depth 1, so that a late
   listener still gets the transforms), for installs that have the message package but not tf2_ros;
3. nothing, when neither is importable (the ROS wheels on PyPI ship neither): :attr:`TransformSender.backend`
   is ``"unavailable"`` and the node says so once at start-up.
"""

from __future__ import annotations

import importlib
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

if TYPE_CHECKING:
    from geometry_msgs.msg import TransformStamped
    from rclpy.node import Node
    from rclpy.publisher import Publisher

TF_TOPIC = "/tf"
TF_QOS_DEPTH = 100
TF_STATIC_TOPIC = "/tf_static"
TF_STATIC_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)


def _import(module: str, attribute: str) -> Any:
    try:
        return getattr(importlib.import_module(module), attribute)
    except ImportError:
        return None


class TransformSender:
    """Broadcasts ``geometry_msgs/TransformStamped`` messages for a node.

    Parameters
    ----------
    node : rclpy.node.Node
    static : bool
        Latch on ``/tf_static`` (each :meth:`send` replaces the node's static transforms) instead of ``/tf``.

    Attributes
    ----------
    backend : {"tf2_ros", "tf2_msgs", "unavailable"}
        How transforms leave the node.
    """

    def __init__(self, node: Node, static: bool = False) -> None:
        broadcaster = _import("tf2_ros", "StaticTransformBroadcaster" if static else "TransformBroadcaster")
        message = _import("tf2_msgs.msg", "TFMessage")
        self._broadcaster: Any = None  # a tf2_ros broadcaster
        self._publisher: Publisher[Any] | None = None
        self._message: Any = None  # the TFMessage class
        if broadcaster is not None:
            self.backend = "tf2_ros"
            self._broadcaster = broadcaster(node)
        elif message is not None:
            self.backend = "tf2_msgs"
            self._message = message
            topic, qos = (TF_STATIC_TOPIC, TF_STATIC_QOS) if static else (TF_TOPIC, TF_QOS_DEPTH)
            self._publisher = node.create_publisher(message, topic, qos)
        else:
            self.backend = "unavailable"

    def send(self, transforms: TransformStamped | Sequence[TransformStamped]) -> None:
        """Broadcast one transform or a list of them; does nothing when :attr:`backend` is ``"unavailable"``."""
        transforms = list(transforms) if isinstance(transforms, (list, tuple)) else [transforms]
        if self._broadcaster is not None:
            self._broadcaster.sendTransform(transforms)
        elif self._publisher is not None:
            self._publisher.publish(self._message(transforms=transforms))
