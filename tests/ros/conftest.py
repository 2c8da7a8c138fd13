"""ROS 2 test setup: a private DDS domain on loopback for the session, one rclpy context, an executor per test.

The environment is set when pytest imports this file, before any ``rclpy.init``: a random ``ROS_DOMAIN_ID`` for
the session (so that parallel runs on one machine do not hear each other) and localhost-only discovery, both
spellings (``ROS_AUTOMATIC_DISCOVERY_RANGE`` for Jazzy and later, ``ROS_LOCALHOST_ONLY`` for Humble).
Subprocesses started by the tests inherit it.

The test modules skip themselves with ``pytest.importorskip("rclpy", ...)`` when rclpy is missing;
``python3 tasks.py`` installs it from requirements/ros.txt, so in CI they run.
"""

from __future__ import annotations

import os
import random
import warnings

import numba
import pytest

os.environ["ROS_DOMAIN_ID"] = str(random.SystemRandom().randrange(1, 101))
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ["ROS_LOCALHOST_ONLY"] = "1"

try:
    # The ROS wheels' rosidl_parser uses lark-parser 0.12, which imports the stdlib's deprecated sre_parse and
    # sre_constants; importing it once here, with exactly that warning ignored, keeps warnings-as-errors for the
    # rest (message type support imports rosidl_generator_py, and with it lark, on first use).
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", r"module 'sre_(parse|constants)' is deprecated", DeprecationWarning)
        import rclpy
        import rosidl_generator_py  # noqa: F401
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
except ImportError:
    rclpy = None


@pytest.fixture(scope="session")
def ros_context():
    """An rclpy context for the whole session, shut down at its end."""
    context = Context()
    rclpy.init(context=context)
    yield context
    rclpy.shutdown(context=context)


@pytest.fixture
def executor(ros_context):
    """A single-threaded executor on this thread; every node added to it is destroyed after the test."""
    executor = SingleThreadedExecutor(context=ros_context)
    yield executor
    for node in list(executor.get_nodes()):
        executor.remove_node(node)
        node.destroy_node()
    executor.shutdown()
    numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)  # the node's num_threads applies to this thread


@pytest.fixture
def harness(ros_context, executor):
    """The test-side node (see harness.py), on the test's executor."""
    from .harness import Harness

    return Harness(ros_context, executor)
