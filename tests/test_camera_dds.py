"""camera_node over real DDS: RealSense recordings (written by the RealSense SDK's recorder, and in
its ROS 1 layout) drive camera_node and the affordance node into a heatmap of the box; a live
best-effort driver topic becomes the box-frame scene cloud; a broken driver cloud is skipped."""

from __future__ import annotations

import array
import os
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import PointCloud2, PointField

from pack_msgs_py import (
    HEATMAP_TOPIC,
    ITEM_CLOUD_TOPIC,
    ITEM_FRAME,
    REALSENSE_CLOUD_TOPIC,
    SCENE_CLOUD_TOPIC,
    cloud_to_msg,
    latched_qos,
    msg_to_cloud,
)
from pack_perception.bags import REALSENSE_FRAME, realsense_layout
from pack_perception.conditioning import DEFAULT_CAMERA_POSITION, DEFAULT_CAMERA_RPY_DEG, pose_matrix

if TYPE_CHECKING:
    from cell_helpers import Cell, Listener

DDS_DOMAIN_ID = 90 + os.getpid() % 10  # 90..99: free between the cell (20..89) and test_msgs_dds (100..200)
pytest_plugins = ("cell_helpers",)  # the cell, cell_env and listener fixtures, on DDS_DOMAIN_ID


def _check_scene_cloud(msg: PointCloud2, n: int = 10000) -> None:
    cloud = msg_to_cloud(msg, require_rgb=True)
    assert msg.header.frame_id == "box" and len(cloud) == n
    assert np.abs(cloud.xyz[:, :2]).max() < 0.2 and cloud.xyz[:, 2].min() > -0.011
    assert cloud.rgb is not None and cloud.rgb.std() > 1.0


def test_sdk_recordings_of_a_box_drive_camera_node_to_a_heatmap(
    cell: Cell, listener: Listener, tmp_path: Path
) -> None:
    """A .db3 from the SDK's recorder (played by the SDK, the box found in it) and a ROS 1 .bag in the
    SDK's layout (read by the pure-Python reader, the camera pose configured), one after the other,
    each through camera_node (its own process) into the affordance node's heatmap, over DDS."""
    from test_perception_realsense_sdk import (
        BLOCKS,
        COLOR,
        DEPTH,
        DEPTH_FROM_COLOR,
        _assert_box_geometry,
        _box_frames,
    )

    from pack_perception.realsense_bag import write_realsense_bag
    from pack_perception.realsense_sdk import write_sdk_recording
    from pack_sim.assets.item_cloud import item_cloud

    db3 = write_sdk_recording(tmp_path / "box.db3", _box_frames(2), DEPTH, COLOR, 0.001, DEPTH_FROM_COLOR)
    bag = write_realsense_bag(
        tmp_path / "box.bag", _box_frames(2, seed=5), DEPTH, COLOR, 0.001, DEPTH_FROM_COLOR
    )

    heatmaps = listener.collect(PointCloud2, HEATMAP_TOPIC, latched_qos())
    item_pub = listener.main.create_publisher(PointCloud2, ITEM_CLOUD_TOPIC, latched_qos())
    affordance = cell.start("pack_affordance.affordance_node", item_must_follow_scene=False)
    item = item_cloud("orange", 2000)
    item_pub.publish(
        cloud_to_msg(item.xyz, item.rgb, frame_id=ITEM_FRAME, stamp=listener.main.get_clock().now())
    )

    def heatmap_after(node: object, since_ns: int, floor_tol: float) -> np.ndarray:
        """The first heatmap of a scene cloud this node published (stamped after ``since_ns``)."""

        def fresh() -> list:
            return [h for h in heatmaps if h.header.stamp.sec * 10**9 + h.header.stamp.nanosec > since_ns]

        ok = listener.spin_until(lambda: bool(fresh()) and "cloud 1:" in cell.log(node), 120.0)
        assert ok, cell.log(node) + cell.log(affordance)
        cloud = msg_to_cloud(fresh()[0], fields=("affordance", "yaw"))
        scores = cloud.fields["affordance"]
        assert cloud.frame_id == "box" and len(cloud) == 10000 and cloud.rgb is not None
        assert np.isfinite(scores).all() and scores.std() > 0.01
        _assert_box_geometry(cloud.xyz, floor_tol)  # floor at 0, block tops 0.10 / 0.16 m above it
        red = np.all(np.abs(cloud.xyz[:, :2] - BLOCKS[0].center_xy) < 0.03, axis=1)
        assert np.abs(np.median(cloud.rgb[red], axis=0) - BLOCKS[0].color).max() < 8
        return cloud.xyz

    now_ns = listener.main.get_clock().now().nanoseconds
    sdk_node = cell.start(
        "pack_perception.camera_node",
        name="camera_sdk",
        source="realsense_bag",
        bag_path=str(db3),
        realsense_reader="sdk",
        box_frame="detect",
    )
    heatmap_after(sdk_node, now_ns, floor_tol=0.005)  # the box frame as detected
    log = cell.log(sdk_node)
    assert "RealSense SDK 2.59" in log and "box found: rim 0.4" in log, log  # the wall tops, 0.41 m
    # Ctrl-C: a clean exit
    assert sdk_node.stop() == 0 and "Traceback" not in cell.log(sdk_node), cell.log(sdk_node)[-4000:]

    now_ns = listener.main.get_clock().now().nanoseconds
    python_node = cell.start(
        "pack_perception.camera_node",
        name="camera_python",
        source="realsense_bag",
        bag_path=str(bag),
        realsense_reader="python",
    )
    heatmap_after(python_node, now_ns, floor_tol=0.002)  # as configured
    assert "pure-Python reader" in cell.log(python_node)
    assert python_node.stop() == 0 and "Traceback" not in cell.log(python_node), cell.log(python_node)[-4000:]
    assert "NaN" not in cell.log(affordance)


