"""camera_node: the real-camera path of the cell: a driver topic or a recording -> the scene cloud.

source:=topic          conditions a live driver cloud (default realsense2_camera's
                       /camera/camera/depth/color/points; set ``input_topic`` or remap it)
source:=bag            replays a ROS 2 bag (sqlite3 or MCAP) holding PointCloud2 on ``bag_topic``
source:=realsense_bag  replays a RealSense Viewer / SDK recording (.bag or .db3: depth + colour
                       images), with the RealSense SDK where pyrealsense2 is installed, else with
                       the pure-Python reader (``realsense_reader``); the same cloud either way

Each cloud is transformed into the box frame (``camera_position`` / ``camera_rpy_deg``: the
camera's pose in the box frame; or ``box_frame: detect`` finds the floor and the wall tops in the
first cloud and logs the pose it found; a cloud already in the box frame, as the cell's own
recordings hold (``pack_cell --record``), is taken as it is), cropped to the inner walls, cleaned
of statistical outliers and resampled to ``n_points``, then published latched on /pack/scene/cloud,
where the affordance node listens: replacing sim_node's scene cloud with this one needs no code
change. Output stamps are the publishing time by default (``stamp: source`` keeps the recording's),
so a replayed cloud is never older than an item presented now.
"""

from __future__ import annotations

import time
from collections.abc import Iterator

import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import PointCloud2

from pack_msgs_py import (
    BOX_FRAME,
    REALSENSE_CLOUD_TOPIC,
    SCENE_CLOUD_TOPIC,
    CloudFormatError,
    cloud_subscription_qos,
    cloud_to_msg,
    latched_qos,
    msg_to_cloud,
)
from pack_msgs_py.box import box_from_parameters, box_parameter_table
from pack_msgs_py.node_support import (
    Health,
    Param,
    declare_parameters,
    guarded,
    preload,
    publish_health,
    run_node,
)
from pack_msgs_py.pointcloud2 import Cloud
from pack_perception.bags import REALSENSE_FRAME, BagCloud, BagError, read_cloud_bag
from pack_perception.box_detection import detect_box_frame, pose_parameters
from pack_perception.conditioning import (
    DEFAULT_CAMERA_POSITION,
    DEFAULT_CAMERA_RPY_DEG,
    ConditioningConfig,
    ConditioningError,
    condition_cloud,
    pose_matrix,
)
from pack_perception.realsense_bag import is_realsense_recording
from pack_perception.realsense_reader import READERS, read_recording
from pack_perception.realsense_sdk import sdk_version

SOURCES = ("topic", "bag", "realsense_bag")
_CONDITIONING = ConditioningConfig()  # the conditioning's defaults, as the parameters' defaults

PARAMETERS = (
    Param(
        "source",
        "topic",
        "Where clouds come from: topic (a live driver), bag (a ROS 2 bag), realsense_bag (a RealSense"
        " Viewer / SDK recording, .bag or .db3).",
    ),
    Param("input_topic", REALSENSE_CLOUD_TOPIC, "Driver cloud topic (source topic)."),
    Param("input_reliability", "best_effort", "Driver subscription reliability: best_effort or reliable."),
    Param("max_rate_hz", 2.0, "Most conditioned clouds per second from a live topic (others dropped)."),
    Param(
        "bag_path", "", "ROS 2 bag folder (source bag) or RealSense .bag / .db3 file (source realsense_bag)."
    ),
    Param(
        "realsense_reader",
        "auto",
        "RealSense recordings: sdk (pyrealsense2 playback), python (the pure-Python reader) or auto"
        " (the SDK where installed).",
    ),
    Param("bag_topic", REALSENSE_CLOUD_TOPIC, "PointCloud2 topic inside the bag."),
    Param("bag_rate_hz", 1.0, "Replay rate of the bag's clouds."),
    Param("bag_loop", False, "Start the bag again at its end (else bag_hold says what happens)."),
    Param(
        "bag_hold",
        True,
        "At the bag's end, publish its last cloud again at bag_rate_hz (stamped now with stamp now): the"
        " box as last seen, for a node that starts later or waits for a scene after a reset (false: once).",
    ),
    Param(
        "camera_position", list(DEFAULT_CAMERA_POSITION), "Camera optical frame origin in the box frame (m)."
    ),
    Param(
        "camera_rpy_deg",
        list(DEFAULT_CAMERA_RPY_DEG),
        "Camera optical frame orientation in the box frame: roll, pitch, yaw (deg, fixed axes).",
    ),
    Param(
        "box_frame",
        "configured",
        "configured (camera_position, camera_rpy_deg) or detect (floor + wall tops in the first cloud).",
    ),
    Param(
        "wall_margin",
        _CONDITIONING.wall_margin,
        "Points closer than this to the inner walls are dropped (m).",
    ),
    Param("max_above_rim", _CONDITIONING.max_above_rim, "Points up to this far above the rim are kept (m)."),
    Param(
        "outlier_neighbors",
        _CONDITIONING.outlier_neighbors,
        "Statistical outlier removal: neighbours per point (0 = off).",
    ),
    Param("outlier_std", _CONDITIONING.outlier_std, "Statistical outlier removal: std-dev ratio."),
    Param("n_points", _CONDITIONING.n_points, "Points in each published scene cloud."),
    Param(
        "min_points", _CONDITIONING.min_points, "Fewer points inside the box than this: the cloud is skipped."
    ),
    Param("stamp", "now", "Output stamp: now (publishing time) or source (the input's stamp)."),
    Param("seed", _CONDITIONING.seed, "Seed of the resampling."),
    *box_parameter_table(),
)


