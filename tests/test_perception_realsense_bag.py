"""RealSense recordings without the SDK: the pure-Python reader and the ROS 1 writer in the SDK's layout.

The SDK's side (its recorder, its playback, the two readers agreeing) is in
test_perception_realsense_sdk.py; here are the parts that need no librealsense.
"""

from __future__ import annotations

import sqlite3
from pathlib import Path

import numpy as np
import pytest

from pack_perception.bags import BagError
from pack_perception.realsense_bag import (
    Intrinsics,
    colour_points,
    deproject,
    distortion_model,
    is_realsense_recording,
    occluded_from_color,
    open_recording,
    pair_nearest,
    read_realsense_bag,
    write_realsense_bag,
)
from pack_perception.realsense_reader import read_recording

K = np.array([[300.0, 0, 79.5], [0, 300.0, 59.5], [0, 0, 1]])


def _plane(depth_mm: int = 700) -> tuple[np.ndarray, np.ndarray]:
    depth = np.full((120, 160), depth_mm, np.uint16)
    depth[:10] = 0  # no depth in the top rows
    color = np.zeros((120, 160, 3), np.uint8)
    color[:, :80] = (200, 30, 30)  # left half red, right half blue
    color[:, 80:] = (30, 30, 200)
    return depth, color


def test_deprojection_puts_the_principal_point_on_the_optical_axis() -> None:
    depth = np.zeros((120, 160), np.uint16)
    depth[60, 80] = 1000
    xyz, index = deproject(depth, np.array([[300.0, 0, 80], [0, 300.0, 60], [0, 0, 1]]), 0.001)
    np.testing.assert_allclose(xyz, [[0.0, 0.0, 1.0]])
    assert index.tolist() == [60 * 160 + 80]


def test_colours_follow_the_extrinsics_between_depth_and_colour_cameras() -> None:
    xyz = np.array([[-0.05, 0.0, 0.7], [0.05, 0.0, 0.7]])
    color = np.zeros((120, 160, 3), np.uint8)
    color[:, :80], color[:, 80:] = (255, 0, 0), (0, 0, 255)
    same, ok = colour_points(xyz, color, K, np.eye(4))
    assert ok.all() and same.tolist() == [[255, 0, 0], [0, 0, 255]]
    shifted = np.eye(4)
    shifted[0, 3] = 0.1  # the colour camera sees every point 0.1 m further right
    moved, ok = colour_points(xyz, color, K, shifted)
    assert ok.all() and moved.tolist() == [[0, 0, 255], [0, 0, 255]]


def test_distortion_models_go_by_the_sdks_names() -> None:
    assert distortion_model("plumb_bob") == "Brown Conrady"
    assert distortion_model("inverse_brown_conrady") == "Inverse Brown Conrady"  # pyrealsense2's enum name
    assert Intrinsics(4, 3, 1, 1, 1, 1, "Kannala Brandt4").model == "Kannala Brandt4"
    with pytest.raises(BagError, match="unknown distortion model 'rational_polynomial'"):
        distortion_model("rational_polynomial")


def test_depth_frames_pair_with_the_nearest_colour_frame_even_out_of_step() -> None:
    # The SDK hands each stream over from its own thread: colour may run ahead of depth, or behind.
    ahead = [("color", 0, "c0"), ("color", 33, "c1"), ("color", 66, "c2"), ("depth", 1, "d0"),
             ("depth", 34, "d1"), ("depth", 67, "d2"), ("depth", 100, "d3")]  # fmt: skip
    assert list(pair_nearest(ahead, True)) == [("d0", "c0"), ("d1", "c1"), ("d2", "c2"), ("d3", "c2")]
    behind = [("depth", 10, "d0"), ("depth", 20, "d1"), ("color", 9, "c0"), ("color", 21, "c1")]
    assert list(pair_nearest(behind, True)) == [("d0", "c0"), ("d1", "c1")]
    assert list(pair_nearest([("depth", 5, "d"), ("color", 5, "c")], False)) == [("d", None)]


def test_points_hidden_from_the_colour_camera_are_removed() -> None:
    # One depth row: a near object (columns 4-6) shifts further in the colour image than the
    # background, so the background just right of it falls behind in colour columns: hidden.
    u = np.array([0.0, 1, 2, 3, 7, 8, 9, 5.5, 6, 6.5, 11, 12], float)  # colour columns, left to right
    uv = np.column_stack([u, np.zeros_like(u)])
    valid = np.ones(len(u), bool)
    valid[2] = False  # no depth: neither counted nor removed
    removed = occluded_from_color(uv, valid, (1, len(u)))
    # 5.5, 6 and 6.5 lie behind 9 (occluded), 11 is the next valid pixel after them (the SDK dilates).
    assert np.flatnonzero(removed).tolist() == [7, 8, 9, 10]


