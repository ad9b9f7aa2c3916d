"""camera_node over real DDS: a RealSense recording and a live best-effort driver topic become the
box-frame scene cloud on /pack/scene/cloud; a broken driver cloud is skipped, not fatal."""

from __future__ import annotations

import array
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import PointCloud2, PointField

from pack_msgs_py import REALSENSE_CLOUD_TOPIC, SCENE_CLOUD_TOPIC, latched_qos, msg_to_cloud
from pack_perception.bags import REALSENSE_FRAME, realsense_layout
from pack_perception.conditioning import DEFAULT_CAMERA_POSITION, DEFAULT_CAMERA_RPY_DEG, pose_matrix

if TYPE_CHECKING:
    from cell_helpers import Cell, Listener

pytest_plugins = ("cell_helpers",)


def _check_scene_cloud(msg: PointCloud2, n: int = 10000) -> None:
    cloud = msg_to_cloud(msg, require_rgb=True)
    assert msg.header.frame_id == "box" and len(cloud) == n
    assert np.abs(cloud.xyz[:, :2]).max() < 0.2 and cloud.xyz[:, 2].min() > -0.011
    assert cloud.rgb is not None and cloud.rgb.std() > 1.0


def test_camera_node_replays_a_realsense_recording_and_finds_the_box(
    cell: Cell, listener: Listener, tmp_path: Path
) -> None:
    from pack_perception.realsense_bag import write_realsense_bag
    from pack_perception.sim_recording import SensorNoise, pixel_index_intrinsics, sensor_images
    from pack_sim.camera import CameraConfig
    from pack_sim.packing_sim import PackingSim

    camera = CameraConfig(width=320, height=240, fx=210.0, fy=210.0)  # all four wall tops in view
    sim = PackingSim(camera=camera, n_points=1000)
    sim.reset(seed=3, items=["cracker_box", "orange"])
    frame = sim.observe().frame
    rng = np.random.default_rng(0)
    frames = [(10**18 + k * 33_000_000, *sensor_images(frame, SensorNoise(), rng)) for k in range(2)]
    k = pixel_index_intrinsics(camera.intrinsic_matrix())
    bag = write_realsense_bag(tmp_path / "box.bag", frames, k, k)

    scenes = listener.collect(PointCloud2, SCENE_CLOUD_TOPIC, latched_qos())
    node = cell.start(
        "pack_perception.camera_node",
        source="realsense_bag",
        bag_path=str(bag),
        bag_rate_hz=4.0,
        bag_loop=True,
        box_frame="detect",
    )
    # Latched, depth 1: a late match gets only the newest cloud, so wait for one after two replays.
    assert listener.spin_until(lambda: "cloud 2:" in cell.log(node) and bool(scenes), 60.0), cell.log(node)
    _check_scene_cloud(scenes[-1])
    assert "box found: rim 0.41" in cell.log(node)  # the frame came from the floor and the wall tops
    assert node.stop() == 0 and "Traceback" not in cell.log(node)  # Ctrl-C: a clean exit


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
    assert node.stop() == 0 and "Traceback" not in cell.log(node)
