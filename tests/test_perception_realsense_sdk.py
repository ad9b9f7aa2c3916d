"""RealSense recordings through the RealSense SDK itself (pyrealsense2, pinned in requirements.txt).

Every recording here is written by the SDK (an rs.software_device streaming a ray-cast box with
known geometry into rs.recorder) or in the SDK's own ROS 1 layout, and read back by the SDK's
playback; the pure-Python reader must give the same clouds, and the conditioned cloud must show the
box: the floor at z = 0, the block tops at their heights, the wall-top rectangle at the box size.
"""

from __future__ import annotations

import json
import os
import shutil
import sqlite3
import subprocess
import sys
from dataclasses import astuple
from pathlib import Path

import numpy as np
import pytest

from pack_msgs_py.box import BoxSpec
from pack_perception.bags import BagError
from pack_perception.box_detection import detect_box_frame
from pack_perception.conditioning import (
    DEFAULT_CAMERA_POSITION,
    DEFAULT_CAMERA_RPY_DEG,
    ConditioningConfig,
    condition_cloud,
    pose_matrix,
)
from pack_perception.realsense_bag import Intrinsics, RealSenseFrame, write_realsense_bag
from pack_perception.realsense_reader import read_recording
from pack_perception.realsense_sdk import SdkPlayback, sdk_version, write_sdk_recording
from pack_perception.sim_recording import Block, box_scene_frames

BOX = BoxSpec()
BLOCKS = (
    Block((0.06, -0.05), (0.12, 0.08, 0.10), (200, 40, 40)),
    Block((-0.08, 0.09), (0.07, 0.07, 0.16), (40, 60, 200)),
)
DEPTH = Intrinsics(424, 240, 210.0, 210.0, 211.5, 119.5)  # a D4xx depth mode: rectified, zero coefficients
COLOR = Intrinsics(424, 240, 215.0, 215.5, 212.3, 120.4, "Inverse Brown Conrady")  # as D435 colour reports
BOX_FROM_DEPTH = pose_matrix(DEFAULT_CAMERA_POSITION, DEFAULT_CAMERA_RPY_DEG)  # 0.75 m above the floor
DEPTH_FROM_COLOR = np.eye(4)
DEPTH_FROM_COLOR[:3, 3] = (0.015, 0.0002, 0.0003)  # the colour camera 15 mm beside the depth camera
SDK_255 = "pyrealsense2==2.55.1.6486"  # its recorder writes ROS 1 .bag (as up to 2.57; 2.58 on: .db3)


def _box_frames(frames: int = 2, seed: int = 0) -> list[tuple[int, np.ndarray, np.ndarray]]:
    return box_scene_frames(BOX, BLOCKS, DEPTH, COLOR, BOX_FROM_DEPTH, DEPTH_FROM_COLOR, frames, seed)


def _assert_same_clouds(sdk: list[RealSenseFrame], py: list[RealSenseFrame]) -> dict:
    """The SDK's and the pure-Python reader's frames agree; returns the measured differences."""
    assert len(sdk) == len(py) > 0
    worst = {"xyz_m": 0.0, "rgb_mismatch": 0.0, "stamp_ns": 0}
    for a, b in zip(sdk, py):
        assert a.frame_number == b.frame_number and a.received_points == b.received_points
        assert a.xyz.shape == b.xyz.shape, (a.frame_number, a.xyz.shape, b.xyz.shape)
        assert (a.rgb is None) == (b.rgb is None)
        worst["xyz_m"] = max(worst["xyz_m"], float(np.abs(a.xyz - b.xyz).max()))
        if a.rgb is not None:
            worst["rgb_mismatch"] = max(worst["rgb_mismatch"], float((a.rgb != b.rgb).any(axis=1).mean()))
        worst["stamp_ns"] = max(worst["stamp_ns"], abs(a.timestamp_ns - b.timestamp_ns))
    assert worst["xyz_m"] < 1e-6, worst  # float32 rounding
    assert worst["rgb_mismatch"] < 1e-3, worst  # a colour lookup exactly on a pixel border, rarely
    assert worst["stamp_ns"] < 1000, worst  # the SDK keeps timestamps as double milliseconds
    return worst