def test_camera_node_names_a_realsense_recording_given_as_a_ros2_bag(cell: Cell, tmp_path: Path) -> None:
    from test_perception_realsense_sdk import COLOR, DEPTH, _box_frames

    from pack_perception.realsense_sdk import write_sdk_recording

    db3 = write_sdk_recording(tmp_path / "box.db3", _box_frames(1), DEPTH, COLOR)
    node = cell.start("pack_perception.camera_node", source="bag", bag_path=str(db3))
    assert node.proc is not None and node.proc.wait(timeout=60) == 1
    assert "is a RealSense SDK recording, not a ROS 2 bag: use source:=realsense_bag" in cell.log(node)


def _driver_cloud(stamp: object, fields_ok: bool = True) -> PointCloud2:
    """A realsense2_camera-style cloud (rgb at 16, point_step 20) of a box floor seen from above."""
    rng = np.random.default_rng(1)
    n = 20000
    box = np.column_stack([rng.uniform(-0.3, 0.3, (n, 2)), np.zeros(n)])  # floor and table around it
    box[:, 2] = np.where(np.abs(box[:, :2]).max(axis=1) < 0.2, 0.0, -0.005)
    optical_from_box = np.linalg.inv(pose_matrix(DEFAULT_CAMERA_POSITION, DEFAULT_CAMERA_RPY_DEG))
    xyz = (box @ optical_from_box[:3, :3].T + optical_from_box[:3, 3]).astype(np.float32)
    rgb = rng.integers(0, 256, (n, 3), dtype=np.uint8)
    fields, step, data = realsense_layout(xyz, rgb)
    msg = PointCloud2()
    msg.header.frame_id, msg.header.stamp = REALSENSE_FRAME, stamp
    msg.height, msg.width, msg.point_step, msg.row_step = 1, n, step, step * n
    names = [f.name for f in fields] if fields_ok else ["x", "y", "depth", "rgb"]  # no z: broken
    msg.fields = [
        PointField(name=nm, offset=f.offset, datatype=f.datatype, count=1) for nm, f in zip(names, fields)
    ]
    msg.is_bigendian, msg.is_dense = False, True
    msg.data = array.array("B", data)
    return msg


def test_camera_node_conditions_a_live_best_effort_driver_topic(cell: Cell, listener: Listener) -> None:
    driver = listener.main.create_publisher(
        PointCloud2, REALSENSE_CLOUD_TOPIC, QoSProfile(depth=5, reliability=ReliabilityPolicy.BEST_EFFORT)
    )
    scenes = listener.collect(PointCloud2, SCENE_CLOUD_TOPIC, latched_qos())
    node = cell.start("pack_perception.camera_node", source="topic", max_rate_hz=20.0, n_points=5000)
    now = listener.main.get_clock().now
    assert listener.spin_until(lambda: driver.get_subscription_count() > 0, 30.0), cell.log(node)

    broken = _driver_cloud(now().to_msg(), fields_ok=False)
    assert listener.spin_until(
        lambda: "no 'z' field" in cell.log(node), 30.0, each=lambda: driver.publish(broken)
    )
    assert not scenes and node.proc is not None and node.proc.poll() is None

    good = _driver_cloud(now().to_msg())
    assert listener.spin_until(lambda: bool(scenes), 30.0, each=lambda: driver.publish(good)), cell.log(node)
    _check_scene_cloud(scenes[-1], n=5000)
    assert node.stop() == 0 and "Traceback" not in cell.log(node), cell.log(node)[-4000:]
