"""Building a node from plain parameters, and running it as a program in the explicit form that works from
Humble (Python 3.10) on."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter

from localization.ros.parameters import ParameterError


def run_node(
    make_node: Callable[[], Node],
    node_name: str,
    args: list[str] | None = None,
    spin: Callable[[Node], object] = rclpy.spin,
) -> int:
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
    node: Node | None = None
    status = 0  # also after Ctrl-C or a shutdown from outside: both are a normal end
    try:
        node = make_node()
        spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        status = 0
    except ParameterError as exc:
        rclpy.logging.get_logger(node_name).fatal(str(exc))
        status = 1
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return status


class ParameterizedNode(Node):
    """A node whose parameters may also be given as plain Python values, set up once they are declared.

    Subclasses set ``to_overrides`` (a function from plain values to rclpy Parameters, typed as the subclass
    declares them) and define ``_start`` (declare and read the parameters, create the topics); a ParameterError
    from it destroys the half-built node and propagates.

    Parameters
    ----------
    node_name : str
    parameters : mapping of str to value, optional
        Plain values, converted by :attr:`to_overrides` and put after any ``parameter_overrides``.
    **node_kwargs
        The rest of rclpy's Node arguments (``context``, ``namespace``, ``cli_args``, ``parameter_overrides``).
    """

    to_overrides: Callable[[Mapping[str, Any]], list[Parameter[Any]]]
    _start: Callable[[], None]

    def __init__(self, node_name: str, *, parameters: Mapping[str, Any] | None = None, **node_kwargs: Any) -> None:
        overrides = list(node_kwargs.pop("parameter_overrides", None) or [])
        overrides += self.to_overrides(parameters or {})
        super().__init__(node_name, parameter_overrides=overrides, **node_kwargs)
        try:
            self._start()
        except ParameterError:
            self.destroy_node()
            raise
