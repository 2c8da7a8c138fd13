"""One message stream, three paths into the filter, the same bits: the simulator runner, the bag replay and the node.

A simulated run of the project's default scenario is recorded as a bag (the runner's path: its time series holds
the estimates it computed). The bag is then replayed offline (the replay's path) and, message by message through
real DDS on loopback, fed to an in-process ``particle_filter`` node (the node's path). All three drive the filter
through :class:`~localization.pipeline.Localizer`; with the filter seeded alike they must agree bit for bit, the
node on one numba thread while the runner used every core.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

pytest.importorskip("rclpy", reason="rclpy is not installed (python3 tasks.py installs requirements/ros.txt)")

from geometry_msgs.msg import PoseWithCovarianceStamped
from nav_msgs.msg import Odometry
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import LaserScan

from experiments.bags import messages_in_time_order, record_bag, replay_bag
from experiments.drive import seed_streams
from experiments.results import PROJECT_ROOT
from experiments.scenario import load_scenario
from localization.map import load_map

SEED = 4
DURATION_S = 6.0  # the default scenario's quick acceleration at 5 s included
ESTIMATE_COLUMNS = ("est_x", "est_y", "est_theta", "cov_xx", "cov_xy", "cov_yy", "cov_tt", "convergence_pct", "ess")


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    scenario = load_scenario(PROJECT_ROOT / "scenarios" / "default.toml")
    scenario = dataclasses.replace(scenario, duration=DURATION_S)
    bag = tmp_path_factory.mktemp("paths") / "run"
    return scenario, bag, record_bag(scenario, bag, seed=SEED)


def _columns(estimates):
    """PoseEstimates as the time-series columns they fill."""
    return {
        "est_x": np.array([e.mean[0] for e in estimates]),
        "est_y": np.array([e.mean[1] for e in estimates]),
        "est_theta": np.array([e.mean[2] for e in estimates]),
        "cov_xx": np.array([e.covariance[0, 0] for e in estimates]),
        "cov_xy": np.array([e.covariance[0, 1] for e in estimates]),
        "cov_yy": np.array([e.covariance[1, 1] for e in estimates]),
        "cov_tt": np.array([e.covariance[2, 2] for e in estimates]),
        "convergence_pct": np.array([e.convergence_pct for e in estimates]),
        "ess": np.array([e.ess for e in estimates]),
    }


def _counting(localizer, name, counts):
    """Wrap ``localizer.<name>`` so that ``counts[name]`` says how many messages the node has handed it."""
    handler = getattr(localizer, name)
    counts[name] = 0

    def counted(*args, **kwargs):
        counts[name] += 1
        return handler(*args, **kwargs)

    setattr(localizer, name, counted)


def _node_estimates(harness, scenario, bag):
    """Feed the bag's /initialpose, /odom and /scan to a node in lock step; the node's estimate after each scan."""
    from rosbags.highlevel import AnyReader

    parameters = {
        **scenario.filter.flat(),
        "seed": seed_streams(SEED)[1],
        "map_yaml": str(scenario.map_path),
        "num_threads": 1,
        "particle_decimation": 0,
    }
    node = harness.start_filter(**parameters)
    counts = {}
    _counting(node.localizer, "on_odometry", counts)
    _counting(node.localizer, "on_initial_pose", counts)
    kinds = {
        "/initialpose": (PoseWithCovarianceStamped, harness.initialpose_pub, "on_initial_pose"),
        "/odom": (Odometry, harness.odom_pub, "on_odometry"),
    }
    estimates = []
    with AnyReader([bag]) as reader:
        connections = [c for c in reader.connections if c.topic in ("/initialpose", "/odom", "/scan")]
        priority = {"/initialpose": 0, "/odom": 1, "/scan": 2}
        for connection, _, raw in messages_in_time_order(reader, connections, priority):
            if connection.topic == "/scan":
                before = len(harness.poses)
                harness.scan_pub.publish(deserialize_message(bytes(raw), LaserScan))
                assert harness.spin_until(lambda before=before: len(harness.poses) > before), "no pose for a scan"
                estimates.append(node.latest_estimate)
                continue
            kind, publisher, handler = kinds[connection.topic]
            done = counts[handler] + 1
            publisher.publish(deserialize_message(bytes(raw), kind))
            assert harness.spin_until(lambda handler=handler, done=done: counts[handler] >= done), connection.topic
    return estimates


def test_runner_replay_and_node_give_bit_identical_estimates(recorded, harness):
    scenario, bag, record = recorded
    replayed = replay_bag(bag, load_map(scenario.map_path), scenario.filter, seed=SEED)
    node = _columns(_node_estimates(harness, scenario, bag))
    assert len(node["est_x"]) == len(record.timeseries["t"]) == round(DURATION_S * 40)
    for name in ESTIMATE_COLUMNS:
        np.testing.assert_array_equal(replayed.timeseries[name], record.timeseries[name], err_msg=f"replay {name}")
        np.testing.assert_array_equal(node[name], record.timeseries[name], err_msg=f"node {name}")
    # Not a trivial agreement: the run moved, and the cloud spread and narrowed.
    assert np.ptp(record.timeseries["est_x"]) > 5.0
    assert record.timeseries["convergence_pct"].min() < 100.0
