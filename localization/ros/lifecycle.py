"""Running a node as a program, in the explicit form that works from Humble (Python 3.10) on."""

from __future__ import annotations

import rclpy
from rclpy.executors import ExternalShutdownException

from localization.ros.parameters import ParameterError


def run_node(make_node, node_name, args=None, spin=rclpy.spin):
    """``rclpy.init``, build the node, spin it, and always destroy it and shut down.

    Parameters
    ----------
    make_node : callable
        ``make_node() -> rclpy.node.Node``; may raise ParameterError for an unusable parameter.
    node_name : str
        For the fatal log line of a ParameterError.
    args : list of str, optional
        Command-line arguments for rclpy (``sys.argv`` when omitted).
    spin : callable
        ``spin(node)``, returning when the node's work is done or on shutdown (default ``rclpy.spin``).

    Returns
    -------
    int
        0 on a normal end (Ctrl-C and an external shutdown included), 1 when a parameter is unusable.
    """
    rclpy.init(args=args)
    node = None
    try:
        node = make_node()
        spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ParameterError as exc:
        rclpy.logging.get_logger(node_name).fatal(str(exc))
        return 1
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return 0
