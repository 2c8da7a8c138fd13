"""Property-based tests of the node's message handlers: random LaserScan, Odometry, /initialpose and map messages,
valid and broken, go straight into the node's callbacks. None raises, no pose or particle is ever NaN, and the
node still tracks a good stream afterwards."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("rclpy", reason="rclpy is not installed (python3 tasks.py installs requirements/ros.txt)")

from geometry_msgs.msg import PoseWithCovarianceStamped
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from nav_msgs.msg import OccupancyGrid as OccupancyGridMsg
from nav_msgs.msg import Odometry
from sensor_msgs.msg import LaserScan

from localization.map import load_map
from localization.ros.bench.synthetic_car import SyntheticCar
from localization.ros.conversions import odometry_msg, seconds_to_stamp
from localization.ros.node import ParticleFilterNode
from localization.ros.scan_messages import scan_to_msg

from .harness import FAST, T0

START = np.array([5.0, 0.0, 0.0])

float32 = st.floats(width=32)
float64 = st.floats()
stamp = st.tuples(st.integers(0, 2**31 - 1), st.integers(0, 999_999_999))


@st.composite
def scans(draw):
    msg = LaserScan()
    msg.header.stamp.sec, msg.header.stamp.nanosec = draw(stamp)
    msg.header.frame_id = draw(st.sampled_from(["laser", "", "base_link"]))
    msg.angle_min, msg.angle_max, msg.angle_increment = (draw(float32) for _ in range(3))
    msg.range_min, msg.range_max = draw(float32), draw(float32)
    msg.ranges = draw(st.lists(float32, max_size=300))
    return msg


@st.composite
def odometries(draw):
    msg = Odometry()
    msg.header.stamp.sec, msg.header.stamp.nanosec = draw(stamp)
    twist = msg.twist.twist
    twist.linear.x, twist.linear.y, twist.angular.z = (draw(st.one_of(st.floats(-5.0, 5.0), float64)) for _ in range(3))
    return msg


@st.composite
def initial_poses(draw):
    msg = PoseWithCovarianceStamped()
    msg.header.frame_id = draw(st.sampled_from(["map", "/map", "", "odom"]))
    pose = msg.pose.pose
    pose.position.x, pose.position.y = draw(st.floats(-10.0, 30.0)), draw(float64)
    q = pose.orientation
    q.x, q.y, q.z, q.w = (draw(st.one_of(st.floats(-1.0, 1.0), float64)) for _ in range(4))
    msg.pose.covariance = draw(st.lists(st.one_of(st.floats(0.0, 1.0), float64), min_size=36, max_size=36))
    return msg


@st.composite
def maps(draw):
    msg = OccupancyGridMsg()
    msg.header.frame_id = draw(st.sampled_from(["map", "odom"]))
    msg.info.width, msg.info.height = draw(st.integers(0, 20)), draw(st.integers(0, 20))
    msg.info.resolution = draw(st.one_of(st.just(0.1), float32))
    msg.info.origin.position.x = draw(st.one_of(st.just(0.0), float64))
    msg.info.origin.orientation.w = draw(st.one_of(st.just(1.0), float64))
    cells = msg.info.width * msg.info.height + draw(st.sampled_from([0, 0, 0, -1, 3]))
    msg.data = draw(
        st.lists(st.sampled_from([-1, 0, 0, 0, 100, 50, -128, 127]), min_size=max(cells, 0), max_size=max(cells, 0))
    )
    return msg


HANDLERS = {"scan": "_on_scan", "odometry": "_on_odometry", "initial_pose": "_on_initial_pose", "map": "_on_map"}
messages = st.one_of(
    st.tuples(st.just("scan"), scans()),
    st.tuples(st.just("odometry"), odometries()),
    st.tuples(st.just("initial_pose"), initial_poses()),
    st.tuples(st.just("map"), maps()),
)


@pytest.fixture(scope="module")
def node(ros_context):
    pf = ParticleFilterNode(parameters={**FAST, "map_yaml": "basement_loop"}, context=ros_context)
    yield pf
    pf.destroy_node()


def _assert_finite(pf):
    particles = pf.localizer.filter.particles if pf.localizer.filter is not None else np.zeros((1, 3))
    assert np.all(np.isfinite(particles))
    latest = pf.localizer.latest
    assert latest is None or latest.is_finite()


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(st.lists(messages, max_size=12))
def test_random_messages_never_raise_out_of_a_handler_nor_reach_a_pose_as_nan(node, stream):
    node.localizer.on_initial_pose(START)
    for kind, msg in stream:
        getattr(node, HANDLERS[kind])(msg)
        _assert_finite(node)


def test_after_the_random_messages_a_good_stream_is_still_tracked(node):
    grid = load_map("basement_loop")
    node.localizer.on_map(grid)  # the basement loop again, after whatever map the random ones left
    node.localizer.on_initial_pose(START)
    car = SyntheticCar(grid, START, speed=0.0, rng=np.random.default_rng(0))
    later = T0 + 10**6  # after every stamp a random message can carry
    for k in range(5):
        t = later + 0.025 * k
        node._on_odometry(odometry_msg(seconds_to_stamp(t), "odom", "base_link", (0.0, 0.0, 0.0), twist=car.twist))
        node._on_scan(scan_to_msg(car.scan(0.0), car.angle_min, car.angle_increment, seconds_to_stamp(t)))
    estimate = node.localizer.latest
    assert estimate is not None and estimate.stamp_ns == round((later + 0.1) * 1e9)
    assert np.hypot(*(estimate.mean[:2] - START[:2])) < 0.5