def _assert_box_geometry(xyz_box: np.ndarray, floor_tol: float = 0.002) -> None:
    """The conditioned cloud shows the box: the floor at z = 0 (within ``floor_tol``: a detected box
    frame is a few mm off) and each block's top at its height above the floor (within 3 mm)."""
    assert np.abs(xyz_box[:, :2]).max() < BOX.half_x and xyz_box[:, 2].min() > -0.011
    inner, near = [], []
    for b in BLOCKS:
        offset = np.abs(xyz_box[:, :2] - b.center_xy)
        inner.append(np.all(offset < np.array(b.size[:2]) / 2 - 0.01, axis=1))
        near.append(np.all(offset < np.array(b.size[:2]) / 2 + 0.02, axis=1))
    floor = ~np.any(near, axis=0)
    assert floor.sum() > 1000
    floor_z = float(np.median(xyz_box[floor, 2]))
    assert abs(floor_z) < floor_tol, floor_z
    for b, on in zip(BLOCKS, inner):
        assert on.sum() > 100 and abs(np.median(xyz_box[on, 2]) - floor_z - b.top) < 0.003, (b, on.sum())


def _assert_wall_tops(xyz_camera: np.ndarray) -> None:
    """The wall-top rectangle at the box's outer size, the camera pose found within 5 mm."""
    found = detect_box_frame(xyz_camera, BOX, seed=0)
    outer = BOX.inner_x + 2 * BOX.wall
    assert np.allclose(found.rim_size, (outer, outer), atol=0.008), found.rim_size
    assert np.abs(found.box_from_sensor[:3, 3] - BOX_FROM_DEPTH[:3, 3]).max() < 0.005


def test_an_sdk_recording_of_a_box_reads_the_same_both_ways_and_has_its_geometry(tmp_path: Path) -> None:
    db3 = write_sdk_recording(tmp_path / "box.db3", _box_frames(), DEPTH, COLOR, 0.001, DEPTH_FROM_COLOR)
    with sqlite3.connect(db3) as db:  # the SDK's current layout: compressed images, string metadata
        topics = dict(db.execute("SELECT name, type FROM topics"))
    depth_topic = "/device_0/sensor_0/Depth_0/image/data/compressedDepth"
    assert topics[depth_topic] == "sensor_msgs/msg/CompressedImage"
    assert topics["/device_0/sensor_1/Color_0/image/data/compressed"] == "sensor_msgs/msg/CompressedImage"
    assert topics["/device_0/sensor_0/option/Depth_Units/value"] == "std_msgs/msg/String"

    sdk, py = list(read_recording(db3, "sdk")), list(read_recording(db3, "python"))
    worst = _assert_same_clouds(sdk, py)
    print(f"SDK vs pure-Python reader on an SDK .db3: {worst}")
    assert [f.frame_number for f in sdk] == [0, 1] and [f.timestamp_ns // 10**6 for f in sdk] == [
        1_700_000_000_000,
        1_700_000_000_033,
    ]
    config = ConditioningConfig(box=BOX, seed=0)
    a = condition_cloud(sdk[0].xyz, sdk[0].rgb, BOX_FROM_DEPTH, config)
    b = condition_cloud(py[0].xyz, py[0].rgb, BOX_FROM_DEPTH, config)
    _assert_box_geometry(a.xyz)
    _assert_box_geometry(b.xyz)
    assert np.abs(a.xyz - b.xyz).max() < 1e-5  # the same box-frame cloud, point for point
    red = np.all(np.abs(a.xyz[:, :2] - BLOCKS[0].center_xy) < 0.03, axis=1)
    colour = np.median(a.rgb[red], axis=0)
    assert np.abs(colour - BLOCKS[0].color).max() < 6  # coloured through the extrinsics
    _assert_wall_tops(sdk[0].xyz)


