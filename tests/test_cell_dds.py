"""The cell over real DDS: sim, affordance, packer and camera nodes as separate processes.

Each test starts the nodes it needs as processes on an isolated domain (localhost discovery only)
and watches the topics from a participant of its own; every process is stopped at the end.
"""

from __future__ import annotations

import json
import signal
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from cell_helpers import affordance_node_with_item
from sensor_msgs.msg import PointCloud2

from pack_msgs_py import (
    HEATMAP_TOPIC,
    ITEM_CLOUD_TOPIC,
    ITEM_FRAME,
    PACK_ITEM_RESULT_TOPIC,
    PACK_RESULT_TOPIC,
    OrderResult,
    PackedItem,
    cloud_to_msg,
    latched_qos,
    msg_to_cloud,
)

if TYPE_CHECKING:
    from cell_helpers import Cell, Listener

pytest_plugins = ("cell_helpers",)  # the cell, cell_env and listener fixtures

RELIABLE_10 = 10


def _mapped_libraries(pid: int) -> set[str]:
    """The shared objects a process has mapped now (empty once it has exited)."""
    try:
        maps = Path(f"/proc/{pid}/maps").read_text()
    except (FileNotFoundError, ProcessLookupError):
        return set()
    return {line.split()[-1] for line in maps.splitlines() if ".so" in line}


def _reliable() -> object:
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    return QoSProfile(depth=RELIABLE_10, reliability=ReliabilityPolicy.RELIABLE)


def test_three_item_order_is_packed_with_ms_md(cell: Cell, listener: Listener, tmp_path: Path) -> None:
    items = listener.collect_payloads(PackedItem, PACK_ITEM_RESULT_TOPIC, _reliable())
    results = listener.collect_payloads(OrderResult, PACK_RESULT_TOPIC, latched_qos())
    sim = cell.start("pack_sim.sim_node", seed=1)
    affordance = cell.start("pack_affordance.affordance_node")
    packer = cell.start(
        "pack_cell.packer_node",
        order=["cracker_box", "apple", "chips_can"],
        order_id="three",
        report_dir=str(tmp_path / "reports"),
        exit_when_done=True,
    )
    libraries: set[str] = set()  # what the packer process has mapped, sampled while it packs

    def done() -> bool:
        libraries.update(_mapped_libraries(packer.proc.pid))
        return bool(results)

    assert listener.spin_until(done, 180.0), cell.log(packer)
    packed = list(items)
    result = results[0]
    assert [p.item for p in packed] == ["cracker_box", "apple", "chips_can"]
    # The packer only reads and draws heatmaps: it never loads torch, figures included (its twin
    # is SAPIEN physics, which it does load).
    assert any("rclpy" in lib or "rcl" in Path(lib).name for lib in libraries), sorted(libraries)[:5]
    assert not [lib for lib in libraries if "torch" in lib]
    assert [lib for lib in libraries if "sapien" in lib]  # the twin: the sampling sees what is loaded
    # verify is on by default: every item was checked in the twin first, and the report says so
    assert all(p.checked >= 1 and p.chosen_rank >= 1 and p.twin_clause for p in packed), packed
    assert result.completed and [p.item for p in result.items] == [p.item for p in packed]
    first, second, third = packed
    assert all(p.placed and p.attempts >= 1 and 0.0 <= p.score <= 1.0 for p in packed)
    # MS/MD (eq. 3.1-3.2, as the evaluation measures it): nothing in the box for the first; for the
    # soft apple the hard stackable cracker box is its own class where the apple came to rest on it
    # (thesis 3.3's special case), the other class beside it: one of the two, never both.
    assert first.ms is None and first.md is None and first.ms_lt_md is None
    assert (second.ms is None) != (second.md is None), second
    measured = second.ms if second.ms is not None else second.md
    assert np.isclose(
        measured, np.hypot(second.x - first.final_position[0], second.y - first.final_position[1]), atol=0.02
    )
    # The hard chips can: MS to the cracker box, MD to the apple, both measured from its position.
    assert third.ms is not None and third.md is not None
    assert third.ms_lt_md == (third.ms < third.md)
    assert np.isclose(
        third.ms, np.hypot(third.x - first.final_position[0], third.y - first.final_position[1]), atol=0.02
    )
    assert all(p.predict_s > 0 and p.total_s >= p.predict_s for p in packed)

    folder = Path(result.report_dir)
    assert folder == (tmp_path / "reports" / "three").resolve()
    report = json.loads((folder / "results.json").read_text())
    assert [i["item"] for i in report["items"]] == ["cracker_box", "apple", "chips_can"]
    assert report["items"][2]["ms"] == third.ms
    report_md = (folder / "report.md").read_text()
    assert "| 3 | chips_can | hard |" in report_md and " checked, #" in report_md
    assert sorted(p.name for p in folder.glob("*.png")) == [
        "packed_box.png",
        "step_01_cracker_box.png",
        "step_02_apple.png",
        "step_03_chips_can.png",
    ]
    assert packer.proc is not None and packer.proc.wait(timeout=30) == 0
    for node in (sim, affordance):  # Ctrl-C: a clean shutdown, no traceback
        assert node.stop() == 0 and "Traceback" not in cell.log(node), cell.log(node)


