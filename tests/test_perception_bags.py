"""ROS 2 bags of PointCloud2: realsense layout, sqlite3 and MCAP round trips, clear errors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from pack_msgs_py.pointcloud2 import decode_cloud
from pack_perception.bags import BagError, bag_topics, read_cloud_bag, realsense_layout, write_cloud_bag

TOPIC = "/camera/camera/depth/color/points"


def _cloud(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    return rng.uniform(-1, 1, (n, 3)).astype(np.float32), rng.integers(0, 256, (n, 3), dtype=np.uint8)


def test_realsense_layout_puts_rgb_at_16_with_point_step_20() -> None:
    xyz, rgb = _cloud(50)
    fields, step, data = realsense_layout(xyz, rgb)
    assert step == 20 and len(data) == 50 * 20
    assert [(f.name, f.offset) for f in fields] == [("x", 0), ("y", 4), ("z", 8), ("rgb", 16)]
    c = decode_cloud(fields, step, step * 50, 1, 50, False, data)
    np.testing.assert_array_equal(c.xyz, xyz)
    np.testing.assert_array_equal(c.rgb, rgb)


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_bag_round_trip_keeps_points_order_and_stamps(tmp_path: Path, storage: str) -> None:
    clouds = [(10**18 + k * 10**8, *_cloud(300 + k, seed=k)) for k in range(3)]
    clouds[1][1][:10] = np.nan  # a driver's invalid points
    bag = write_cloud_bag(tmp_path / "bag", TOPIC, clouds, storage=storage)
    assert bag_topics(bag) == {TOPIC: "sensor_msgs/msg/PointCloud2"}
    read = list(read_cloud_bag(bag, TOPIC))
    assert [r.timestamp_ns for r in read] == [c[0] for c in clouds]
    assert [r.received_points for r in read] == [300, 301, 302]
    assert len(read[1].cloud) == 301 - 10  # non-finite points are dropped by the decoder
    np.testing.assert_array_equal(read[2].cloud.xyz, clouds[2][1])
    np.testing.assert_array_equal(read[2].cloud.rgb, clouds[2][2])
    assert read[0].cloud.frame_id == "camera_depth_optical_frame"


def test_bag_errors_name_the_problem(tmp_path: Path) -> None:
    with pytest.raises(BagError, match="does not exist"):
        list(read_cloud_bag(tmp_path / "missing", TOPIC))
    bag = write_cloud_bag(tmp_path / "bag", TOPIC, [(1, *_cloud(10))])
    with pytest.raises(BagError, match="no topic '/points'.*depth/color/points"):
        list(read_cloud_bag(bag, "/points"))
    broken = tmp_path / "broken"
    broken.mkdir()
    (broken / "metadata.yaml").write_text("rosbag2_bagfile_information: {version: 9, storage_identifier: x")
    with pytest.raises(BagError, match="cannot read bag"):
        list(read_cloud_bag(broken, TOPIC))
    with pytest.raises(BagError, match="storage"):
        write_cloud_bag(tmp_path / "other", TOPIC, [], storage="zip")


def test_record_sim_bag_writes_a_noisy_realsense_recording(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    from pack_perception.cli.record_sim_bag import main

    out = tmp_path / "sim_bag"
    args = ["--items", "sugar_box", "--frames", "2", "--width", "160", "--height", "120", "--fx", "154",
            "--fy", "154", "--out", str(out)]  # fmt: skip
    assert main(args) == 0
    summary = json.loads(capsys.readouterr().out)
    read = list(read_cloud_bag(out, TOPIC))
    assert len(read) == 2 and summary["frames"] == 2
    a, b = read[0].cloud.xyz, read[1].cloud.xyz
    assert len(a) > 0.9 * 160 * 120 and not np.array_equal(a[:100], b[:100])  # fresh noise per frame
    assert 0.4 < np.median(a[:, 2]) < 0.8  # depths of the box floor and items below the camera
    assert main(args) == 2  # never overwrites an existing bag
    assert "already exists" in capsys.readouterr().err