class CameraNode(Node):
    def __init__(self) -> None:
        super().__init__("camera_node")
        self.health = Health()
        publish_health(self, self.health)
        self.p = p = declare_parameters(self, PARAMETERS)
        if p["source"] not in SOURCES:
            raise ValueError(f"parameter source must be one of {SOURCES}, got {p['source']!r}")
        if p["box_frame"] not in ("configured", "detect"):
            raise ValueError(f"parameter box_frame must be configured or detect, got {p['box_frame']!r}")
        self.detect_box = p["box_frame"] == "detect"
        if p["realsense_reader"] not in READERS:
            raise ValueError(
                f"parameter realsense_reader must be one of {READERS}, got {p['realsense_reader']!r}"
            )
        if p["stamp"] not in ("now", "source"):
            raise ValueError(f"parameter stamp must be now or source, got {p['stamp']!r}")
        if len(p["camera_position"]) != 3 or len(p["camera_rpy_deg"]) != 3:
            raise ValueError("camera_position and camera_rpy_deg need 3 numbers each")
        self.box_from_camera = pose_matrix(tuple(p["camera_position"]), tuple(p["camera_rpy_deg"]))
        box = box_from_parameters(p)
        self.config = ConditioningConfig(
            box=box,
            wall_margin=p["wall_margin"],
            max_above_rim=p["max_above_rim"],
            outlier_neighbors=p["outlier_neighbors"],
            outlier_std=p["outlier_std"],
            n_points=p["n_points"],
            min_points=p["min_points"],
            seed=p["seed"],
        )
        preload("open3d")  # conditioning's outlier filter
        self.publisher = self.create_publisher(PointCloud2, SCENE_CLOUD_TOPIC, latched_qos())
        self.published = 0
        self._last_live = 0.0
        self._last_msg: PointCloud2 | None = None  # what bag_hold publishes again
        if p["source"] == "topic":
            qos = cloud_subscription_qos(p["input_reliability"], depth=1)  # only the newest cloud matters
            self.create_subscription(PointCloud2, p["input_topic"], self.on_live_cloud, qos)
            where = self.resolve_topic_name(p["input_topic"])
        else:
            if not p["bag_path"]:
                raise ValueError("source bag needs the bag_path parameter")
            if p["bag_rate_hz"] <= 0:
                raise ValueError(f"bag_rate_hz must be positive, got {p['bag_rate_hz']}")
            self._bag: Iterator[BagCloud] = self._open_bag()
            self._pending: BagCloud | None = self._read_next()  # a bad bag or topic fails at start-up
            if self._pending is None:
                raise BagError(f"bag {p['bag_path']} has no cloud to replay")
            self.create_timer(1.0 / p["bag_rate_hz"], self.on_bag_timer)
            where = p["bag_path"] + (
                f" {p['bag_topic']}" if p["source"] == "bag" else f" ({self._reader_name()})"
            )
        self.get_logger().info(
            f"ready: conditioning {where} into {self.resolve_topic_name(SCENE_CLOUD_TOPIC)} "
            f"({BOX_FRAME} frame, {self.config.n_points} points)"
        )

    # --- sources -------------------------------------------------------------------------------

    @guarded("live cloud")
    def on_live_cloud(self, msg: PointCloud2) -> None:
        now = time.monotonic()
        if now - self._last_live < 1.0 / max(self.p["max_rate_hz"], 1e-6):
            return
        self._last_live = now
        try:
            cloud = msg_to_cloud(msg)
        except CloudFormatError as exc:
            self.health.problem(f"input cloud skipped: {exc}")
            self.get_logger().warning(f"input cloud skipped: {exc}")
            return
        self.condition_and_publish(
            cloud.xyz, cloud.rgb, cloud.frame_id, cloud.stamp, int(msg.width * msg.height)
        )

    def _reader_name(self) -> str:
        """Which reader plays the RealSense recording, for the start-up line."""
        reader, version = self.p["realsense_reader"], sdk_version()
        if reader == "python" or (reader == "auto" and version is None):
            return "RealSense recording, pure-Python reader"
        return f"RealSense recording, RealSense SDK {version or '(not installed)'}"

    def _open_bag(self) -> Iterator[BagCloud]:
        path = self.p["bag_path"]
        if self.p["source"] == "bag":
            if is_realsense_recording(path):
                raise BagError(
                    f"{path} is a RealSense SDK recording, not a ROS 2 bag: use source:=realsense_bag"
                )
            return read_cloud_bag(path, self.p["bag_topic"])
        return (
            BagCloud(Cloud(f.xyz, f.rgb, frame_id=REALSENSE_FRAME), f.received_points, f.timestamp_ns, "")
            for f in read_recording(path, self.p["realsense_reader"])
        )

    def _read_next(self) -> BagCloud | None:
        """The bag's next cloud (from the start again with bag_loop), None at its end."""
        item = next(self._bag, None)
        if item is None and self.p["bag_loop"]:
            self._bag = self._open_bag()
            item = next(self._bag, None)
        return item

    @guarded("bag replay")
    def on_bag_timer(self) -> None:
        item, self._pending = self._pending, None
        if item is None:
            try:
                item = self._read_next()
            except BagError as exc:
                self.health.problem(f"bag replay stopped: {exc}")
                self.get_logger().error(f"bag replay stopped: {exc}")
                item = None
            if item is None:  # the end of the bag
                self._hold()
                return
        c = item.cloud
        stamp = c.stamp if c.stamp != (0, 0) else divmod(item.timestamp_ns, 10**9)
        self.condition_and_publish(c.xyz, c.rgb, c.frame_id, stamp, item.received_points)

    def _hold(self) -> None:
        """bag_hold: the last conditioned cloud again, stamped now (with stamp now), not conditioned
        again: a short recording of a still box stands for the box until the node stops."""
        if not self.p["bag_hold"] or self._last_msg is None:
            return
        if self.p["stamp"] == "now":
            self._last_msg.header.stamp = self.get_clock().now().to_msg()
        self.publisher.publish(self._last_msg)
        self.health.count("held")

    # --- conditioning --------------------------------------------------------------------------

    def condition_and_publish(
        self, xyz: np.ndarray, rgb: np.ndarray | None, frame: str, stamp: tuple[int, int], received: int
    ) -> None:
        t = time.perf_counter()
        in_box_frame = frame == BOX_FRAME  # the cell's own recording: already where it belongs
        if self.detect_box and not in_box_frame and not self._detect(xyz, frame):
            return
        try:
            transform = np.eye(4) if in_box_frame else self.box_from_camera
            out = condition_cloud(xyz, rgb, transform, self.config)
        except ConditioningError as exc:
            self.health.problem(f"cloud from {frame!r} skipped: {exc}")
            self.get_logger().warning(f"cloud from {frame!r} skipped: {exc}")
            return
        out_stamp = self.get_clock().now() if self.p["stamp"] == "now" else stamp
        self._last_msg = cloud_to_msg(out.xyz, out.rgb, frame_id=BOX_FRAME, stamp=out_stamp)
        self.publisher.publish(self._last_msg)
        self.published += 1
        self.health.count("published")
        s = out.stats
        self.get_logger().info(
            f"cloud {self.published}: {received} received, {s['finite']} finite, {s['in_box']} in the box, "
            f"{s['inliers']} inliers -> {len(out.xyz)} points ({time.perf_counter() - t:.2f} s)"
        )

    def _detect(self, xyz: np.ndarray, frame: str) -> bool:
        """Find the box in this cloud (once); False (logged) if it is not found, so the next is tried."""
        c = self.config
        try:
            found = detect_box_frame(xyz, c.box, seed=c.seed)
        except ConditioningError as exc:
            self.get_logger().warning(f"box not found in the cloud from {frame!r}: {exc}")
            return False
        self.box_from_camera, self.detect_box = found.box_from_sensor, False
        position, rpy = pose_parameters(found.box_from_sensor)
        self.get_logger().info(
            f"box found: rim {found.rim_size[0]:.3f} x {found.rim_size[1]:.3f} m "
            f"({found.rim_points} points); "
            f"to fix it, set camera_position:={position} camera_rpy_deg:={rpy}"
        )
        return True


def main(args: list[str] | None = None) -> int:
    return run_node(CameraNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