def test_the_sdk_plays_our_ros1_bag_frame_for_frame_with_its_distortion_models(tmp_path: Path) -> None:
    """write_realsense_bag's .bag in the SDK's layout: the SDK's playback finds the streams, their
    intrinsics and models, the extrinsics and depth units, and every frame's pixels as written;
    the SDK's and our deprojection / distortion / occlusion handling agree on the cloud."""
    from scipy.spatial.transform import Rotation

    d_intr = Intrinsics(
        212, 120, 105.0, 105.5, 105.5, 59.5, "Inverse Brown Conrady", (0.08, -0.04, 0.001, 0.002, 0.01)
    )
    c_intr = Intrinsics(
        212, 120, 108.0, 108.0, 106.0, 60.0, "Brown Conrady", (0.12, -0.2, 0.002, -0.001, 0.03)
    )
    pose = np.eye(4)
    pose[:3, :3] = Rotation.from_euler("xyz", (0.8, -1.5, 0.4), degrees=True).as_matrix()
    pose[:3, 3] = (0.015, 0.0004, -0.0002)
    frames = box_scene_frames(BOX, BLOCKS, d_intr, c_intr, BOX_FROM_DEPTH, pose, 3, seed=1)
    bag = write_realsense_bag(tmp_path / "ours.bag", frames, d_intr, c_intr, 0.001, pose)

    playback = SdkPlayback(bag)
    assert playback.depth_intrinsics.model == "Inverse Brown Conrady"
    np.testing.assert_allclose(playback.depth_intrinsics.coeffs, d_intr.coeffs, rtol=1e-6)
    np.testing.assert_allclose(playback.color_intrinsics.coeffs, c_intr.coeffs, rtol=1e-6)
    assert playback.color_intrinsics.model == "Brown Conrady" and playback.color_intrinsics.fx == c_intr.fx
    np.testing.assert_allclose(playback.color_from_depth, np.linalg.inv(pose), atol=1e-6)
    assert playback.depth_units == pytest.approx(0.001)
    played = {"depth": [], "color": []}
    for kind, stamp, frame in playback.raw_frames():
        played[kind].append((frame.get_frame_number(), stamp, np.asanyarray(frame.get_data()).copy()))
    for kind, index in (("depth", 1), ("color", 2)):
        assert [n for n, _, _ in played[kind]] == [0, 1, 2], kind  # every frame, none dropped
        for (_, stamp, pixels), written in zip(played[kind], frames):
            assert abs(stamp - written[0]) < 1000 and np.array_equal(pixels, written[index])
    worst = _assert_same_clouds(list(read_recording(bag, "sdk")), list(read_recording(bag, "python")))
    print(f"SDK vs pure-Python reader, distortion models + rotated extrinsics (.bag): {worst}")

    raw_db3 = write_sdk_recording(tmp_path / "raw.db3", frames, d_intr, c_intr, 0.001, pose, compressed=False)
    with sqlite3.connect(raw_db3) as db:
        assert ("sensor_msgs/msg/Image",) in db.execute(
            "SELECT type FROM topics WHERE name LIKE '%Depth_0/image/data'"
        )
    _assert_same_clouds(list(read_recording(raw_db3, "sdk")), list(read_recording(raw_db3, "python")))


@pytest.fixture(scope="session")
def sdk_255(request: pytest.FixtureRequest) -> Path:
    """pyrealsense2 2.55 (its recorder writes ROS 1 .bag, as up to 2.57) in a folder of its own, beside the
    venv's 2.59, installed once into pytest's cache with pip (about 13 MB); skipped without PyPI."""
    target = Path(request.config.cache.mkdir("pyrealsense2-2.55"))
    if not (target / "pyrealsense2").is_dir():
        staging = target.with_name(f"{target.name}.{os.getpid()}")
        res = subprocess.run(
            [sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--target", str(staging), SDK_255],
            capture_output=True,
            text=True,
            timeout=300,
        )
        if res.returncode != 0:
            pytest.skip(f"cannot install {SDK_255} for the SDK-recorded .bag: {res.stderr.strip()[-300:]}")
        try:
            staging.rename(target)  # atomic onto the empty folder; a parallel session may have won
        except OSError:
            shutil.rmtree(staging, ignore_errors=True)
    return target


def test_a_bag_recorded_by_the_sdks_own_recorder_replays_with_both_readers(
    tmp_path: Path, sdk_255: Path
) -> None:
    """A .bag written by rs.recorder itself (2.55, in its own process): the SDK image messages carry
    bytes after the pixels, which a strict ROS 1 reader refused ("message size mismatch")."""
    from rosbags.rosbag1 import Reader
    from rosbags.typesys import Stores, get_typestore

    frames = _box_frames(frames=3, seed=2)
    np.savez(tmp_path / "frames.npz", *[a for f in frames for a in f[1:]], stamps=[f[0] for f in frames])
    script = f"""
import numpy as np, json
from pack_perception.realsense_bag import Intrinsics
from pack_perception.realsense_sdk import sdk_version, write_sdk_recording
z = np.load({str(tmp_path / "frames.npz")!r})
frames = [(int(t), z[f"arr_{{2 * k}}"], z[f"arr_{{2 * k + 1}}"]) for k, t in enumerate(z["stamps"])]
d, c = Intrinsics(*{astuple(DEPTH)!r}), Intrinsics(*{astuple(COLOR)!r})
pose = np.array({DEPTH_FROM_COLOR.tolist()!r})
write_sdk_recording({str(tmp_path / "sdk255.bag")!r}, frames, d, c, 0.001, pose)
print(json.dumps({{"sdk": sdk_version()}}))
"""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(sdk_255), os.environ.get("PYTHONPATH", "")]))
    res = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr[-2000:]
    assert json.loads(res.stdout.splitlines()[-1]) == {"sdk": "2.55.1.6486"}
    bag = tmp_path / "sdk255.bag"
    assert bag.read_bytes()[:12] == b"#ROSBAG V2.0"
    with Reader(bag) as reader:  # what camera_node's reader met: a strict decoder refuses the image
        conn = next(c for c in reader.connections if c.topic.endswith("Depth_0/image/data"))
        raw = next(reader.messages(connections=[conn]))[2]
    with pytest.raises(Exception, match="size mismatch"):
        get_typestore(Stores.ROS1_NOETIC).deserialize_ros1(raw, conn.msgtype)
    sdk, py = list(read_recording(bag, "sdk")), list(read_recording(bag, "python"))
    worst = _assert_same_clouds(sdk, py)
    print(f"SDK 2.59 vs pure-Python reader on an SDK 2.55 .bag: {worst}")
    assert [f.frame_number for f in sdk] == [0, 1, 2]  # frame for frame
    config = ConditioningConfig(box=BOX, seed=0)
    _assert_box_geometry(condition_cloud(py[2].xyz, py[2].rgb, BOX_FROM_DEPTH, config).xyz)


