"""`pack_cell --record` writes the order's topics into an MCAP bag that rosbags reads back (every
cell topic, the right message counts, the cell's own types decoded from the bag alone), and the
project's camera_node replays its scene clouds (issue 36, item 2)."""

from __future__ import annotations

import subprocess
import sys
from collections import Counter
from pathlib import Path
from typing import TYPE_CHECKING

import pytest

from pack_cell.recorder_node import CELL_TOPICS

if TYPE_CHECKING:
    from cell_helpers import Cell, Listener

pytestmark = pytest.mark.dds
pytest_plugins = ("cell_helpers",)  # the cell, cell_env and listener fixtures


def _read(bag: Path) -> tuple[Counter, dict[str, list]]:
    """Messages per topic, and the decoded messages, with rosbags' plain Jazzy typestore: the
    pack_interfaces types come from the bag's own schemas."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    counts: Counter = Counter()
    decoded: dict[str, list] = {}
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        for conn, _, raw in reader.messages():
            counts[conn.topic] += 1
            decoded.setdefault(conn.topic, []).append(reader.deserialize(raw, conn.msgtype))
    return counts, decoded


def test_an_order_is_recorded_and_its_scene_clouds_replay(
    cell: Cell, listener: Listener, cell_env: dict[str, str], tmp_path: Path
) -> None:
    reports = tmp_path / "reports"
    done = subprocess.run(
        [
            str(Path(sys.executable).parent / "pack_cell"),
            "--record",
            "--order",
            "apple,lemon",
            "--order-id",
            "rec",
            "--report-dir",
            str(reports),
            "--quiet",
        ],  # fmt: skip
        env=cell_env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stdout + done.stderr
    bag = reports / "recordings" / "rec"
    assert sorted(p.name for p in bag.iterdir()) == ["metadata.yaml", "rec.mcap"]
    assert not list(bag.parent.glob(".*partial*"))  # the staging folder is gone
    counts, decoded = _read(bag)
    assert {f"/{t}" for t in CELL_TOPICS} <= set(counts), counts
    # a reset (and the sim's first scene) and two placements: each a scene state with its cloud
    assert counts["/pack/scene/state"] == counts["/pack/scene/cloud"] >= 3, counts
    assert counts["/pack/packer/item_result"] == 2 and counts["/pack/sim/place_result"] == 2, counts
    assert counts["/pack/affordance/prediction"] == 2 and counts["/pack/packer/result"] == 1, counts
    (result,) = decoded["/pack/packer/result"]
    assert (
        result.order_id == "rec" and result.completed and [i.item for i in result.items] == ["apple", "lemon"]
    )
    last_state = decoded["/pack/scene/state"][-1]
    assert sorted(i.name for i in last_state.items) == ["apple", "lemon"]
    recorded_points = decoded["/pack/scene/cloud"][-1].width

    from sensor_msgs.msg import PointCloud2

    from pack_msgs_py import SCENE_CLOUD_TOPIC, latched_qos, msg_to_cloud

    clouds = listener.collect(PointCloud2, SCENE_CLOUD_TOPIC, latched_qos())
    camera = cell.start(
        "pack_perception.camera_node",
        source="bag",
        bag_path=str(bag),
        bag_topic="/" + SCENE_CLOUD_TOPIC,
        n_points=recorded_points,
        bag_rate_hz=5.0,
    )
    assert listener.spin_until(lambda: len(clouds) >= counts["/pack/scene/cloud"], 120.0), cell.log(camera)
    replayed = msg_to_cloud(clouds[-1])
    assert clouds[-1].header.frame_id == "box" and len(replayed) > 0.9 * recorded_points, cell.log(camera)
    # the box frame cloud is taken as it is: the replayed points lie in the box, the floor at z 0
    assert replayed.xyz[:, 2].min() > -0.02 and abs(replayed.xyz[:, :2]).max() < 0.21