def _item_msg(listener: Listener, name: str = "lemon") -> PointCloud2:
    from pack_sim.assets.item_cloud import item_cloud

    c = item_cloud(name, 2000)
    return cloud_to_msg(c.xyz, c.rgb, frame_id=ITEM_FRAME, stamp=listener.main.get_clock().now())


def _scene_xyz_rgb(n: int = 4000) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(0)
    xyz = np.column_stack([rng.uniform(-0.19, 0.19, (n, 2)), np.zeros(n)]).astype(np.float32)
    return xyz, rng.integers(0, 256, (n, 3), dtype=np.uint8)


def test_affordance_node_survives_malformed_clouds(cell: Cell, listener: Listener) -> None:
    node, scene_pub, predictions = affordance_node_with_item(cell, listener)
    xyz, rgb = _scene_xyz_rgb()
    now = listener.main.get_clock().now
    nan_xyz = xyz.copy()
    nan_xyz[:] = np.nan
    truncated = cloud_to_msg(xyz, rgb, stamp=now())
    truncated.data = truncated.data[:-7]  # data length no longer matches width * point_step
    bad = {
        "is empty": cloud_to_msg(np.zeros((0, 3), np.float32), np.zeros((0, 3), np.uint8), stamp=now()),
        "NaN or infinite": cloud_to_msg(nan_xyz, rgb, stamp=now()),
        "no 'rgb'": cloud_to_msg(xyz, None, stamp=now()),
        "expected 'box'": cloud_to_msg(xyz, rgb, frame_id="camera_link", stamp=now()),
        "data length": truncated,
    }
    for reason, msg in bad.items():
        scene_pub.publish(msg)
        assert listener.spin_until(lambda r=reason: r in cell.log(node), 20.0), (reason, cell.log(node))
    assert node.proc is not None and node.proc.poll() is None
    assert not predictions

    scene_pub.publish(cloud_to_msg(xyz, rgb, stamp=now()))
    assert listener.spin_until(lambda: bool(predictions), 60.0), cell.log(node)
    prediction = predictions[-1]
    best = prediction.candidates[0]
    assert prediction.scene_points == len(xyz) and abs(best.x) < 0.2 and abs(best.y) < 0.2
    assert node.stop() == 0 and "Traceback" not in cell.log(node), cell.log(node)[-4000:]


def test_packer_continues_after_the_affordance_node_is_restarted(
    cell: Cell, listener: Listener, tmp_path: Path
) -> None:
    items = listener.collect_payloads(PackedItem, PACK_ITEM_RESULT_TOPIC, _reliable())
    results = listener.collect_payloads(OrderResult, PACK_RESULT_TOPIC, latched_qos())
    cell.start("pack_sim.sim_node")
    affordance = cell.start("pack_affordance.affordance_node")
    packer = cell.start(
        "pack_cell.packer_node",
        order=["sugar_box", "orange", "pudding_box"],
        order_id="restart",
        report_dir=str(tmp_path / "reports"),
        prediction_timeout_s=3.0,
        prediction_attempts=10,
        exit_when_done=True,
    )
    assert listener.spin_until(lambda: bool(items), 180.0), cell.log(packer)
    assert affordance.proc is not None
    affordance.proc.send_signal(signal.SIGKILL)  # a crash: no clean shutdown
    affordance.proc.wait(timeout=10)
    # Wait until the packer has noticed (a prediction timed out), then bring a new node up.
    assert listener.spin_until(lambda: "no prediction for" in cell.log(packer), 60.0), cell.log(packer)
    cell.start("pack_affordance.affordance_node", name="affordance_node_restarted")
    assert listener.spin_until(lambda: bool(results), 180.0), cell.log(packer)
    result = results[0]
    assert result.completed, cell.log(packer)
    assert [i.item for i in result.items] == ["sugar_box", "orange", "pudding_box"]
    assert all(i.placed for i in result.items)


