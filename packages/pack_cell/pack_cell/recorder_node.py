"""recorder_node: records the cell's topics into a ROS 2 bag in MCAP, for Foxglove and `ros2 bag play`.

No ros2 bag on PyPI, so the bag is written with rosbags (pure Python) from the raw CDR bytes the
node receives (nothing is decoded and encoded again). Each of ``topics`` is subscribed once it
appears on the graph, with a QoS matched to its publishers (a latched publisher's last sample is
recorded too); the cell's own types (pack_interfaces) are described in the bag from their .msg
files, so a reader without the package (Foxglove, rosbags) decodes them. Point clouds, the bulk,
are kept to at most ``cloud_max_hz`` per topic: of clouds that come faster, the last one of each
interval is written when the interval ends, so the last view of every change is in the bag.

The bag is written into a staging folder beside it (``.<name>.partial/<name>``) and moved to
``bag_path`` when the node stops (Ctrl-C, SIGTERM, the bring-up's stop), so a bag under its name
is always complete; a killed recorder leaves the staging folder (its MCAP file lacks the summary;
`mcap recover` mends it).

    pack_cell --record --order apple,lemon        # <report-dir>/recordings/<order-id>
    recorder_node --ros-args -p bag_path:=out/rec -p cloud_max_hz:=1.0
    ros2 bag play out/rec                         # or open out/rec/*.mcap in Foxglove
"""

from __future__ import annotations

import shutil
import time
from pathlib import Path
from typing import Any

from rclpy.node import Node

from pack_msgs_py import names
from pack_msgs_py.node_support import Health, Param, declare_parameters, guarded, publish_health, run_node
from pack_msgs_py.topic_tool import choose_qos, import_message_type

POINTCLOUD2 = "sensor_msgs/msg/PointCloud2"
CELL_TOPICS = [
    names.SCENE_CLOUD_TOPIC,
    names.SCENE_STATE_TOPIC,
    names.ITEM_CLOUD_TOPIC,
    names.HEATMAP_TOPIC,
    names.BEST_PLACEMENT_TOPIC,
    names.TOP_K_TOPIC,
    names.PREDICTION_TOPIC,
    names.PLACE_RESULT_TOPIC,
    names.PACK_ITEM_RESULT_TOPIC,
    names.PACK_RESULT_TOPIC,
    names.MARKERS_TOPIC,
]
"""The cell's topics a recording holds by default (relative: the recorder's namespace)."""
RECORD_DEPTH = 50
DISCOVERY_PERIOD_S = 0.5
FLUSH_PERIOD_S = 0.05

PARAMETERS = (
    Param("bag_path", "", "Folder of the bag to write (must not exist); required.", read_only=True),
    Param(
        "topics",
        CELL_TOPICS,
        "Topics to record (relative names resolve in the node's namespace).",
        str,
        read_only=True,
    ),  # fmt: skip
    Param(
        "cloud_max_hz",
        5.0,
        "At most this many point clouds per second and topic are recorded (0: every one).",
        read_only=True,
        limits=(0.0, 1000.0),
    ),
)


