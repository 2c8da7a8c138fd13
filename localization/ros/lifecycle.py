"""Building a node from plain parameters and params files, and running it as a program in the explicit form that
works from Humble (Python 3.10) on.

The params files named in the ROS arguments (``--ros-args --params-file PATH``) are read here before rcl reads
them, for two mistakes rcl reports badly: a YAML syntax error (a traceback from rcl's C parser) becomes an error
naming the file, line and column, and a file whose keys are all other nodes' names (``localization:`` where the
node is ``particle_filter``), of which rcl applies nothing to the node without a word, gets a warning naming the
key the node expected.
"""

from __future__ import annotations

import re
import sys
from collections.abc import Callable, Iterator, Mapping, Sequence
from typing import Any

import rclpy
import yaml
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter

from localization.ros.parameters import ParameterError
from localization.yaml_file import load_yaml


def params_file_paths(args: Sequence[str]) -> list[str]:
    """The paths given to ``--params-file`` in the ROS arguments of ``args`` (after ``--ros-args``, up to ``--``)."""
    paths: list[str] = []
    in_ros_args = False
    tokens = iter(args)
    for token in tokens:
        if token in ("--ros-args", "--"):
            in_ros_args = token == "--ros-args"
        elif in_ros_args and token == "--params-file":
            path = next(tokens, None)
            if path is not None:  # else rcl refuses the arguments
                paths.append(path)
    return paths


def read_params_files(args: Sequence[str] | None) -> dict[str, Any]:
    """Read every params file named in the ROS arguments of ``args`` as YAML (:func:`localization.yaml_file.load_yaml`).

    Parameters
    ----------
    args : sequence of str or None
        A command line, or a node's ``cli_args``; None holds no files.

    Returns
    -------
    dict
        ``{path: document}`` in the order of ``args``.

    Raises
    ------
    ParameterError
        For a file that cannot be read or is not valid YAML, naming the file (and the line and column).
    """
    documents: dict[str, Any] = {}
    for path in params_file_paths(args or ()):
        try:
            with open(path, "rb") as stream:
                raw = stream.read()
            documents[path] = load_yaml(raw.decode("utf-8"))
        except OSError as exc:
            raise ParameterError(f"params file {path}: cannot be read ({exc.strerror})") from None
        except UnicodeDecodeError as exc:
            line = raw.count(b"\n", 0, exc.start) + 1
            raise ParameterError(
                f"params file {path}: not UTF-8 text (byte 0x{raw[exc.start]:02x} on line {line})"
            ) from None
        except yaml.MarkedYAMLError as exc:
            mark = exc.problem_mark
            where = "" if mark is None else f" at line {mark.line + 1}, column {mark.column + 1}"
            raise ParameterError(f"params file {path}: not valid YAML{where}: {exc.problem}") from None
        except yaml.YAMLError as exc:
            raise ParameterError(f"params file {path}: not valid YAML: {exc}") from None
    return documents


def _node_names(document: Mapping[Any, Any], namespace: str = "") -> Iterator[str]:
    """The node names a params file gives ``ros__parameters`` for, nested keys joined as namespaces."""
    for key, value in document.items():
        if key == "ros__parameters":
            yield namespace
        elif isinstance(value, Mapping):
            yield from _node_names(value, f"{namespace}/{str(key).strip('/')}")


def _applies_to(name: str, fully_qualified_name: str) -> bool:
    """Whether a params file's node name applies to the node, with rcl's wildcards (``*`` one name, ``**`` any)."""
    tokens = name.strip("/").split("/")
    pattern = "".join(r"(/\w+)*" if t == "**" else r"/\w+" if t == "*" else "/" + re.escape(t) for t in tokens)
    return re.fullmatch(pattern, fully_qualified_name) is not None


def warn_about_params_for_other_nodes(node: Node, documents: Mapping[str, Any]) -> None:
    """Log a warning for each params file whose keys name other nodes only: rcl applies none of it to ``node``.

    Parameters
    ----------
    node : rclpy.node.Node
    documents : mapping
        ``{path: document}``, as :func:`read_params_files` returns.
    """
    fully_qualified_name = node.get_fully_qualified_name()
    expected = node.get_name() if node.get_namespace() == "/" else fully_qualified_name
    for path, document in documents.items():
        if not isinstance(document, Mapping) or not document:
            continue
        if not any(_applies_to(name, fully_qualified_name) for name in _node_names(document)):
            node.get_logger().warning(
                f"params file {path} has keys {list(document)} but none for this node: expected {expected!r} (or '/**')"
            )