def test_the_sdk_opens_every_recording_record_sim_bag_writes(
    tmp_path: Path, capsys: pytest.CaptureFixture
) -> None:
    import open3d as o3d

    from pack_perception.cli.record_sim_bag import main
    from pack_perception.realsense_bag import open_recording
    from pack_perception.sim_recording import pixel_index_intrinsics
    from pack_sim.camera import CameraConfig

    camera = ["--width", "160", "--height", "120", "--fx", "154", "--fy", "154"]
    expected = pixel_index_intrinsics(
        CameraConfig(width=160, height=120, fx=154.0, fy=154.0).intrinsic_matrix()
    )
    for name in ("sim.db3", "sim.bag"):
        out = tmp_path / name
        assert (
            main(
                ["--items", "sugar_box", "--frames", "2", "--format", "realsense", *camera, "--out", str(out)]
            )
            == 0
        )
        summary = json.loads(capsys.readouterr().out)
        assert summary["writer"] == (
            "RealSense SDK recorder" if name.endswith(".db3") else "ROS 1 .bag in the SDK's layout"
        )
        playback = SdkPlayback(out)
        got = playback.depth_intrinsics
        assert (got.width, got.height) == (160, 120) and playback.color_format == "rgb8"
        np.testing.assert_allclose(
            [got.fx, got.fy, got.ppx, got.ppy], expected[[0, 1, 0, 1], [0, 1, 2, 2]], rtol=1e-6
        )
        assert playback.depth_units == pytest.approx(0.001)
        sdk = list(read_recording(out, "sdk"))
        assert [len(f.xyz) for f in sdk] == summary[
            "points_per_frame"
        ]  # identity extrinsics: every depth point
        _assert_same_clouds(sdk, list(read_recording(out, "python")))
    assert main(["--format", "realsense", "--out", str(tmp_path / "sim.ply")]) == 2
    assert ".db3 (through the RealSense SDK) or a .bag" in capsys.readouterr().err

    reader = o3d.t.io.RSBagReader()  # the pinned Open3D's RealSense reader (its own librealsense)
    assert reader.open(str(tmp_path / "sim.bag"))
    rec = open_recording(tmp_path / "sim.bag")
    written = [pixels for kind, _t, (_n, pixels) in rec.images() if kind == "depth"]
    rec.close()
    seen = 0
    while not reader.is_eof():
        image = reader.next_frame()
        if image.is_empty():
            break
        depth = image.depth.as_tensor().numpy()[..., 0]
        assert any(np.array_equal(depth, w) for w in written)  # a recorded frame (it plays in real time)
        seen += 1
    reader.close()
    assert seen >= 1


