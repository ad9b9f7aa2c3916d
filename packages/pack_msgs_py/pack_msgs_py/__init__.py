"""Interface contract of the packing cell: names, QoS, PointCloud2/pose codecs, JSON payloads.

Importing the package needs no ROS installation: ROS message classes and rclpy are imported
inside the functions that build or read messages, so the numeric codecs and payloads can be used
(and tested) anywhere.
"""

from __future__ import annotations

from .names import (
    BEST_PLACEMENT_TOPIC,
    BOX_FRAME,
    CAMERA_OPTICAL_FRAME,
    HEATMAP_TOPIC,
    ITEM_CLOUD_TOPIC,
    ORDER_TOPIC,
    PACK_RESULT_TOPIC,
    PLACE_COMMAND_TOPIC,
    PLACE_RESULT_TOPIC,
    REALSENSE_CLOUD_TOPIC,
    RESET_TOPIC,
    SCENE_CLOUD_TOPIC,
    SCENE_STATE_TOPIC,
    TOP_K_TOPIC,
    WORLD_FRAME,
)
from .payloads import (
    Order,
    Payload,
    PayloadError,
    PlacementCommand,
    PlacementResult,
    SceneItemState,
    SceneState,
    from_string_msg,
    parse_payload,
    to_string_msg,
)
from .pointcloud2 import (
    Cloud,
    CloudFormatError,
    FieldSpec,
    cloud_to_msg,
    decode_cloud,
    encode_cloud,
    msg_to_cloud,
    pack_rgb,
    unpack_rgb,
)
from .poses import (
    pose_array,
    pose_array_to_numpy,
    pose_stamped,
    pose_stamped_to_xyz_yaw,
    quaternion_to_yaw,
    wxyz_to_xyzw,
    xyzw_to_wxyz,
    yaw_to_quaternion,
)
from .qos import cloud_subscription_qos, latched_qos, reliability_from_string, sensor_data_qos

__version__ = "0.1.0"

__all__ = [
    "BEST_PLACEMENT_TOPIC",
    "BOX_FRAME",
    "CAMERA_OPTICAL_FRAME",
    "HEATMAP_TOPIC",
    "ITEM_CLOUD_TOPIC",
    "ORDER_TOPIC",
    "PACK_RESULT_TOPIC",
    "PLACE_COMMAND_TOPIC",
    "PLACE_RESULT_TOPIC",
    "REALSENSE_CLOUD_TOPIC",
    "RESET_TOPIC",
    "SCENE_CLOUD_TOPIC",
    "SCENE_STATE_TOPIC",
    "TOP_K_TOPIC",
    "WORLD_FRAME",
    "Cloud",
    "CloudFormatError",
    "FieldSpec",
    "Order",
    "Payload",
    "PayloadError",
    "PlacementCommand",
    "PlacementResult",
    "SceneItemState",
    "SceneState",
    "cloud_subscription_qos",
    "cloud_to_msg",
    "decode_cloud",
    "encode_cloud",
    "from_string_msg",
    "latched_qos",
    "msg_to_cloud",
    "pack_rgb",
    "parse_payload",
    "pose_array",
    "pose_array_to_numpy",
    "pose_stamped",
    "pose_stamped_to_xyz_yaw",
    "quaternion_to_yaw",
    "reliability_from_string",
    "sensor_data_qos",
    "to_string_msg",
    "unpack_rgb",
    "wxyz_to_xyzw",
    "xyzw_to_wxyz",
    "yaw_to_quaternion",
]
