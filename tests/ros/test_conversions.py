"""Pure message conversions, without a ROS graph: quaternions, covariances, transforms, stamps, scans, maps."""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("rclpy", reason="rclpy is not installed (python3 tasks.py installs requirements/ros.txt)")

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import Quaternion

from localization.diagnostic_status import FilterStatus, Level
from localization.geometry import wrap_angle
from localization.map import OccupancyGrid
from localization.ros.conversions import (
    covariance_from_ros,
    covariance_to_ros,
    nanoseconds_to_stamp,
    odometry_msg,
    offset_stamp,
    pose_from_msg,
    pose_to_msg,
    quaternion_to_yaw,
    seconds_to_stamp,
    stamp_to_nanoseconds,
    stamp_to_seconds,
    transform_stamped,
    yaw_to_quaternion,
)
from localization.ros.diagnostic_messages import diagnostic_array
from localization.ros.map_messages import grid_from_msg, grid_to_msg

SEAM = [-math.pi, -math.pi + 1e-12, math.pi - 1e-12, math.pi]


@pytest.mark.parametrize("yaw", [*SEAM, 0.0, 0.5, -2.0, 3.0, 1e-9])
def test_yaw_survives_a_round_trip_through_a_quaternion_in_minus_pi_to_pi(yaw):
    back = quaternion_to_yaw(yaw_to_quaternion(yaw))
    assert -math.pi <= back < math.pi
    assert abs(wrap_angle(back - yaw)) < 1e-12


def test_plus_and_minus_pi_are_one_heading_and_come_back_as_minus_pi():
    assert quaternion_to_yaw(yaw_to_quaternion(math.pi)) == -math.pi
    assert quaternion_to_yaw(yaw_to_quaternion(-math.pi)) == -math.pi


def test_the_quaternion_of_a_yaw_is_a_unit_rotation_about_z():
    q = yaw_to_quaternion(math.pi / 2)
    assert (q.x, q.y) == (0.0, 0.0)
    assert (q.z, q.w) == pytest.approx((math.sqrt(0.5), math.sqrt(0.5)))


def test_yaw_ignores_the_quaternions_sign_and_scale_and_reads_a_tilted_one():
    q = yaw_to_quaternion(1.2)
    assert quaternion_to_yaw(Quaternion(x=-q.x, y=-q.y, z=-q.z, w=-q.w)) == pytest.approx(1.2)
    assert quaternion_to_yaw(Quaternion(x=0.0, y=0.0, z=3 * q.z, w=3 * q.w)) == pytest.approx(1.2)
    # yaw 0.7 composed with a 0.1 rad roll: ZYX yaw is still 0.7
    cy, sy, cr, sr = math.cos(0.35), math.sin(0.35), math.cos(0.05), math.sin(0.05)
    tilted = Quaternion(x=cy * sr, y=sy * sr, z=sy * cr, w=cy * cr)
    assert quaternion_to_yaw(tilted) == pytest.approx(0.7)


@pytest.mark.parametrize(
    "q", [Quaternion(x=0.0, y=0.0, z=0.0, w=math.nan), Quaternion(x=0.0, y=0.0, z=math.inf, w=1.0), Quaternion(w=0.0)]
)
def test_a_quaternion_without_a_heading_is_refused(q):
    with pytest.raises(ValueError, match="quaternion"):
        quaternion_to_yaw(q)


def test_poses_round_trip_and_a_non_finite_position_is_refused():
    msg = pose_to_msg([1.5, -2.0, 3.0])
    assert msg.position.z == 0.0
    assert pose_from_msg(msg) == pytest.approx([1.5, -2.0, 3.0])
    msg.position.y = math.nan
    with pytest.raises(ValueError, match="position is not finite"):
        pose_from_msg(msg)


def test_the_3x3_covariance_sits_at_rows_and_columns_x_y_yaw_of_the_6x6():
    covariance = np.array([[1.0, 2.0, 3.0], [2.0, 4.0, 5.0], [3.0, 5.0, 6.0]])
    full = np.array(covariance_to_ros(covariance)).reshape(6, 6)
    assert full[0, 0] == 1.0 and full[0, 1] == 2.0 and full[0, 5] == 3.0
    assert full[1, 1] == 4.0 and full[1, 5] == 5.0 and full[5, 5] == 6.0 and full[5, 0] == 3.0
    assert np.count_nonzero(full) == 9
    assert np.array_equal(covariance_from_ros(covariance_to_ros(covariance)), covariance)
    rviz = [0.0] * 36
    rviz[0], rviz[7], rviz[35] = 0.25, 0.25, 0.0685
    assert np.array_equal(covariance_from_ros(rviz), np.diag([0.25, 0.25, 0.0685]))


def test_covariances_of_the_wrong_size_are_refused():
    with pytest.raises(ValueError, match="3x3"):
        covariance_to_ros(np.eye(2))
    with pytest.raises(ValueError, match="36"):
        covariance_from_ros([0.0] * 9)


