"""librealsense .bag recordings: written in the RealSense Viewer's layout, read back as clouds."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from pack_perception.bags import BagError
from pack_perception.realsense_bag import colour_points, deproject, read_realsense_bag, write_realsense_bag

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


def test_recording_round_trip(tmp_path: Path) -> None:
    depth, color = _plane()
    frames = [(10**18 + k * 33_000_000, depth, color) for k in range(3)]
    bag = write_realsense_bag(tmp_path / "rec.bag", frames, K, K, depth_units=0.001)
    read = list(read_realsense_bag(bag))
    assert [f.timestamp_ns for f in read] == [t for t, _, _ in frames]
    f = read[0]
    assert f.received_points == 160 * 120 and len(f.xyz) == 110 * 160  # zero depth is no point
    np.testing.assert_allclose(f.xyz[:, 2], 0.7, atol=1e-6)
    left = f.xyz[:, 0] < -0.002
    assert (f.rgb[left] == (200, 30, 30)).all() and (f.rgb[f.xyz[:, 0] > 0.002] == (30, 30, 200)).all()
    with pytest.raises(BagError, match="never overwritten"):
        write_realsense_bag(bag, frames, K, K)


def test_bad_recordings_are_named(tmp_path: Path) -> None:
    with pytest.raises(BagError, match="does not exist"):
        list(read_realsense_bag(tmp_path / "none.bag"))
    junk = tmp_path / "junk.bag"
    junk.write_bytes(b"#ROSBAG V2.0\n" + b"\x00" * 64)
    with pytest.raises(BagError, match="cannot read RealSense recording"):
        list(read_realsense_bag(junk))