def run_node(
    make_node: Callable[..., Node],
    node_name: str,
    args: list[str] | None = None,
    spin: Callable[[Node, Executor], object] = rclpy.spin,
) -> int:
    """Read the params files, ``rclpy.init``, build the node, spin it, and always destroy it and shut down.

    Parameters
    ----------
    make_node : callable
        ``make_node(global_params_files=documents) -> rclpy.node.Node`` (a :class:`ParameterizedNode` class);
        may raise ParameterError for an unusable parameter.
    node_name : str
        For the fatal log line of a ParameterError.
    args : list of str, optional
        Command-line arguments for rclpy (``sys.argv`` when omitted).
    spin : callable
        ``spin(node, executor)``, returning when the node's work is done or on shutdown (default ``rclpy.spin``).
        The executor is this function's own, shut down before rclpy is: rclpy's global executor would be
        destroyed during interpreter exit, after the context, which can crash the process (SIGSEGV) as it ends.

    Returns
    -------
    int
        0 on a normal end (Ctrl-C and an external shutdown included), 1 when a params file or a parameter is
        unusable.
    """
    args = sys.argv if args is None else args
    try:
        documents = read_params_files(args)
    except ParameterError as exc:  # before rclpy.init, which would fail on it with a traceback
        rclpy.logging.get_logger(node_name).fatal(str(exc))
        return 1
    rclpy.init(args=args)
    executor = SingleThreadedExecutor()
    node: Node | None = None
    status = 0  # also after Ctrl-C or a shutdown from outside: both are a normal end
    try:
        node = make_node(global_params_files=documents)
        spin(node, executor)
    except (KeyboardInterrupt, ExternalShutdownException):
        status = 0
    except RuntimeError:
        if rclpy.ok():
            raise
        # Ctrl-C shut the context down while a callback was still publishing, and rclpy raised its RCLError
        # ("publisher's context is invalid"): the same normal end.
        status = 0
    except ParameterError as exc:
        rclpy.logging.get_logger(node_name).fatal(str(exc))
        status = 1
    finally:
        executor.shutdown()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return status


class ParameterizedNode(Node):
    """A node whose parameters may also be given as plain Python values, set up once they are declared.

    Subclasses set ``to_overrides`` (a function from plain values to rclpy Parameters, typed as the subclass
    declares them) and define ``_start`` (declare and read the parameters, create the topics); a ParameterError
    from it destroys the half-built node and propagates. Before ``_start`` the node warns about each params file
    (in ``cli_args`` or ``global_params_files``) that has keys for other nodes only.

    Parameters
    ----------
    node_name : str
    parameters : mapping of str to value, optional
        Plain values, converted by :attr:`to_overrides` and put after any ``parameter_overrides``.
    global_params_files : mapping, optional
        ``{path: document}`` of the params files in the arguments the context was initialised with
        (:func:`run_node` reads them with :func:`read_params_files`); rcl applies them unless
        ``use_global_arguments`` is false.
    **node_kwargs
        The rest of rclpy's Node arguments (``context``, ``namespace``, ``cli_args``, ``parameter_overrides``).

    Raises
    ------
    ParameterError
        For a params file in ``cli_args`` that cannot be read or is not valid YAML, and from ``_start``.
    """

    to_overrides: Callable[[Mapping[str, Any]], list[Parameter[Any]]]
    _start: Callable[[], None]

    def __init__(
        self,
        node_name: str,
        *,
        parameters: Mapping[str, Any] | None = None,
        global_params_files: Mapping[str, Any] | None = None,
        **node_kwargs: Any,
    ) -> None:
        overrides = list(node_kwargs.pop("parameter_overrides", None) or [])
        overrides += self.to_overrides(parameters or {})
        documents = dict(global_params_files or {}) if node_kwargs.get("use_global_arguments", True) else {}
        documents.update(read_params_files(node_kwargs.get("cli_args")))
        super().__init__(node_name, parameter_overrides=overrides, **node_kwargs)
        warn_about_params_for_other_nodes(self, documents)
        try:
            self._start()
        except ParameterError:
            self.destroy_node()
            raise