def interface_typestore() -> Any:
    """rosbags' Jazzy typestore with the cell's own messages (pack_interfaces) added from the .msg
    files installed with the package."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    types: dict[str, Any] = {}
    for path in sorted(interface_folder().glob("*.msg")):
        types.update(get_types_from_msg(path.read_text(), f"pack_interfaces/msg/{path.stem}"))
    store.register(types)
    return store


def interface_folder() -> Path:
    """share/pack_interfaces/msg of the installed package (the ament index first; the prefix the
    Python package is installed under otherwise: a venv built by scripts/setup.sh)."""
    try:
        from ament_index_python.packages import get_package_share_directory

        return Path(get_package_share_directory("pack_interfaces")) / "msg"
    except Exception:  # not indexed (AMENT_PREFIX_PATH unset in a venv): the install prefix
        import pack_interfaces

        prefix = Path(pack_interfaces.__file__).resolve().parents[4]  # <prefix>/lib/pythonX/site-packages/pkg
        return prefix / "share" / "pack_interfaces" / "msg"


class RecorderNode(Node):
    def __init__(self) -> None:
        super().__init__("recorder_node")
        from rosbags.rosbag2 import StoragePlugin, Writer

        self.p = p = declare_parameters(self, PARAMETERS)
        if not p["bag_path"]:
            raise ValueError("bag_path is required (the folder of the bag to write)")
        self.final = Path(p["bag_path"]).expanduser().resolve()
        if self.final.exists():
            raise ValueError(f"bag_path {self.final} exists: rosbags never overwrites a bag, give a new one")
        self.staging = self.final.with_name(f".{self.final.name}.partial")
        if self.staging.exists():
            shutil.rmtree(self.staging)  # what a killed recorder left under this name
        self.staging.mkdir(parents=True)
        self.partial = self.staging / self.final.name  # rosbags names the .mcap after its folder
        self.typestore = interface_typestore()
        self.writer = Writer(self.partial, version=9, storage_plugin=StoragePlugin.MCAP)
        self.writer.open()
        self.wanted = {self.resolve_topic_name(t): t for t in p["topics"]}
        self.connections: dict[str, Any] = {}
        self.counts: dict[str, int] = {}
        self.last_cloud: dict[str, float] = {}  # when each cloud topic was last written
        self.held: dict[str, tuple[int, bytes]] = {}  # the newest cloud not written yet, per topic
        self.closed = False
        self.health = Health()
        publish_health(self, self.health)
        self.create_timer(DISCOVERY_PERIOD_S, self.discover)
        self.create_timer(FLUSH_PERIOD_S, self.flush_held)
        self.get_logger().info(f"ready: recording {len(self.wanted)} topics into {self.final} (MCAP)")

    @guarded("discovery")
    def discover(self) -> None:
        """Subscribe to each wanted topic that has appeared (with its publishers' QoS)."""
        graph = dict(self.get_topic_names_and_types())
        for topic in self.wanted:
            if topic in self.connections or topic not in graph:
                continue
            msgtype = graph[topic][0]
            try:
                connection = self.writer.add_connection(topic, msgtype, typestore=self.typestore)
                msg_class = import_message_type(msgtype)
            except Exception as exc:  # a type rosbags or this venv does not know: say so, keep recording
                self.health.problem(f"{topic} ({msgtype}) not recorded: {exc}")
                self.get_logger().warning(f"{topic} ({msgtype}) not recorded: {exc}")
                self.connections[topic] = None
                continue
            qos, _ = choose_qos([i.qos_profile for i in self.get_publishers_info_by_topic(topic)])
            qos.depth = RECORD_DEPTH
            self.connections[topic] = connection
            self.counts[topic] = 0
            self.create_subscription(
                msg_class, topic, lambda raw, t=topic, c=msgtype: self.on_message(t, c, raw), qos, raw=True
            )
            self.get_logger().info(f"recording {topic} ({msgtype})")

    @guarded("recording")
    def on_message(self, topic: str, msgtype: str, raw: bytes) -> None:
        if self.closed:
            return
        stamp_ns = time.time_ns()
        if msgtype == POINTCLOUD2 and self.p["cloud_max_hz"] > 0:
            self.held[topic] = (stamp_ns, raw)  # written now or when its interval ends
            self.flush_held()
            return
        self._write(topic, stamp_ns, raw)

    @guarded("recording")
    def flush_held(self) -> None:
        """Write each held cloud whose topic's interval (1 / cloud_max_hz) has passed."""
        interval_ns = 1e9 / self.p["cloud_max_hz"] if self.p["cloud_max_hz"] > 0 else 0.0
        now = time.time_ns()
        for topic, (stamp_ns, raw) in list(self.held.items()):
            if now - self.last_cloud.get(topic, -1e18) >= interval_ns:
                del self.held[topic]
                self.last_cloud[topic] = now
                self._write(topic, stamp_ns, raw)

    def _write(self, topic: str, stamp_ns: int, raw: bytes) -> None:
        if self.closed:
            return
        self.writer.write(self.connections[topic], stamp_ns, raw)
        self.counts[topic] += 1

    def close(self) -> None:
        """Finish the bag (its summary and metadata) and give it its name."""
        if self.closed:
            return
        for topic, (stamp_ns, raw) in self.held.items():  # the last view of each cloud topic
            self._write(topic, stamp_ns, raw)
        self.held.clear()
        self.closed = True
        self.writer.close()
        self.partial.rename(self.final)
        self.staging.rmdir()
        size = sum(f.stat().st_size for f in self.final.iterdir()) / 1e6
        total = sum(self.counts.values())
        self.get_logger().info(
            f"recorded {total} messages on {sum(1 for c in self.counts.values() if c)} topics "
            f"({size:.1f} MB) into {self.final}"
        )


def main(args: list[str] | None = None) -> int:
    return run_node(RecorderNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