def test_the_reader_falls_back_to_pure_python_without_the_sdk(tmp_path: Path) -> None:
    db3 = write_sdk_recording(tmp_path / "box.db3", _box_frames(1), DEPTH, COLOR, 0.001, DEPTH_FROM_COLOR)
    script = f"""
import sys
sys.modules["pyrealsense2"] = None  # this interpreter has no RealSense SDK
from pack_perception.bags import BagError
from pack_perception.realsense_reader import read_recording
from pack_perception.realsense_sdk import sdk_version
frames = list(read_recording({str(db3)!r}))
print(sdk_version(), len(frames), len(frames[0].xyz))
try:
    read_recording({str(db3)!r}, "sdk")
except BagError as exc:
    print(exc)
"""
    res = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr[-2000:]
    first, second = res.stdout.splitlines()[:2]
    sdk = list(read_recording(db3, "sdk"))
    assert first == f"None 1 {len(sdk[0].xyz)}"
    assert "the RealSense SDK (pyrealsense2) is not installed" in second
    assert sdk_version() == "2.59.1.11053"  # what requirements.txt pins


def test_sdk_errors_name_the_problem(tmp_path: Path) -> None:
    with pytest.raises(BagError, match="does not exist"):
        SdkPlayback(tmp_path / "none.db3")
    text = tmp_path / "x.db3"
    text.write_text("no")
    with pytest.raises(BagError, match="neither a ROS 1 bag nor a .db3"):
        SdkPlayback(text)
    frames = _box_frames(1)
    with pytest.raises(BagError, match=r"cannot record sdk\.bag.*\.db3"):  # 2.59 records .db3 only
        write_sdk_recording(tmp_path / "sdk.bag", frames, DEPTH, COLOR)
    with pytest.raises(BagError, match="never overwritten"):
        write_sdk_recording(text, frames, DEPTH, COLOR)
    with pytest.raises(BagError, match="depth frames must be uint16 120x212"):
        write_sdk_recording(tmp_path / "y.db3", frames, Intrinsics(212, 120, 100, 100, 106, 60), COLOR)


def test_a_damaged_recording_says_where_the_sdk_stopped(tmp_path: Path) -> None:
    """4 KB flipped in the middle of a 3-frame .db3: the SDK plays the first frame and stops
    without a word; the reader counts the recording's depth frames and says it stopped early."""
    from pack_perception.realsense_sdk import recorded_depth_frames

    good = write_sdk_recording(tmp_path / "box.db3", _box_frames(3), DEPTH, COLOR)
    bad = tmp_path / "damaged.db3"
    shutil.copy(good, bad)
    data = bytearray(bad.read_bytes())
    middle = len(data) // 2
    data[middle : middle + 4096] = bytes(b ^ 0xFF for b in data[middle : middle + 4096])
    bad.write_bytes(bytes(data))
    assert recorded_depth_frames(good) == recorded_depth_frames(bad) == 3
    assert len(list(read_recording(good, "sdk"))) == 3
    played = []
    with pytest.raises(BagError, match=r"played 1 of its 3 depth frames and stopped"):
        for frame in read_recording(bad, "sdk"):
            played.append(frame)
    assert len(played) == 1  # what it could play came first


def test_evaluate_affordance_real_scores_sdk_recordings(tmp_path: Path) -> None:
    from pack_cell.evaluation.cli import main
    from pack_cell.evaluation.experiments import load_recording

    db3 = write_sdk_recording(tmp_path / "box.db3", _box_frames(1), DEPTH, COLOR, 0.001, DEPTH_FROM_COLOR)
    bag = write_realsense_bag(
        tmp_path / "box.bag", _box_frames(1, seed=3), DEPTH, COLOR, 0.001, DEPTH_FROM_COLOR
    )
    for path in (db3, bag):
        xyz, rgb = load_recording(path)  # what the experiment conditions
        _assert_box_geometry(condition_cloud(xyz, rgb, BOX_FROM_DEPTH, ConditioningConfig(box=BOX)).xyz)
    out = tmp_path / "eval"
    args = ["real", "--quick", "--out", str(out), "--threads", "2"]
    broken = tmp_path / "broken.db3"  # last: what was computed before it is kept
    broken.write_text("not a recording")
    recordings = [
        "--recording",
        f"{db3}:apple",
        "--recording",
        f"{bag}:orange",
        "--recording",
        f"{broken}:plum",
    ]
    assert main([*args, *recordings]) == 0
    md = (out / "report.md").read_text()
    assert "| box.db3: apple | developed | user recording |" in md
    assert "| box.bag: orange | baseline | user recording |" in md
    assert "| broken.db3: plum | - | unreadable |" in md and "neither a ROS 1 bag nor a .db3" in md
    for name in ("user_box_apple_developed.png", "user_box_orange_baseline.png"):
        assert (out / "figures" / name).read_bytes()[:4] == b"\x89PNG"
