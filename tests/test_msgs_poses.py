"""Pose helpers: yaw/quaternion maths, SAPIEN/ROS quaternion order, PoseStamped/PoseArray codecs."""

from __future__ import annotations

import math

import numpy as np
import pytest
from geometry_msgs.msg import PoseArray, PoseStamped, Quaternion
from rclpy.serialization import deserialize_message, serialize_message

from pack_msgs_py import (
    BOX_FRAME,
    pose_array,
    pose_array_to_numpy,
    pose_stamped,
    pose_stamped_to_xyz_yaw,
    quaternion_to_yaw,
    wxyz_to_xyzw,
    xyzw_to_wxyz,
    yaw_to_quaternion,
)


@pytest.mark.parametrize("yaw", [0.0, 0.3, -1.2, math.pi / 2, 3.0, -3.0, math.pi])
def test_yaw_round_trip(yaw: float) -> None:
    q = yaw_to_quaternion(yaw)
    assert q[0] == 0.0 and q[1] == 0.0
    assert math.isclose(sum(v * v for v in q), 1.0)
    assert math.isclose(quaternion_to_yaw(q), yaw, abs_tol=1e-12)


def test_yaw_is_wrapped_to_minus_pi_pi() -> None:
    assert math.isclose(quaternion_to_yaw(yaw_to_quaternion(2 * math.pi + 0.25)), 0.25, abs_tol=1e-12)
    assert math.isclose(quaternion_to_yaw(yaw_to_quaternion(-math.pi - 0.25)), math.pi - 0.25, abs_tol=1e-12)


def test_quaternion_to_yaw_of_message_and_of_tilted_rotation() -> None:
    assert math.isclose(quaternion_to_yaw(Quaternion(x=0.0, y=0.0, z=math.sin(0.4), w=math.cos(0.4))), 0.8)
    # 90 deg about x then yaw 0.5 about z: the yaw component is still 0.5.
    qx = (math.sin(math.pi / 4), 0.0, 0.0, math.cos(math.pi / 4))
    qz = yaw_to_quaternion(0.5)
    x1, y1, z1, w1 = qz
    x2, y2, z2, w2 = qx
    prod = (
        w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
        w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
        w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
    )
    assert math.isclose(quaternion_to_yaw(prod), 0.5, abs_tol=1e-12)


def test_wxyz_xyzw_conversions() -> None:
    assert wxyz_to_xyzw((1.0, 2.0, 3.0, 4.0)) == (2.0, 3.0, 4.0, 1.0)
    assert xyzw_to_wxyz((2.0, 3.0, 4.0, 1.0)) == (1.0, 2.0, 3.0, 4.0)
    batch = np.arange(8.0).reshape(2, 4)
    back = xyzw_to_wxyz(wxyz_to_xyzw(batch))
    assert isinstance(back, np.ndarray) and np.array_equal(back, batch)
    with pytest.raises(ValueError, match="last axis of 4"):
        wxyz_to_xyzw((1.0, 0.0, 0.0))


def test_pose_stamped_with_yaw_round_trips_through_serialization() -> None:
    msg = pose_stamped((0.1, -0.2, 0.05), yaw=1.1, stamp=(5, 6))
    assert isinstance(msg, PoseStamped)
    assert msg.header.frame_id == BOX_FRAME and (msg.header.stamp.sec, msg.header.stamp.nanosec) == (5, 6)
    back = deserialize_message(serialize_message(msg), PoseStamped)
    pos, yaw, frame = pose_stamped_to_xyz_yaw(back)
    assert np.allclose(pos, [0.1, -0.2, 0.05]) and pos.shape == (3,)
    assert math.isclose(yaw, 1.1, abs_tol=1e-12) and frame == BOX_FRAME


def test_pose_stamped_quaternion_default_and_normalisation() -> None:
    identity = pose_stamped(np.zeros(3), frame_id="world").pose.orientation
    assert (identity.x, identity.y, identity.z, identity.w) == (0.0, 0.0, 0.0, 1.0)
    q = pose_stamped([0, 0, 0], (0.0, 0.0, 2.0, 2.0)).pose.orientation
    assert math.isclose(q.z, math.sqrt(0.5)) and math.isclose(q.w, math.sqrt(0.5))


@pytest.mark.parametrize(
    ("args", "kwargs", "message"),
    [
        (([0, 0, 0], (0, 0, 0, 1)), {"yaw": 0.2}, "either quaternion_xyzw or yaw"),
        (([0, 0, 0], (0, 0, 0, 0)), {}, "finite and non-zero"),
        (([0, 0],), {}, "position must be 3 finite numbers"),
        (([0, 0, float("nan")],), {}, "position must be 3 finite numbers"),
        (([0, 0, 0],), {"yaw": float("inf")}, "yaw must be finite"),
    ],
)
def test_pose_stamped_rejects_bad_input(args: tuple, kwargs: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        pose_stamped(*args, **kwargs)


def test_pose_array_round_trip_with_yaws() -> None:
    positions = np.array([[0.1, 0.2, 0.0], [-0.1, 0.05, 0.02], [0.0, 0.0, 0.1]])
    yaws = np.array([0.0, 0.7, -2.0])
    msg = pose_array(positions, "box", (1, 2), yaws=yaws)
    assert isinstance(msg, PoseArray) and len(msg.poses) == 3
    pos, quats, frame = pose_array_to_numpy(deserialize_message(serialize_message(msg), PoseArray))
    assert np.allclose(pos, positions) and frame == "box"
    assert np.allclose([quaternion_to_yaw(q) for q in quats], yaws)


def test_pose_array_quaternions_identity_and_empty() -> None:
    quats = np.array([[0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 3.0]])
    _, back, _ = pose_array_to_numpy(pose_array([[0, 0, 0], [1, 1, 1]], quaternions_xyzw=quats))
    assert np.allclose(back, [[0, 0, 1, 0], [0, 0, 0, 1]])
    _, ident, _ = pose_array_to_numpy(pose_array([[0, 0, 0]]))
    assert ident.tolist() == [[0.0, 0.0, 0.0, 1.0]]
    pos, q, _ = pose_array_to_numpy(pose_array(np.empty((0, 3))))
    assert pos.shape == (0, 3) and q.shape == (0, 4)


def test_pose_array_rejects_bad_shapes() -> None:
    with pytest.raises(ValueError, match=r"shape \(N, 3\)"):
        pose_array(np.zeros((3, 2)))
    with pytest.raises(ValueError, match="yaws must be 2 finite numbers"):
        pose_array(np.zeros((2, 3)), yaws=[0.0])
    with pytest.raises(ValueError, match=r"quaternions_xyzw must have shape \(2, 4\)"):
        pose_array(np.zeros((2, 3)), quaternions_xyzw=np.zeros((1, 4)))