def test_a_transform_places_the_child_frame_at_the_pose():
    stamp = Time(sec=12, nanosec=5)
    transform = transform_stamped([1.0, 2.0, -math.pi / 2], stamp, "map", "base_link_pf")
    assert (transform.header.frame_id, transform.child_frame_id, transform.header.stamp) == (
        "map",
        "base_link_pf",
        stamp,
    )
    t = transform.transform
    assert (t.translation.x, t.translation.y, t.translation.z) == (1.0, 2.0, 0.0)
    assert quaternion_to_yaw(t.rotation) == pytest.approx(-math.pi / 2)


def test_an_odometry_message_carries_pose_covariance_and_twist_in_its_frames():
    msg = odometry_msg(Time(sec=3), "map", "base_link_pf", [1.0, 2.0, 0.5], np.eye(3) * 0.01, twist=(1.5, 0.0, 0.2))
    assert (msg.header.frame_id, msg.child_frame_id) == ("map", "base_link_pf")
    assert pose_from_msg(msg.pose.pose) == pytest.approx([1.0, 2.0, 0.5])
    assert msg.pose.covariance[0] == msg.pose.covariance[35] == 0.01
    assert (msg.twist.twist.linear.x, msg.twist.twist.angular.z) == (1.5, 0.2)


def test_stamps_convert_exactly_through_nanoseconds():
    assert stamp_to_nanoseconds(Time(sec=1_700_000_000, nanosec=999_999_999)) == 1_700_000_000_999_999_999
    assert nanoseconds_to_stamp(1_700_000_000_999_999_999) == Time(sec=1_700_000_000, nanosec=999_999_999)
    assert seconds_to_stamp(1.9999999999) == Time(sec=2, nanosec=0)  # rounding never yields nanosec = 1e9
    assert stamp_to_seconds(Time(sec=1000, nanosec=250_000_000)) == 1000.25
    assert offset_stamp(Time(sec=10, nanosec=100), -0.5) == Time(sec=9, nanosec=500_000_100)
    assert offset_stamp(Time(sec=10, nanosec=900_000_000), 0.2) == Time(sec=11, nanosec=100_000_000)


def asymmetric_grid():
    """5 x 3 cells, one occupied corner, one unknown cell, a rotated origin: any flip or transpose shows."""
    occupied = np.zeros((3, 5), dtype=bool)
    occupied[0, 4] = True
    known = np.ones((3, 5), dtype=bool)
    known[2, 0] = False
    return OccupancyGrid(occupied, known, 0.05, [1.0, -2.0, 3.14], name="asymmetric")


def test_a_grid_survives_a_round_trip_through_a_map_message():
    grid = asymmetric_grid()
    msg = grid_to_msg(grid, Time(sec=5), "map")
    assert (msg.info.width, msg.info.height) == (5, 3)
    assert msg.data[4] == 100 and msg.data[10] == -1 and msg.data[0] == 0  # row-major from the origin row
    back = grid_from_msg(msg)
    assert np.array_equal(back.occupied, grid.occupied) and np.array_equal(back.known, grid.known)
    assert back.resolution == 0.05  # the float32 in the message reads back as the decimal it was written as
    assert back.origin == pytest.approx(grid.origin, abs=1e-12)  # the yaw went through a quaternion


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda msg: setattr(msg.info, "width", 6), "map data has 15 cells"),
        (lambda msg: setattr(msg.info, "resolution", 0.0), "resolution"),
        (lambda msg: setattr(msg.info.origin.orientation, "w", math.nan), "map origin: quaternion"),
        (lambda msg: (setattr(msg.info, "width", 0), setattr(msg, "data", [])), "no cells"),
    ],
)
def test_an_unusable_map_message_is_refused_with_the_reason(change, message):
    msg = grid_to_msg(asymmetric_grid(), Time(sec=5))
    change(msg)
    with pytest.raises(ValueError, match=message):
        grid_from_msg(msg)


@pytest.mark.parametrize(
    ("level", "byte"),
    [(Level.OK, DiagnosticStatus.OK), (Level.WARN, DiagnosticStatus.WARN), (Level.ERROR, DiagnosticStatus.ERROR)],
)
def test_a_filter_status_becomes_one_diagnostic_status_with_its_level_message_and_key_values(level, byte):
    status = FilterStatus(level, "lost: 12% of the beams agree with the map", (("health", "0.120"), ("lost", "true")))
    array = diagnostic_array(status, Time(sec=12, nanosec=5), "particle_filter: localization", "particle_filter")
    assert array.header.stamp == Time(sec=12, nanosec=5)
    assert len(array.status) == 1
    (diagnostic,) = array.status
    assert diagnostic.level == byte
    assert (diagnostic.name, diagnostic.hardware_id) == ("particle_filter: localization", "particle_filter")
    assert diagnostic.message == status.message
    assert [(kv.key, kv.value) for kv in diagnostic.values] == [("health", "0.120"), ("lost", "true")]
