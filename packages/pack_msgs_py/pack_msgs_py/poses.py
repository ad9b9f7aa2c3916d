"""Pose helpers: yaw/quaternion maths and geometry_msgs PoseStamped/PoseArray codecs.

Quaternion order is a classic source of silent bugs: ROS messages (and this module, unless a
name says otherwise) use (x, y, z, w); SAPIEN uses (w, x, y, z). Convert at the boundary with
``wxyz_to_xyzw``/``xyzw_to_wxyz``. geometry_msgs is imported only inside the message helpers,
so the maths works without ROS.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from .names import BOX_FRAME
from .stamps import StampLike, to_time_msg

if TYPE_CHECKING:
    from geometry_msgs.msg import PoseArray, PoseStamped

__all__ = [
    "pose_array",
    "pose_array_to_numpy",
    "pose_stamped",
    "pose_stamped_to_xyz_yaw",
    "quaternion_angle_deg",
    "quaternion_to_yaw",
    "wxyz_to_xyzw",
    "wxyz_to_yaw",
    "xyzw_to_wxyz",
    "yaw_to_quaternion",
]

Quaternion = tuple[float, float, float, float]


def yaw_to_quaternion(yaw: float) -> Quaternion:
    """(x, y, z, w) of a rotation by ``yaw`` radians about +z: placements only turn about z."""
    half = 0.5 * float(yaw)
    return (0.0, 0.0, math.sin(half), math.cos(half))


def _xyzw(q: Any) -> tuple[float, float, float, float]:
    """Accept a sequence (x, y, z, w) or any object with x/y/z/w attributes (a Quaternion msg)."""
    if all(hasattr(q, a) for a in ("x", "y", "z", "w")):
        return float(q.x), float(q.y), float(q.z), float(q.w)
    x, y, z, w = (float(v) for v in q)
    return x, y, z, w


def quaternion_to_yaw(q: Any) -> float:
    """Yaw in (-pi, pi] of an (x, y, z, w) quaternion (the z of a z-y-x Euler decomposition)."""
    x, y, z, w = _xyzw(q)
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def wxyz_to_yaw(quaternion_wxyz: Any) -> float:
    """Yaw of a SAPIEN (w, x, y, z) quaternion: ``quaternion_to_yaw`` after reordering."""
    return quaternion_to_yaw(wxyz_to_xyzw(quaternion_wxyz))


def quaternion_angle_deg(q0: Any, q1: Any) -> float:
    """Angle (degrees) of the rotation between two quaternions given in the same order (either)."""
    a, b = np.asarray(q0, dtype=float), np.asarray(q1, dtype=float)
    d = abs(float(np.dot(a, b)) / (np.linalg.norm(a) * np.linalg.norm(b)))
    return float(np.degrees(2.0 * np.arccos(min(1.0, d))))


def _normalized(q: Any) -> Quaternion:
    x, y, z, w = _xyzw(q)
    norm = math.sqrt(x * x + y * y + z * z + w * w)
    if not math.isfinite(norm) or norm < 1e-12:
        raise ValueError(f"quaternion must be finite and non-zero, got {(x, y, z, w)}")
    return (x / norm, y / norm, z / norm, w / norm)


def _reorder(q: Any, order: list[int]) -> Any:
    arr = np.asarray(q, dtype=np.float64)
    if arr.shape[-1:] != (4,):
        raise ValueError(f"quaternions must have a last axis of 4, got shape {arr.shape}")
    out = arr[..., order]
    if out.ndim == 1:
        return tuple(float(v) for v in out)
    return out


def wxyz_to_xyzw(q: Any) -> Any:
    """SAPIEN (w, x, y, z) -> ROS (x, y, z, w); a single quaternion gives a tuple, (N, 4) an array."""
    return _reorder(q, [1, 2, 3, 0])


def xyzw_to_wxyz(q: Any) -> Any:
    """ROS (x, y, z, w) -> SAPIEN (w, x, y, z); a single quaternion gives a tuple, (N, 4) an array."""
    return _reorder(q, [3, 0, 1, 2])


def _position(p: Any) -> tuple[float, float, float]:
    arr = np.asarray(p, dtype=np.float64)
    if arr.shape != (3,) or not np.isfinite(arr).all():
        raise ValueError(f"position must be 3 finite numbers, got {p!r}")
    return float(arr[0]), float(arr[1]), float(arr[2])


def _orientation(quaternion_xyzw: Any, yaw: float | None) -> Quaternion:
    if quaternion_xyzw is not None and yaw is not None:
        raise ValueError("give either quaternion_xyzw or yaw, not both")
    if yaw is not None:
        if not math.isfinite(float(yaw)):
            raise ValueError(f"yaw must be finite, got {yaw!r}")
        return yaw_to_quaternion(yaw)
    if quaternion_xyzw is None:
        return (0.0, 0.0, 0.0, 1.0)
    return _normalized(quaternion_xyzw)


def pose_stamped(
    position: Any,
    quaternion_xyzw: Any = None,
    *,
    yaw: float | None = None,
    frame_id: str = BOX_FRAME,
    stamp: StampLike = None,
) -> PoseStamped:
    """PoseStamped from a position and either an (x, y, z, w) quaternion or a yaw (identity if neither).

    The quaternion is normalised, since consumers (RViz, TF) reject or misdraw non-unit ones.
    """
    from geometry_msgs.msg import Point, Pose, PoseStamped
    from geometry_msgs.msg import Quaternion as QuaternionMsg
    from std_msgs.msg import Header

    x, y, z = _position(position)
    qx, qy, qz, qw = _orientation(quaternion_xyzw, yaw)
    return PoseStamped(
        header=Header(frame_id=frame_id, stamp=to_time_msg(stamp)),
        pose=Pose(position=Point(x=x, y=y, z=z), orientation=QuaternionMsg(x=qx, y=qy, z=qz, w=qw)),
    )


def pose_stamped_to_xyz_yaw(msg: PoseStamped) -> tuple[np.ndarray, float, str]:
    """(position (3,) float64, yaw, frame_id): what a planar placement needs from a PoseStamped."""
    p = msg.pose.position
    return (
        np.array([p.x, p.y, p.z], dtype=np.float64),
        quaternion_to_yaw(msg.pose.orientation),
        msg.header.frame_id,
    )


def pose_array(
    positions: Any,
    frame_id: str = BOX_FRAME,
    stamp: StampLike = None,
    *,
    quaternions_xyzw: Any = None,
    yaws: Sequence[float] | np.ndarray | None = None,
) -> PoseArray:
    """PoseArray from (N, 3) positions with (N, 4) quaternions, N yaws, or identity orientations."""
    from geometry_msgs.msg import Point, Pose, PoseArray
    from geometry_msgs.msg import Quaternion as QuaternionMsg
    from std_msgs.msg import Header

    pos = np.asarray(positions, dtype=np.float64)
    if pos.size == 0:
        pos = pos.reshape(0, 3)
    if pos.ndim != 2 or pos.shape[1] != 3 or not np.isfinite(pos).all():
        raise ValueError(f"positions must be finite with shape (N, 3), got shape {pos.shape}")
    n = pos.shape[0]
    if quaternions_xyzw is not None and yaws is not None:
        raise ValueError("give either quaternions_xyzw or yaws, not both")
    if yaws is not None:
        half = 0.5 * np.asarray(yaws, dtype=np.float64).reshape(-1)
        if half.shape != (n,) or not np.isfinite(half).all():
            raise ValueError(f"yaws must be {n} finite numbers")
        quats = np.zeros((n, 4))
        quats[:, 2], quats[:, 3] = np.sin(half), np.cos(half)
    elif quaternions_xyzw is not None:
        quats = np.asarray(quaternions_xyzw, dtype=np.float64).reshape(-1, 4)
        if quats.shape != (n, 4):
            raise ValueError(f"quaternions_xyzw must have shape ({n}, 4), got {quats.shape}")
        norms = np.linalg.norm(quats, axis=1, keepdims=True)
        if not (np.isfinite(norms).all() and (norms > 1e-12).all()):
            raise ValueError("quaternions must be finite and non-zero")
        quats = quats / norms
    else:
        quats = np.tile([0.0, 0.0, 0.0, 1.0], (n, 1))
    poses = [
        Pose(
            position=Point(x=float(p[0]), y=float(p[1]), z=float(p[2])),
            orientation=QuaternionMsg(x=float(q[0]), y=float(q[1]), z=float(q[2]), w=float(q[3])),
        )
        for p, q in zip(pos, quats)
    ]
    return PoseArray(header=Header(frame_id=frame_id, stamp=to_time_msg(stamp)), poses=poses)


def pose_array_to_numpy(msg: PoseArray) -> tuple[np.ndarray, np.ndarray, str]:
    """(positions (N, 3), quaternions_xyzw (N, 4), frame_id) of a PoseArray; yaws via quaternion_to_yaw."""
    n = len(msg.poses)
    pos = np.empty((n, 3), dtype=np.float64)
    quats = np.empty((n, 4), dtype=np.float64)
    for i, pose in enumerate(msg.poses):
        p, q = pose.position, pose.orientation
        pos[i] = (p.x, p.y, p.z)
        quats[i] = (q.x, q.y, q.z, q.w)
    return pos, quats, msg.header.frame_id