def test_recording_round_trip(tmp_path: Path) -> None:
    depth, color = _plane()
    frames = [(10**18 + k * 33_000_000, depth, color) for k in range(3)]
    bag = write_realsense_bag(tmp_path / "rec.bag", frames, K, K, depth_units=0.001)
    read = list(read_realsense_bag(bag))
    assert [f.timestamp_ns for f in read] == [t for t, _, _ in frames]
    assert [f.frame_number for f in read] == [0, 1, 2]
    f = read[0]
    assert f.received_points == 160 * 120 and len(f.xyz) == 110 * 160  # zero depth is no point
    np.testing.assert_allclose(f.xyz[:, 2], 0.7, atol=1e-6)
    left = f.xyz[:, 0] < -0.002
    assert (f.rgb[left] == (200, 30, 30)).all() and (f.rgb[f.xyz[:, 0] > 0.002] == (30, 30, 200)).all()
    with pytest.raises(BagError, match="never overwritten"):
        write_realsense_bag(bag, frames, K, K)


def test_the_writer_uses_the_sdks_layout(tmp_path: Path) -> None:
    """Topics, types and message definitions as librealsense's recorder writes them (file version 4),
    intrinsics with their distortion model, extrinsics as the group reference -> stream transform."""
    from rosbags.rosbag1 import Reader

    depth, color = _plane()
    d_intr = Intrinsics(
        160, 120, 300.0, 301.0, 79.5, 59.5, "Inverse Brown Conrady", (0.1, -0.05, 0.001, 0.002, 0.01)
    )
    pose = np.eye(4)
    pose[:3, 3] = (-0.015, 0.001, 0.0)  # the colour camera 15 mm to the left of the depth camera
    bag = write_realsense_bag(tmp_path / "rec.bag", [(10**18, depth, color)], d_intr, K, 0.0001, pose)
    with Reader(bag) as reader:
        types = {c.topic: (c.msgtype, c.digest) for c in reader.connections}
    assert types["/file_version"][0] == "std_msgs/msg/UInt32"
    assert types["/device_0/sensor_0/Depth_0/info"] == (
        "realsense_msgs/msg/StreamInfo",
        "311d7e24eac31bb87271d041bf70ff7d",
    )
    assert types["/device_0/sensor_0/Depth_0/image/data"][1] == "060021388200f6f0f447d0fcd9c64743"
    assert types["/device_0/sensor_0/option/Depth_Units/value"][0] == "std_msgs/msg/Float32"
    assert types["/device_0/sensor_1/Color_0/tf/0"][0] == "geometry_msgs/msg/Transform"
    rec = open_recording(bag)
    try:
        s = rec.setup
        assert s.depth == Intrinsics(160, 120, 300.0, 301.0, 79.5, 59.5, "Inverse Brown Conrady",
                                     (0.1, -0.05, 0.001, 0.002, 0.01))  # fmt: skip
        assert s.depth_units == pytest.approx(0.0001)
        np.testing.assert_allclose(s.color_from_depth[:3, 3], (0.015, -0.001, 0.0), atol=1e-7)
    finally:
        rec.close()
    assert is_realsense_recording(bag) and not is_realsense_recording(tmp_path)


def test_bad_recordings_are_named(tmp_path: Path) -> None:
    with pytest.raises(BagError, match="does not exist"):
        list(read_realsense_bag(tmp_path / "none.bag"))
    with pytest.raises(BagError, match="a folder"):
        list(read_realsense_bag(tmp_path))
    junk = tmp_path / "junk.bag"
    junk.write_bytes(b"#ROSBAG V2.0\n" + b"\x00" * 64)
    with pytest.raises(BagError, match="cannot read RealSense recording"):
        list(read_realsense_bag(junk))
    text = tmp_path / "notes.db3"
    text.write_text("not a recording")
    with pytest.raises(BagError, match="neither a ROS 1 bag nor a .db3"):
        list(read_realsense_bag(text))
    other = tmp_path / "other.db3"  # a sqlite file of something else: no depth stream
    with sqlite3.connect(other) as db:
        db.execute("CREATE TABLE topics(id INTEGER PRIMARY KEY, name TEXT, type TEXT)")
        db.execute("INSERT INTO topics VALUES (1, '/chatter', 'std_msgs/msg/String')")
    with pytest.raises(BagError, match="has no depth stream.*chatter"):
        list(read_realsense_bag(other))
    with pytest.raises(BagError, match="reader must be one of"):
        read_recording(junk, reader="opencv")