def test_bag_of_a_simulated_box_drives_camera_node_to_a_heatmap(
    cell: Cell, listener: Listener, tmp_path: Path
) -> None:
    from pack_perception.bags import write_cloud_bag
    from pack_perception.sim_recording import SensorNoise, sensor_cloud
    from pack_sim.packing_sim import PackingSim

    sim = PackingSim(n_points=2000)
    sim.reset(seed=2, items=["chips_can", "orange"])
    frame = sim.observe().frame
    rng = np.random.default_rng(0)
    clouds = [
        (10**18 + k * 10**8, *sensor_cloud(frame, SensorNoise(), rng, organized=True)) for k in range(2)
    ]
    bag = write_cloud_bag(tmp_path / "box_bag", "/camera/camera/depth/color/points", clouds, storage="mcap")

    heatmaps = listener.collect(PointCloud2, HEATMAP_TOPIC, latched_qos())
    item_pub = listener.main.create_publisher(PointCloud2, ITEM_CLOUD_TOPIC, latched_qos())
    camera = cell.start("pack_perception.camera_node", source="bag", bag_path=str(bag), bag_rate_hz=2.0)
    affordance = cell.start("pack_affordance.affordance_node", item_must_follow_scene=False)
    item_pub.publish(_item_msg(listener, "orange"))
    assert listener.spin_until(lambda: bool(heatmaps), 90.0), cell.log(camera) + cell.log(affordance)
    cloud = msg_to_cloud(heatmaps[-1], fields=("affordance", "yaw"))
    assert cloud.frame_id == "box" and len(cloud) == 10000 and cloud.rgb is not None
    scores = cloud.fields["affordance"]
    assert np.isfinite(scores).all() and 0.0 <= scores.min() and scores.max() <= 1.0 and scores.std() > 0.01
    # The conditioned points lie in the box frame, inside the inner walls, floor at z = 0.
    assert np.abs(cloud.xyz[:, :2]).max() < 0.2 and np.percentile(cloud.xyz[:, 2], 5) > -0.01
    assert "NaN" not in cell.log(affordance) and "cloud 1:" in cell.log(camera)


def test_pack_cell_bringup_packs_an_order_from_the_config(tmp_path: Path, cell_env: dict[str, str]) -> None:
    """The venv bring-up (what `make demo` runs): the config's plan, one params file, three node
    processes, a report, exit status 0 and clean node logs."""
    import subprocess
    import sys

    from cell_helpers import CELL_DOMAIN_ID

    report_dir = tmp_path / "cell"
    res = subprocess.run(
        [sys.executable, "-m", "pack_cell.bringup", "--order", "apple,chips_can", "--order-id", "up"]
        + [
            "--report-dir",
            str(report_dir),
            "--domain-id",
            str(CELL_DOMAIN_ID),
            "--quiet",
            "--timeout",
            "300",
        ],
        env=cell_env,
        capture_output=True,
        text=True,
        timeout=360,
    )
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    assert "2/2 items placed" in res.stdout
    report = json.loads((report_dir / "up" / "results.json").read_text())
    assert [i["item"] for i in report["items"]] == ["apple", "chips_can"]
    logs = report_dir / "logs"
    assert {p.name for p in logs.glob("*.log")} == {"sim_node.log", "affordance_node.log", "packer_node.log"}
    for log in logs.glob("*.log"):
        assert "Traceback" not in log.read_text(), log.read_text()[-2000:]


def test_pack_cell_packs_from_a_three_frame_realsense_recording(
    tmp_path: Path, cell_env: dict[str, str]
) -> None:
    """The README's `pack_cell --scene-source realsense_bag --bag-path box.db3 --order apple` with
    a 3-frame recording (record_sim_bag's default): the camera plays it before the cell is ready,
    then holds its last frame (bag_hold), so the packer's scene after the reset still comes."""
    import subprocess
    import sys

    from pack_perception.cli.record_sim_bag import main as record

    recording = tmp_path / "box.db3"
    assert record(["--items", "chips_can", "--format", "realsense", "--out", str(recording)]) == 0
    res = subprocess.run(
        [sys.executable, "-m", "pack_cell.bringup", "--scene-source", "realsense_bag"]
        + ["--bag-path", str(recording), "--order", "apple", "--order-id", "rs"]
        + ["--report-dir", str(tmp_path / "cell"), "--quiet", "--timeout", "300"],
        env=cell_env,
        capture_output=True,
        text=True,
        timeout=360,
    )
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    assert "1/1 items placed" in res.stdout
    camera_log = (tmp_path / "cell" / "logs" / "camera_node.log").read_text()
    assert "cloud 3:" in camera_log and "cloud 4:" not in camera_log  # three conditioned, then held
